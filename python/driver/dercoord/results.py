"""The output folder of a simulation: CSV tables, the JSON summary, (optionally) the figures.

Layout (``out/``):

- ``summary.json``: grid, window, parameters, KPIs with and without control, timings;
- ``steps_{uncontrolled,controlled}.csv``: per step: statuses, grid state at the schedules and
  at what was implemented (min/max voltage, max loading, losses, violations), timings;
- ``vm_pu_{...}.csv`` (steps x node ids), ``loading_percent_{...}.csv`` (steps x branches,
  ``line <id>`` / ``trafo <id>``): the implemented power flow; on a three-phase grid one
  column per node and phase (``<id> a``, ...) and per conductor (``line <id> a``, ...);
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

from dercoord.errors import input_error
from dercoord.kpis import kpi_table, window_kpis
from dercoord.loop import LoopResult


def branch_labels(run: LoopResult) -> list[str]:
    handle = run.scenario.case.handle
    return ([f"line {i}" for i in handle.line_ids] + [f"trafo {i}" for i in handle.trafo_ids])


def _per_phase(run: LoopResult, labels: list) -> list:
    """Column labels of a run's (steps x elements [x 3]) arrays, flattened row-major."""
    if not run.three_phase:
        return list(labels)
    return [f"{label} {phase}" for label in labels for phase in "abc"]


def voltage_frame(run: LoopResult) -> pd.DataFrame:
    """Implemented voltages: steps x node ids (three-phase: x phases, ``<id> a``), pu."""
    frame = pd.DataFrame(run.vm_pu.reshape(len(run.vm_pu), -1), index=run.time_index,
                         columns=_per_phase(run, list(run.scenario.case.handle.node_ids)))
    frame.index.name = "time"
    return frame


def loading_frame(run: LoopResult) -> pd.DataFrame:
    """Implemented loadings: steps x branches (three-phase: x conductors), percent."""
    frame = pd.DataFrame(run.loading_percent.reshape(len(run.loading_percent), -1),
                         index=run.time_index, columns=_per_phase(run, branch_labels(run)))
    frame.index.name = "time"
    return frame


#: Set-point columns and the schedule each one snaps to (writeback.snap: the solver's accuracy).
_SNAP = {"pv_p_kw": "pv_p_available_kw", "ev_p_kw": "ev_p_sched_kw", "hp_p_kw": "hp_p_sched_kw",
         "pv_q_kvar": None, "ev_q_kvar": None}


def rounded_setpoints(households: dict) -> dict:
    """The household arrays with set-points snapped to 0 or to their schedule where they lie
    within SETPOINT_ROUND_KW of it (a 2.97e-08 kW EV set-point is 0; 3.67999999 kW is 3.68)."""
    from dercoord.writeback import snap

    out = dict(households)
    for column, schedule in _SNAP.items():
        out[column] = snap(households[column],
                           0.0 if schedule is None else np.asarray(households[schedule], float))
    return out


def households_frame(run: LoopResult) -> pd.DataFrame:
    """Long table: one row per (step, household) with the household's id, name, node and
    pandapower load index; set-points rounded by :func:`rounded_setpoints`."""
    n_steps, n_households = run.households["ev_p_kw"].shape
    households = run.scenario.case.data["households"]
    frame = pd.DataFrame({
        "time": np.repeat(run.time_index, n_households),
        "household_id": np.tile(run.scenario.household_ids, n_steps),
        "name": np.tile([h.get("name", "") for h in households], n_steps),
        "node": np.tile([h["node"] for h in households], n_steps),
        "pandapower_load": np.tile([_load_index(h) for h in households], n_steps),
    })
    for name, values in rounded_setpoints(run.households).items():
        frame[name] = values.reshape(-1)
    return frame


def _load_index(household: dict) -> int:
    source = household.get("meta", {}).get("pandapower", {})
    return int(source["index"]) if source.get("table") == "load" else -1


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
                  extra: dict | None = None, parquet: bool = False) -> list[Path]:
    """Write the tables (CSV, and Parquet beside them with ``parquet``) and the summary;
    returns the paths written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for label, run in (("uncontrolled", uncontrolled), ("controlled", controlled)):
        written += _write_run(run, label, out_dir, parquet)
    summary = out_dir / "summary.json"
    summary.write_text(json.dumps(summary_dict(uncontrolled, controlled, extra), indent=2) + "\n")
    written.append(summary)
    return written


def _write_run(run: LoopResult, label: str, out_dir: Path, parquet: bool) -> list[Path]:
    vm, loading = voltage_frame(run), loading_frame(run)
    tables = {"steps": (run.steps, True), "vm_pu": (vm, True), "loading_percent": (loading, True),
              "households": (households_frame(run), False)}
    written = []
    for name, (frame, with_index) in tables.items():
        path = out_dir / f"{name}_{label}.csv"
        frame.to_csv(path, index=with_index)
        written.append(path)
        if parquet:
            path = out_dir / f"{name}_{label}.parquet"
            table = frame.copy()
            table.columns = [str(c) for c in table.columns]
            table.to_parquet(path, index=with_index)
            written.append(path)
    return written


def write_folder(out_dir, fill) -> list[Path]:
    """Run ``fill(folder) -> paths`` on a temporary folder beside ``out_dir`` and move it into
    place at the end: the outputs appear all together or not at all. An existing ``out_dir``
    is replaced whole (moved aside, then deleted); on any failure or interruption the
    temporary folder is removed and ``out_dir`` is left as it was. Returns the final paths."""
    import os
    import shutil

    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise input_error("output.folder", f"{out_dir} exists and is not a folder")
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    temporary = out_dir.parent / f".{out_dir.name}.partial-{os.getpid()}"
    shutil.rmtree(temporary, ignore_errors=True)
    try:
        temporary.mkdir()
        written = fill(temporary)
        old = out_dir.parent / f".{out_dir.name}.old-{os.getpid()}"
        if out_dir.exists():
            out_dir.rename(old)
        try:
            temporary.rename(out_dir)
        except BaseException:
            if old.exists():
                old.rename(out_dir)
            raise
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    return [out_dir / Path(p).relative_to(temporary) for p in written]


def format_kpi_table(uncontrolled: LoopResult, controlled: LoopResult) -> str:
    """The KPI table as Markdown."""
    lines = ["| KPI | uncontrolled | controlled |", "|---|---:|---:|"]
    lines += [f"| {name.strip()} | {u} | {c} |" for name, u, c in kpi_table(uncontrolled, controlled)]
    return "\n".join(lines)


def simulate(grid: str | None = None, *, day=None, start_hour: float = 8.0, n_steps: int = 96,
             seed: int = 0, limits: dict | None = None, out_dir="out/simulate",
             validate: bool = False, figures: bool = True, progress: bool = True,
             cache_dir=None, coordination: dict | None = None, warm_start: bool = True) -> dict:
    """The case study on a SimBench grid end to end (``dercoord.simulate`` on
    ``Study.from_simbench``, then ``dercoord.write``). Returns the summary plus ``paths`` and
    ``kpi_markdown``. ``warm_start=False`` solves every coordinated step from the cold start."""
    from dercoord.scenario import DEFAULT_GRID, ScenarioParameters
    from dercoord.study import Study, simulate as simulate_study, write

    study = Study.from_simbench(grid or DEFAULT_GRID, params=ScenarioParameters(seed=seed),
                                limits=limits, day=day, start_hour=start_hour, n_steps=n_steps,
                                cache_dir=cache_dir, coordination=coordination or {},
                                warm_start=warm_start)
    result = simulate_study(study, progress=progress, validate=validate)
    paths = write(result, out_dir, figures=figures)
    summary = result.summary()
    summary["paths"] = [str(p) for p in paths]
    summary["kpi_markdown"] = format_kpi_table(result.uncontrolled, result.controlled)
    return summary
