"""The whole 1-MVLV-semiurb-all-0-sw study: 110 LV feeders (year scans, one closed-loop day
each, without and with coordination) and the MV view, on a LocalCluster of 2 workers.

Writes the run into ``out/fleet-semiurb`` (kept: a re-run reuses finished feeders), and copies
the MV and feeder KPI tables, ``summary.json`` and the figures into the documentation:
``docs/fleet_semiurb/`` and ``docs/figures/fleet_semiurb_*.png``; prints the markdown tables
that docs/fleet.md quotes.

Usage: python docs/fleet_semiurb.py [--workers 2] [--out out/fleet-semiurb]
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import pandas as pd

HERE = Path(__file__).resolve().parent
CODE = "1-MVLV-semiurb-all-0-sw"


def _stage_counts(stages: dict) -> str:
    """'year scans: 110 reused, 0 computed, 0 failed; closed loops: ...' from summary stages."""
    names = {"scan": "year scans", "loop": "closed loops"}
    parts = []
    for stage, counts in stages.items():
        shown = ", ".join(f"{v} {k}" for k, v in counts.items() if k in ("computed", "reused", "failed"))
        parts.append(f"{names.get(stage, stage)}: {shown}")
    return "; ".join(parts)


def _number(value) -> str:
    if isinstance(value, float):
        if value == int(value) and abs(value) < 1e6 and abs(value) >= 1000:
            return f"{value:,.0f}"
        return f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.4g}"
    return str(value)


def markdown(frame: pd.DataFrame) -> str:
    cols = list(frame.columns)
    lines = ["| " + " | ".join([frame.index.name or ""] + cols) + " |",
             "|" + "---|" * (len(cols) + 1)]
    for index, row in frame.iterrows():
        cells = [_number(v) for v in row]
        lines.append("| " + " | ".join([str(index)] + cells) + " |")
    return "\n".join(lines)


def main() -> int:
    import dercoord
    from dercoord.fleet import fleet

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="out/fleet-semiurb")
    ap.add_argument("--cache-dir", default="out/simbench-cache")
    args = ap.parse_args()
    started = time.perf_counter()
    result = fleet(CODE, args.out, study=dercoord.Study(), workers=args.workers,
                   cache_dir=args.cache_dir)
    wall = time.perf_counter() - started
    out = Path(args.out)
    docs = HERE / "fleet_semiurb"
    docs.mkdir(exist_ok=True)
    for name in ("summary.json", "mv_kpis.csv", "feeder_kpis.csv", "mv_steps.csv",
                 "mv_feeders.csv"):
        shutil.copy(out / name, docs / name)
    for png in (out / "figures").glob("*.png"):
        shutil.copy(png, HERE / "figures" / png.name.replace("fleet_", "fleet_semiurb_"))
    summary = json.loads((out / "summary.json").read_text())
    summary["wall_s_of_this_run"] = wall
    (docs / "summary.json").write_text(json.dumps(summary, indent=1))
    mv = pd.read_csv(out / "mv_kpis.csv", index_col="kpi")
    kpis = pd.read_csv(out / "feeder_kpis.csv", index_col="feeder")
    by_type = kpis.groupby(kpis.index.str[:3]).agg(
        feeders=("households", "size"), households=("households", "first"),
        violating_before=("violating_steps_uncontrolled", "mean"),
        violating_after=("violating_steps_controlled", "mean"),
        min_vm_before=("min_vm_pu_uncontrolled", "min"),
        min_vm_after=("min_vm_pu_controlled", "min"),
        max_loading_before=("max_loading_percent_uncontrolled", "max"),
        max_loading_after=("max_loading_percent_controlled", "max"),
        coordinated_steps=("coordinated_steps_controlled", "mean"),
        curtailed_kwh=("curtailed_kwh_controlled", "mean"),
        compute_s=("time_total_s", "mean"))
    by_type.index.name = "LV grid"
    k = summary["mv"]
    lv = summary["lv"]
    t = summary["timings_s"]
    fp = k["fixed_point"]
    text = f"""# The whole {CODE} study

Made by `python docs/fleet_semiurb.py` (dercoord {summary['dercoord_version']}, {args.workers}
worker process(es) on a shared 2-core machine: other processes compiled C++ meanwhile, so the
times are measured under load). Tables: [fleet_semiurb/](fleet_semiurb/) (`mv_kpis.csv`,
`feeder_kpis.csv`, `mv_steps.csv`, `mv_feeders.csv`, `summary.json`); how it works:
[fleet.md](fleet.md).

- {summary['feeders']} LV feeders ({summary['feeders_ok']} finished), {summary['households']:,}
  households, each with PV, an EV and a heat pump (the 100 % scenario); the common window:
  **{result.day}** from {k['window_start'][11:16]}, {k['window_steps']} steps (the MV grid's worst
  winter day of the uncontrolled MV+LV year scan).
- Time of this run (stages as computed in it; a stage read back from an earlier run's files
  takes ~0 s): split {t['split_s']:.0f} s, year scans {t.get('scan_s', 0):.0f} s, MV year scan
  {t.get('mv_scan_s', 0):.1f} s, closed loops {t['loop_s']:.0f} s, MV view {t['mv_view_s']:.1f} s,
  total {t['total_s']:.0f} s; {_stage_counts(summary['stages'])}. (When this run read
  finished feeders back from an earlier run with the same inputs, the from-scratch time is in
  fleet.md and benchmarks.md.)
- LV: feeders with a violation {lv['feeders_violating_uncontrolled']} uncontrolled ->
  {lv['feeders_violating_controlled']} coordinated; violating feeder-steps
  {lv['violating_feeder_steps_uncontrolled']} -> {lv['violating_feeder_steps_controlled']};
  lowest LV voltage {lv['min_vm_pu_uncontrolled']:.4f} -> {lv['min_vm_pu_controlled']:.4f} pu;
  highest loading {lv['max_loading_percent_uncontrolled']:.1f} ->
  {lv['max_loading_percent_controlled']:.1f} %; {lv['coordinated_steps']} coordinated steps,
  {lv['curtailed_kwh']:.1f} kWh curtailed or shifted (PV, EV, HP summed over steps).
- Substation (HV side of the HV/MV transformers, import positive): peak
  {k['substation_peak_kw']['uncontrolled']:,.1f} -> {k['substation_peak_kw']['controlled']:,.1f}
  kW ({k['peak_reduction_kw']:,.1f} kW, {k['peak_reduction_percent']:.2f} %); the LV feeders'
  total peak {k['lv_total_peak_kw']['uncontrolled']:,.1f} ->
  {k['lv_total_peak_kw']['controlled']:,.1f} kW; energy shifted
  {k['energy_shifted_kwh']:,.1f} kWh (taken out of some steps), {k['energy_added_kwh']:,.1f} kWh
  added in others.
- MV and LV fixed point: {fp['uncontrolled']['rounds']} rounds uncontrolled,
  {fp['controlled']['rounds']} coordinated, to a largest slack-voltage change below
  {fp['controlled']['tol_pu']:g} pu (changes per round, coordinated:
  {', '.join(f'{c:.1e}' for c in fp['controlled']['changes_pu'])} pu).

## MV KPIs

{markdown(mv)}

## Feeders by LV grid type (means over the feeders of a type; extremes for voltage and loading)

{markdown(by_type)}

## Figures

![KPIs across feeders](figures/fleet_semiurb_kpi_distributions.png)
![substation load](figures/fleet_semiurb_substation_load.png)
![MV voltage profile](figures/fleet_semiurb_mv_voltage_profile.png)
![map of the feeders](figures/fleet_semiurb_map.png)
"""
    (HERE / "fleet_semiurb.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
