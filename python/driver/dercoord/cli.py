"""The ``dercoord`` command."""
from __future__ import annotations

import argparse
import platform
import sys
from pathlib import Path

from dercoord.errors import Error


def _scan(args: argparse.Namespace) -> int:
    from dercoord.scan import scan_year, write_scan

    print(f"Year scan of {args.grid}: uncontrolled power flow at every 15-minute step ...",
          flush=True)
    scan = scan_year(args.grid, v_min_pu=args.v_min, v_max_pu=args.v_max,
                     loading_max_percent=args.loading_max)
    steps = scan.steps
    n = len(steps)
    violating = int((steps["n_violations"] > 0).sum())
    print(f"  {scan.n_nodes} nodes, {scan.n_branches} branches, {n} steps; power flow "
          f"{scan.seconds_power_flow:.3f} s ({scan.seconds_power_flow / n * 1e6:.1f} us/step), "
          f"total {scan.seconds_total:.1f} s on {platform.processor() or platform.machine()}")
    print(f"  not converged: {int((~steps['converged']).sum())} steps")
    print(f"  steps with a violation: {violating} ({100.0 * violating / n:.1f} %)")
    print(f"  lowest voltage {steps['min_vm_pu'].min():.4f} pu, highest "
          f"{steps['max_vm_pu'].max():.4f} pu, highest loading "
          f"{steps['max_loading_percent'].max():.1f} %")
    worst = scan.days.sort_values("score", ascending=False).head(5)
    print("  worst days:")
    for day, row in worst.iterrows():
        print(f"    {day.date()}  violating steps {int(row.violating_steps):3d}  "
              f"min {row.min_vm_pu:.4f} pu  max loading {row.max_loading_percent:.1f} %")
    print(f"  worst winter day (Dec-Feb): {scan.worst_day((12, 1, 2)).date()}")
    for path in write_scan(scan, Path(args.out)):
        print(f"  wrote {path}")
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from dercoord.results import simulate

    limits = {"v_min_pu": args.v_min, "v_max_pu": args.v_max,
              "loading_max_percent": args.loading_max}
    print(f"Simulating {args.grid or 'the default grid'}: 100 % PV / EV / heat pumps, year scan, "
          f"then the {'worst winter day' if args.day is None else args.day} in closed loop ...",
          flush=True)
    summary = simulate(args.grid, day=args.day, start_hour=args.start, n_steps=args.steps,
                       seed=args.seed, limits=limits, out_dir=args.out, validate=args.validate,
                       figures=not args.no_figures, cache_dir=args.cache_dir,
                       warm_start=not args.cold_start)
    timings = summary["timings_s"]
    print(f"  grid {summary['grid']}, {summary['households']} households, window "
          f"{summary['window']['start']} + {summary['window']['steps']} steps")
    print(f"  year scan {timings['year_scan_power_flow_s']:.2f} s (power flow), closed loop "
          f"{timings['loop_controlled_s']:.1f} s, total {timings['total_s']:.1f} s")
    print(summary["kpi_markdown"])
    if "validation_pandapower" in summary:
        diff = summary["validation_pandapower"]["max_abs_diff"]
        print(f"  pandapower re-run of the controlled window: max |dvm| {diff['vm_pu']:.2e} pu, "
              f"max |dloading| lines {diff['line_loading_percent']:.2e} %, transformers "
              f"{diff['trafo_loading_percent']:.2e} %")
    out = Path(args.out)
    print(f"  report: {out / 'summary.json'} (tables: {out}/*.csv)")
    if not args.no_figures:
        print(f"  figures: {out / 'figures'}/")
    return 0


def _add_limit_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--v-min", type=float, default=0.9, help="lower voltage limit (pu)")
    parser.add_argument("--v-max", type=float, default=1.1, help="upper voltage limit (pu)")
    parser.add_argument("--loading-max", type=float, default=100.0,
                        help="branch loading limit (percent)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dercoord", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    scan = sub.add_parser("scan", help="uncontrolled power flow over a whole profile year")
    scan.add_argument("--grid", default="1-LV-rural3--2-sw", help="SimBench code")
    scan.add_argument("--out", default="out/scan", help="output folder")
    scan.add_argument("--v-min", type=float, default=0.9, help="lower voltage limit (pu)")
    scan.add_argument("--v-max", type=float, default=1.1, help="upper voltage limit (pu)")
    scan.add_argument("--loading-max", type=float, default=100.0,
                      help="branch loading limit (percent)")
    scan.set_defaults(run=_scan)
    sim = sub.add_parser("simulate", help="the case study: 100 %% penetration, year scan, "
                         "closed-loop day with and without coordination, report and figures")
    sim.add_argument("--grid", default=None,
                     help="SimBench code (default: 1-LV-rural2--2-sw, see docs/scenario.md)")
    sim.add_argument("--day", default=None,
                     help="YYYY-MM-DD (default: the worst winter day of the year scan)")
    sim.add_argument("--start", type=float, default=8.0, help="window start (hour of the day)")
    sim.add_argument("--steps", type=int, default=96, help="window length (15-minute steps)")
    sim.add_argument("--seed", type=int, default=0, help="seed of the EV and profile draws")
    _add_limit_options(sim)
    sim.add_argument("--out", default="out/simulate", help="output folder")
    sim.add_argument("--validate", action="store_true",
                     help="re-run the controlled window in pandapower and report the difference")
    sim.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    sim.add_argument("--cold-start", action="store_true",
                     help="solve every coordinated step from the cold start (default: from the "
                          "previous coordinated step's solver point)")
    sim.add_argument("--cache-dir", default=None,
                     help="pickle cache for SimBench nets (a directory only you write to)")
    sim.set_defaults(run=_simulate)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except Error as exc:
        print(f"dercoord: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
