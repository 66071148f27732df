"""The output folder of a simulation: CSV tables, the JSON summary, (optionally) the figures.

Layout (``out/``):

- ``summary.json``: grid, window, parameters, KPIs with and without control, timings;
- ``steps_{uncontrolled,controlled}.csv``: per step: statuses, grid state at the schedules and
  at what was implemented (min/max voltage, max loading, losses, violations), timings;
- ``vm_pu_{...}.csv`` (steps x node ids), ``loading_percent_{...}.csv`` (steps x branches,
  ``line <id>`` / ``trafo <id>``): the implemented power flow;
- ``households_{...}.csv``: one row per step and household: forecasts, schedules, set-points
  (kW / kvar) and states (EV SoC, tank deviation in degC) at the start of the step;
- ``figures/*.png`` (see :mod:`dercoord.plots`).
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from dercoord.kpis import kpi_table, window_kpis
from dercoord.loop import LoopResult


def branch_labels(run: LoopResult) -> list[str]:
    handle = run.scenario.case.handle
    return ([f"line {i}" for i in handle.line_ids] + [f"trafo {i}" for i in handle.trafo_ids])


def households_frame(run: LoopResult) -> pd.DataFrame:
    """Long table: one row per (step, household)."""
    n_steps, n_households = run.households["ev_p_kw"].shape
    frame = pd.DataFrame({
        "time": np.repeat(run.time_index, n_households),
        "household_id": np.tile(run.scenario.household_ids, n_steps),
    })
    for name, values in run.households.items():
        frame[name] = values.reshape(-1)
    return frame


def summary_dict(uncontrolled: LoopResult, controlled: LoopResult, extra: dict | None = None
                 ) -> dict:
    scenario = controlled.scenario
    return _json_safe({
        "format": "dercoord-simulation-summary",
        "grid": scenario.grid,
        "households": scenario.n_households,
        "window": {"start": str(controlled.time_index[0]), "steps": controlled.window.n_steps,
                   "step_h": scenario.params.step_h},
        "limits": dict(scenario.case.handle.limits),
        "parameters": dataclasses.asdict(scenario.params),
        "uncontrolled": window_kpis(uncontrolled),
        "controlled": window_kpis(controlled),
        "kpi_table": [list(row) for row in kpi_table(uncontrolled, controlled)],
        **(extra or {}),
    })


def _json_safe(value):
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return None if not math.isfinite(float(value)) else float(value)
    return value


def write_results(uncontrolled: LoopResult, controlled: LoopResult, out_dir: Path,
                  extra: dict | None = None) -> list[Path]:
    """Write the tables and the summary; returns the paths written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for label, run in (("uncontrolled", uncontrolled), ("controlled", controlled)):
        written += _write_run(run, label, out_dir)
    summary = out_dir / "summary.json"
    summary.write_text(json.dumps(summary_dict(uncontrolled, controlled, extra), indent=2) + "\n")
    written.append(summary)
    return written


def _write_run(run: LoopResult, label: str, out_dir: Path) -> list[Path]:
    paths = {name: out_dir / f"{name}_{label}.csv"
             for name in ("steps", "vm_pu", "loading_percent", "households")}
    run.steps.to_csv(paths["steps"])
    node_ids = run.scenario.case.handle.node_ids
    pd.DataFrame(run.vm_pu, index=run.time_index, columns=node_ids).to_csv(
        paths["vm_pu"], index_label="time")
    pd.DataFrame(run.loading_percent, index=run.time_index, columns=branch_labels(run)).to_csv(
        paths["loading_percent"], index_label="time")
    households_frame(run).to_csv(paths["households"], index=False)
    return list(paths.values())


def format_kpi_table(uncontrolled: LoopResult, controlled: LoopResult) -> str:
    """The KPI table as Markdown."""
    lines = ["| KPI | uncontrolled | controlled |", "|---|---:|---:|"]
    lines += [f"| {name.strip()} | {u} | {c} |" for name, u, c in kpi_table(uncontrolled, controlled)]
    return "\n".join(lines)


def simulate(grid: str | None = None, *, day=None, start_hour: float = 8.0, n_steps: int = 96,
             seed: int = 0, limits: dict | None = None, out_dir="out/simulate",
             validate: bool = False, figures: bool = True, progress: bool = True,
             cache_dir=None, coordination: dict | None = None, warm_start: bool = True) -> dict:
    """The case study end to end: scenario, year scan, the window with and without control,
    tables, summary, figures and (optionally) the pandapower validation. Returns the summary
    plus ``paths`` and ``seconds``. ``warm_start=False`` solves every coordinated step from
    the cold start (LoopOptions.warm_start)."""
    import time

    from dercoord.loop import LoopOptions, run_window, window_of_day, worst_winter_window, year_scan
    from dercoord.scenario import DEFAULT_GRID, ScenarioParameters, build_scenario

    timings = {}
    started = time.perf_counter()
    scenario = build_scenario(grid or DEFAULT_GRID, ScenarioParameters(seed=seed),
                              cache_dir=cache_dir, limits=limits)
    timings["scenario_s"] = time.perf_counter() - started
    scan, _ = year_scan(scenario, start_hour)
    timings["year_scan_s"], timings["year_scan_power_flow_s"] = scan.seconds_total, scan.seconds_power_flow
    window = (worst_winter_window(scan, scenario, start_hour) if day is None
              else window_of_day(scenario, day, start_hour, n_steps))
    if day is None and n_steps != window.n_steps:
        window = type(window)(window.start_step, n_steps)
    uncontrolled = run_window(scenario, window, LoopOptions(control=False, progress=False))
    controlled = run_window(scenario, window, LoopOptions(control=True, progress=progress,
                                                          coordination=coordination or {},
                                                          warm_start=warm_start))
    timings["loop_uncontrolled_s"], timings["loop_controlled_s"] = (uncontrolled.seconds_total,
                                                                    controlled.seconds_total)
    extra = {"timings_s": timings, "year_scan": _scan_summary(scan)}
    if validate:
        from dercoord.validate import validate_with_pandapower

        extra["validation_pandapower"] = validate_with_pandapower(controlled)
    out_dir = Path(out_dir)
    paths = write_results(uncontrolled, controlled, out_dir, extra)
    if figures:
        from dercoord.plots import write_figures

        figure_started = time.perf_counter()
        paths += write_figures(uncontrolled, controlled, out_dir / "figures")
        timings["figures_s"] = time.perf_counter() - figure_started
    timings["total_s"] = time.perf_counter() - started
    (out_dir / "summary.json").write_text(
        json.dumps(summary_dict(uncontrolled, controlled, extra), indent=2) + "\n")
    summary = summary_dict(uncontrolled, controlled, extra)
    summary["paths"] = [str(p) for p in paths]
    summary["kpi_markdown"] = format_kpi_table(uncontrolled, controlled)
    return summary


def _scan_summary(scan) -> dict:
    steps = scan.steps
    return {"steps": len(steps), "violating_steps": int((steps["n_violations"] > 0).sum()),
            "min_vm_pu": float(steps["min_vm_pu"].min()),
            "max_loading_percent": float(steps["max_loading_percent"].max()),
            "seconds_power_flow": scan.seconds_power_flow, "seconds_total": scan.seconds_total}
