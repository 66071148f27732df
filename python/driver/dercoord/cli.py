"""The ``dercoord`` command: year scans and closed-loop studies of low-voltage grids.

Every mistake in the command line or the study file is one line ``dercoord: error: ...`` and
exit status 2 before any work starts; an interrupted run says so, leaves the output folder as
it was and exits 130. Progress goes to stderr and only to a terminal; ``-v`` / ``-q`` set how
much is logged (Python's ``logging``, logger ``dercoord``).
"""
from __future__ import annotations

import argparse
import logging
import os
import platform
import sys
from pathlib import Path

from dercoord.errors import Error
from dercoord.study import DEVICE_MODELS as SIMULATE_DEVICES

log = logging.getLogger("dercoord")

#: What each command's grid model holds, said in --help and in the outputs.
SCAN_DEVICES = ("devices: the grid's own SimBench data (loads, PV sgens, storages, heat-pump "
                "and EV loads as they are)")


class UsageError(Error):
    """A mistake in the command line or the study file: exit 2 before any work."""


def _scan(args: argparse.Namespace) -> int:
    from dercoord.scan import scan_year, write_scan

    _check_grid(args.grid)
    _check_limits(args)
    out = _check_out(args.out)
    log.warning("Year scan of %s: uncontrolled power flow at every 15-minute step (%s) ...",
                args.grid, SCAN_DEVICES)
    scan = scan_year(args.grid, v_min_pu=args.v_min, v_max_pu=args.v_max,
                     loading_max_percent=args.loading_max)
    steps = scan.steps
    n = len(steps)
    violating = int((steps["n_violations"] > 0).sum())
    print(f"  {scan.n_nodes} nodes, {scan.n_branches} branches, {n} steps; power flow "
          f"{scan.seconds_power_flow:.3f} s ({scan.seconds_power_flow / n * 1e6:.1f} us/step), "
          f"total {scan.seconds_total:.1f} s on {platform.processor() or platform.machine()}")
    print(f"  {SCAN_DEVICES}")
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
    from dercoord.results import write_folder

    for path in write_folder(out, lambda folder: write_scan(scan, folder)):
        print(f"  wrote {path}")
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from dercoord.results import format_kpi_table
    from dercoord.study import simulate, write

    study, out, figures, parquet = _study_of_args(args)
    window = f"the day {study.day}" if study.day else "the worst winter day"
    log.warning("Simulating %s: year scan, then %s in closed loop, without and with "
                "coordination ...", study.grid, window)
    result = simulate(study, progress=_progress_wanted(args), validate=args.validate)
    paths = write(result, out, figures=figures, parquet=parquet)
    summary = result.summary()
    timings = summary["timings_s"]
    print(f"  grid {summary['grid']}, {summary['households']} households, window "
          f"{summary['window']['start']} + {summary['window']['steps']} steps")
    print(f"  {SIMULATE_DEVICES}")
    if study.three_phase is not None:
        counts = summary["three_phase"]["phasing"]["counts"]["load"]
        print(f"  three-phase grid: households dealt to phases {study.three_phase.phasing} "
              f"(a {counts['a']}, b {counts['b']}, c {counts['c']}); every step judged per "
              f"phase; the coordination decides on the {study.three_phase.decision} model")
    if study.source:
        print(f"  study {study.source['file']} (sha256 {study.source['sha256'][:12]})")
    print(f"  year scan {timings['year_scan_power_flow_s']:.2f} s (power flow), closed loop "
          f"{timings['loop_controlled_s']:.1f} s, total {timings['total_s']:.1f} s")
    if not result.any_violation:
        print("  no limit is violated in this window without control: nothing to coordinate "
              "(the KPI table shows the uncontrolled state twice)")
    print(format_kpi_table(result.uncontrolled, result.controlled))
    if "validation_pandapower" in summary:
        diff = summary["validation_pandapower"]["max_abs_diff"]
        print(f"  pandapower re-run of the controlled window: max |dvm| {diff['vm_pu']:.2e} pu, "
              f"max |dloading| lines {diff['line_loading_percent']:.2e} %, transformers "
              f"{diff['trafo_loading_percent']:.2e} %")
    print(f"  report: {out / 'summary.json'} (tables: {out}/*.csv"
          f"{', *.parquet' if parquet else ''}; {len(paths)} files)")
    if figures:
        print(f"  figures: {out / 'figures'}/")
    return 0


def _fleet(args: argparse.Namespace) -> int:
    import dataclasses

    from dercoord.fleet import fleet
    from dercoord.scenario import ScenarioParameters
    from dercoord.study import Study, check_study

    out = _check_out(args.out)
    _check_day(args.day)
    if args.workers is not None and args.scheduler is not None:
        raise UsageError("--workers cannot be combined with --scheduler (the cluster has its own)")
    template = Study.from_toml(args.study) if args.study is not None else Study()
    template = dataclasses.replace(
        template, start_hour=args.start if args.start is not None else template.start_hour,
        n_steps=args.steps if args.steps is not None else template.n_steps)
    if args.seed is not None:
        template = dataclasses.replace(template, params=dataclasses.replace(
            template.params, seed=args.seed))
    check_study(template)
    from dercoord.fleet import select_feeders, source_of

    source = select_feeders(source_of(args.source, cache_dir=args.cache_dir,
                                      scan_days=args.scan_days), args.feeders)
    client = None
    if args.scheduler is not None:   # reachable? (before any work)
        from dercoord.fleet import _client

        client, _ = _client(args.scheduler, None)
    log.warning("Fleet %s: every LV feeder's year scan and closed-loop window, without and with "
                "coordination, on Dask; results in %s ...", args.source, out)
    try:
        result = fleet(source, out, study=template, day=args.day, workers=args.workers,
                       client=client, mv_view=not args.no_mv, figures=not args.no_figures,
                       progress=_progress_wanted(args), cache_dir=args.cache_dir)
    finally:
        if client is not None:
            client.close()
    k = result.kpis
    ok = k[k["status"] == "ok"]
    stats = result.stats
    print(f"  {result.source.name}: {len(k)} feeders ({len(ok)} finished, {len(k) - len(ok)} "
          f"failed), {int(ok['households'].sum()) if len(ok) else 0} households, "
          f"{stats.get('workers')} workers")
    print(f"  window: {result.day or 'each feeder its own worst winter day'} from "
          f"{template.start_hour:g} h, {template.n_steps} steps")
    for stage in ("scan", "loop"):
        if stage in stats:
            s = stats[stage]
            print(f"  {stage}: {s['computed']} computed, {s['reused']} reused from earlier runs, "
                  f"{s['failed']} failed")
    t = result.timings_s
    print("  time: " + ", ".join(f"{name[:-2]} {seconds:.1f} s" for name, seconds in t.items()))
    for name, error in k.loc[k["status"] != "ok", "error"].items():
        print(f"  failed: {name}: {error}")
    if len(ok):
        print(f"  feeders with a violation: {int((ok['violating_steps_uncontrolled'] > 0).sum())} "
              f"uncontrolled, {int((ok['violating_steps_controlled'] > 0).sum())} coordinated; "
              f"lowest LV voltage {ok['min_vm_pu_uncontrolled'].min():.4f} -> "
              f"{ok['min_vm_pu_controlled'].min():.4f} pu, highest loading "
              f"{ok['max_loading_percent_uncontrolled'].max():.1f} -> "
              f"{ok['max_loading_percent_controlled'].max():.1f} %")
    if result.mv is not None:
        from dercoord.mv_view import kpi_lines

        print(kpi_lines(result.mv.kpis))
    print(f"  report: {out / 'summary.json'} (tables: {out}/*.csv, *.parquet; per feeder: "
          f"{out / 'feeders'}/)")
    return 0


def _study_of_args(args: argparse.Namespace):
    """The study of the command line (a study file, or the options), checked before any work."""
    import dataclasses

    from dercoord.study import Study, check_study
    from dercoord.scenario import ScenarioParameters

    if args.study is not None:
        from dercoord.study_file import output_options

        given = [flag for flag, value in (("--grid", args.grid), ("--day", args.day),
                                          ("--seed", args.seed),
                                          ("--three-phase", args.three_phase),
                                          ("--decision", args.decision)) if value is not None]
        if given:
            raise UsageError(f"{', '.join(given)} cannot be combined with --study (set it in "
                             "the study file)")
        study = Study.from_toml(args.study)
        output = output_options(args.study)
        out = _check_out(args.out if args.out is not None else output["folder"])
        figures = output["figures"] and not args.no_figures
        parquet = output["parquet"]
    else:
        grid = args.grid or Study().grid
        _check_grid(grid)
        _check_limits(args)
        limits = {"v_min_pu": args.v_min, "v_max_pu": args.v_max,
                  "loading_max_percent": args.loading_max}
        study = Study.from_simbench(grid, params=ScenarioParameters(seed=args.seed or 0),
                                    limits=limits, day=args.day, start_hour=args.start,
                                    n_steps=args.steps, cache_dir=args.cache_dir)
        out = _check_out(args.out if args.out is not None else "out/simulate")
        figures, parquet = not args.no_figures, True
        _check_day(args.day)
        study = dataclasses.replace(study, three_phase=_three_phase_of_args(args))
    if args.cold_start:
        study = dataclasses.replace(study, warm_start=False)
    if args.cache_dir is not None:
        study = dataclasses.replace(study, cache_dir=args.cache_dir)
    check_study(study)
    return study, out, figures, parquet


def _three_phase_of_args(args: argparse.Namespace):
    """The --three-phase / --decision options as the study's ThreePhase (None: balanced)."""
    from dercoord.study import ThreePhase

    if args.three_phase is None:
        if args.decision is not None:
            raise UsageError("--decision needs --three-phase (round_robin or random)")
        return None
    if args.validate:
        raise UsageError("--validate re-runs the balanced power flow in pandapower; it cannot be "
                         "combined with --three-phase")
    return ThreePhase(phasing=args.three_phase, decision=args.decision or "unbalanced")


def _check_grid(code: str) -> None:
    import simbench

    if code not in simbench.collect_all_simbench_codes():
        raise UsageError(f"--grid: unknown SimBench code {code!r} (e.g. 1-LV-rural2--2-sw; "
                         "a pandapower grid of your own goes into a study file: --study)")


def _check_day(day) -> None:
    if day is None:
        return
    import pandas as pd

    try:
        stamp = pd.Timestamp(day)
    except (ValueError, TypeError):
        raise UsageError(f"--day: not a date (YYYY-MM-DD): {day!r}") from None
    if stamp.year != 2016 or stamp.normalize() == pd.Timestamp("2016-12-31"):
        raise UsageError(f"--day: {day} is outside the SimBench profile year (2016-01-01 to "
                         "2016-12-30 for a window of one day)")


def _check_limits(args: argparse.Namespace) -> None:
    for flag, value in (("--v-min", args.v_min), ("--v-max", args.v_max),
                        ("--loading-max", args.loading_max)):
        if not (value == value and 0.0 < value < float("inf")):
            raise UsageError(f"{flag}: must be a finite number > 0, got {value}")
    if args.v_min >= args.v_max:
        raise UsageError(f"--v-min ({args.v_min}) must be below --v-max ({args.v_max})")


def _check_out(out) -> Path:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} exists and is not a folder")
    existing = next(p for p in [out, *out.absolute().parents] if p.exists())
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UsageError(f"--out: cannot write into {existing}")
    return out


def _progress_wanted(args: argparse.Namespace) -> bool:
    return not args.quiet and sys.stderr.isatty()


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _add_limit_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--v-min", type=float, default=0.9, help="lower voltage limit (pu)")
    parser.add_argument("--v-max", type=float, default=1.1, help="upper voltage limit (pu)")
    parser.add_argument("--loading-max", type=float, default=100.0,
                        help="branch loading limit (percent)")


def build_parser() -> argparse.ArgumentParser:
    from dercoord import __version__

    formatter = argparse.ArgumentDefaultsHelpFormatter
    parser = argparse.ArgumentParser(prog="dercoord", description=__doc__.splitlines()[0],
                                     formatter_class=formatter)
    parser.add_argument("--version", action="version", version=f"dercoord {__version__}")
    verbosity = parser.add_mutually_exclusive_group()
    verbosity.add_argument("-v", "--verbose", action="store_true", help="log every stage")
    verbosity.add_argument("-q", "--quiet", action="store_true",
                           help="only the results and errors; no progress bar")
    sub = parser.add_subparsers(dest="command", required=True)
    scan = sub.add_parser("scan", formatter_class=formatter,
                          help="uncontrolled power flow over a whole SimBench profile year",
                          description="Uncontrolled power flow at every 15-minute step of a "
                                      f"SimBench grid's year; {SCAN_DEVICES}.")
    scan.add_argument("--grid", default="1-LV-rural3--2-sw", help="SimBench code")
    scan.add_argument("--out", default="out/scan", help="output folder")
    _add_limit_options(scan)
    scan.set_defaults(run=_scan)
    sim = sub.add_parser(
        "simulate", formatter_class=formatter,
        help="a study: year scan, then a closed-loop window without and with coordination",
        description="A study: year scan, then a closed-loop window without and with "
                    f"coordination, report, tables and figures; {SIMULATE_DEVICES}. Without "
                    "--study: the paper's case study (100 %% PV / EV / heat pumps) on a SimBench "
                    "grid; with --study: your grid and data (docs/study_file.md).")
    sim.add_argument("--study", default=None, help="a study file (TOML, docs/study_file.md)")
    sim.add_argument("--grid", default=None,
                     help="SimBench code (default 1-LV-rural2--2-sw, see docs/scenario.md)")
    sim.add_argument("--day", default=None,
                     help="YYYY-MM-DD (default: the worst winter day of the year scan)")
    sim.add_argument("--start", type=float, default=8.0, help="window start (hour of the day)")
    sim.add_argument("--steps", type=_positive_int, default=96,
                     help="window length (15-minute steps)")
    sim.add_argument("--seed", type=int, default=None, help="seed of the random draws (0)")
    _add_limit_options(sim)
    sim.add_argument("--out", default=None,
                     help="output folder, replaced whole (default out/simulate, or the study "
                          "file's)")
    sim.add_argument("--validate", action="store_true",
                     help="re-run the controlled window in pandapower and report the difference")
    sim.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    sim.add_argument("--three-phase", default=None, choices=("round_robin", "random"),
                     help="study the three-phase grid: households, PV and EV chargers "
                          "single-phase, dealt to phases round robin or at random (--seed), "
                          "heat pumps three-phase; the year scan and both runs are judged per "
                          "phase (default: the balanced grid; a study file's [three_phase] "
                          "section has every option)")
    sim.add_argument("--decision", default=None, choices=("unbalanced", "balanced"),
                     help="with --three-phase: the model the coordination decides on "
                          "(default unbalanced; balanced: its set-points judged in three "
                          "phases)")
    sim.add_argument("--cold-start", action="store_true",
                     help="solve every coordinated step from the cold start (default: from the "
                          "previous coordinated step's solver point)")
    sim.add_argument("--cache-dir", default=None,
                     help="pickle cache for SimBench nets (a directory only you write to)")
    sim.set_defaults(run=_simulate)
    fl = sub.add_parser(
        "fleet", formatter_class=formatter,
        help="every LV feeder of an MV grid (or a folder of feeders) on Dask, and the MV view",
        description="Every LV feeder of a SimBench MV+LV dataset (one per MV/LV transformer) or "
                    "of a folder of study files / pandapower grid files: year scan and the "
                    "closed-loop window without and with coordination, one Dask task per feeder, "
                    "each feeder written as it finishes (a re-run skips finished ones); then the "
                    f"MV power flow of the window with the feeders' P/Q; {SIMULATE_DEVICES}.")
    fl.add_argument("source", help="SimBench MV+LV code (e.g. 1-MVLV-semiurb-all-0-sw) or a "
                                   "folder of .toml / .json / .p feeder files")
    fl.add_argument("--out", default="out/fleet", help="output folder (kept across runs)")
    fl.add_argument("--scheduler", default=None,
                    help="address of a running Dask scheduler (default: a LocalCluster)")
    fl.add_argument("--workers", type=_positive_int, default=None,
                    help="worker processes of the LocalCluster (default: one per core)")
    fl.add_argument("--feeders", default=None,
                    help="a subset: a count (the first N) or comma-separated feeder names")
    fl.add_argument("--study", default=None,
                    help="a study file whose options every feeder gets (its grid is replaced)")
    fl.add_argument("--day", default=None,
                    help="YYYY-MM-DD (default: the MV grid's worst winter day of the "
                         "uncontrolled MV+LV year scan)")
    fl.add_argument("--start", type=float, default=None, help="window start (hour; 8)")
    fl.add_argument("--steps", type=_positive_int, default=None,
                    help="window length (15-minute steps; 96)")
    fl.add_argument("--seed", type=int, default=None, help="seed of the random draws (0)")
    fl.add_argument("--scan-days", type=_positive_int, default=None,
                    help="use only the first N days of the SimBench profiles (a shorter scan)")
    fl.add_argument("--no-mv", action="store_true", help="skip the MV view")
    fl.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    fl.add_argument("--cache-dir", default=None,
                    help="pickle cache for SimBench nets (a directory only you write to)")
    fl.set_defaults(run=_fleet)
    return parser


def _configure_logging(args: argparse.Namespace) -> None:
    level = logging.INFO if args.verbose else logging.ERROR if args.quiet else logging.WARNING
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    log.handlers[:] = [handler]
    log.setLevel(level)
    log.propagate = False


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _configure_logging(args)
    try:
        return args.run(args)
    except (UsageError, Error) as exc:
        # Every check of the command line and the study file runs before any work: these are
        # usage errors; an Error found later (bad data deep in a run) is one too, reported the
        # same way.
        print(f"dercoord: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dercoord: interrupted; the output folder was left as it was", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 -- a bug of ours: one line, the trace with -v
        log.info("", exc_info=True)
        print(f"dercoord: internal error: {type(exc).__name__}: {exc} (run with -v for the "
              "trace, and please report it)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
