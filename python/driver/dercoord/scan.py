"""Year scan: the uncontrolled power flow over every profile step of a grid, in one batched call.

It ranks the days by their violations (under-voltage, over-voltage, overloading), as the paper
does to pick the worst winter day, and writes a per-step table and a figure.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from dercoord.case import Case
from dercoord.importers.pandapower import from_pandapower
from dercoord.errors import Error
from dercoord.importers.simbench import absolute_profiles, load_simbench, profile_injections
from dercoord.scenario import (STEPS_PER_DAY, Scenario, uncontrolled_ev_kw, uncontrolled_injections,
                               uncontrolled_injections_3ph)
from dercoord.sessions import window_sessions

#: Winter months for the choice of the day.
WINTER_MONTHS = (12, 1, 2)


@dataclass
class Window:
    """Steps [start_step, start_step + n_steps) of the profile year; EV days start at its start."""

    start_step: int
    n_steps: int = STEPS_PER_DAY

    @property
    def rows(self) -> slice:
        return slice(self.start_step, self.start_step + self.n_steps)

    def start_hour(self, step_h: float) -> float:
        return (self.start_step * step_h) % 24.0


@dataclass
class YearScan:
    """Outcome of a year scan. ``steps`` has one row per profile step (time index)."""

    grid: str
    n_nodes: int
    n_branches: int
    steps: pd.DataFrame  # min_vm_pu, max_vm_pu, max_loading_percent, losses_kw, n_violations,
    #                      converged; unbalanced scans also max_vuf_percent (phases: worst of three)
    days: pd.DataFrame   # per day: min_vm_pu, max_loading_percent, violating_steps, score
    seconds_power_flow: float
    seconds_total: float

    def worst_day(self, months: tuple[int, ...] | None = None) -> pd.Timestamp:
        """The day with the highest violation score, optionally restricted to some months."""
        days = self.days
        if months is not None:
            days = days[days.index.month.isin(months)]
        return days["score"].idxmax()


def scan_year(grid: str = "1-LV-rural3--2-sw", *, v_min_pu: float = 0.9, v_max_pu: float = 1.1,
              loading_max_percent: float = 100.0, net=None) -> YearScan:
    """Uncontrolled power flow over the whole profile year of SimBench grid ``grid``.

    Limits: voltages in pu, loading in percent of the branch rating.
    """
    started = time.perf_counter()
    net = load_simbench(grid) if net is None else net
    data = from_pandapower(net, name=grid)
    data["limits"] = {"v_min_pu": v_min_pu, "v_max_pu": v_max_pu,
                      "loading_max_percent": loading_max_percent}
    case = Case.from_dict(data)
    profiles = absolute_profiles(net)
    p_kw, q_kvar = profile_injections(case, net, profiles)
    solved = time.perf_counter()
    batch = case.handle.power_flow_batch(p_kw, q_kvar)
    seconds_pf = time.perf_counter() - solved
    steps = _step_table(batch, non_slack(case), case.handle.limits,
                        _time_index(profiles, batch.vm_pu.shape[0]))
    return YearScan(grid, case.handle.n_nodes, case.handle.n_lines + case.handle.n_transformers,
                    steps, _day_table(steps), seconds_pf, time.perf_counter() - started)


def _time_index(profiles: dict, n_steps: int) -> pd.DatetimeIndex:
    frame = profiles[("load", "p_mw")]
    if isinstance(frame.index, pd.DatetimeIndex):
        return frame.index
    return pd.date_range("2016-01-01", periods=n_steps, freq="15min")


def non_slack(case: Case) -> np.ndarray:
    """Mask of the case's nodes that are not the slack (node order of the results)."""
    return np.asarray(case.handle.node_ids) != case.data["slack"]["node"]


def _step_table(batch, non_slack_nodes: np.ndarray, limits: dict,
                index: pd.DatetimeIndex) -> pd.DataFrame:
    """Per step of a batched power flow: extremes over non-slack nodes and every violation of
    the limits (as the step's trigger counts them: no tolerance)."""
    return _limit_table(np.asarray(batch.vm_pu)[:, non_slack_nodes],
                        np.asarray(batch.loading_percent), batch, limits, index)


def _limit_table(vm: np.ndarray, loading: np.ndarray, batch, limits: dict,
                 index: pd.DatetimeIndex) -> pd.DataFrame:
    """The step table of voltages (steps x checked values, pu) and loadings (steps x checked
    values, %): one violation per value outside its limit."""
    n_violations = ((vm < limits["v_min_pu"]).sum(axis=1) + (vm > limits["v_max_pu"]).sum(axis=1)
                    + (loading > limits["loading_max_percent"]).sum(axis=1))
    return pd.DataFrame({
        "min_vm_pu": vm.min(axis=1),
        "max_vm_pu": vm.max(axis=1),
        "max_loading_percent": loading.max(axis=1),
        "losses_kw": np.asarray(batch.losses_kw),
        "n_violations": n_violations,
        "converged": np.array([s == "converged" for s in batch.status]),
    }, index=index)


def _day_table(steps: pd.DataFrame) -> pd.DataFrame:
    by_day = steps.groupby(steps.index.normalize())
    days = pd.DataFrame({
        "min_vm_pu": by_day["min_vm_pu"].min(),
        "max_loading_percent": by_day["max_loading_percent"].max(),
        "violating_steps": by_day["n_violations"].apply(lambda s: int((s > 0).sum())),
        "violations": by_day["n_violations"].sum(),
    })
    # Score: how many element-steps are violated; ties broken by the worst voltage.
    days["score"] = days["violations"] + (1.0 - days["min_vm_pu"]).clip(lower=0.0)
    return days


def year_scan(scenario: Scenario, start_hour: float = 8.0, phased_case: dict | None = None
              ) -> tuple[YearScan, np.ndarray]:
    """Uncontrolled power flow over the whole year at 100 % penetration, in one batched call,
    on what actually happens (the scenario's actual series where its forecasts are not perfect).

    EVs charge uncontrolled in day-windows starting at ``start_hour`` (one session each). Days are
    ranked over those day-windows (08:00 to 08:00 by default) so that a night is not split.
    ``phased_case``: the scenario's case dict with phase data (``dercoord.phasing``): the same
    devices in the unbalanced power flow, every limit checked per phase and conductor.
    Returns the scan and the EV power used (steps x households).
    """
    started = time.perf_counter()
    step_h = scenario.params.step_h
    first = int(round(start_hour / step_h))
    ev_kw = np.zeros_like(scenario.base_p_kw)
    sessions = window_sessions(scenario, first, scenario.n_steps - first)
    ev_kw[first:] = uncontrolled_ev_kw(sessions, scenario.n_steps - first, step_h)
    if phased_case is None:
        p_kw, q_kvar = uncontrolled_injections(scenario, slice(None), ev_kw)
        solved = time.perf_counter()
        batch = scenario.case.handle.power_flow_batch(p_kw, q_kvar)
        seconds_pf = time.perf_counter() - solved
        steps = _step_table(batch, non_slack(scenario.case), scenario.case.handle.limits,
                            scenario.time_index)
    else:
        p_kw, q_kvar = uncontrolled_injections_3ph(scenario, slice(None), ev_kw, phased_case)
        case = Case.from_dict(phased_case)
        solved = time.perf_counter()
        batch = case.handle.power_flow_3ph_batch(p_kw, q_kvar)
        seconds_pf = time.perf_counter() - solved
        steps = _step_table_3ph(batch, non_slack(case), case.handle.limits, scenario.time_index)
    shifted = steps.copy()
    shifted.index = steps.index - pd.Timedelta(hours=start_hour)
    days = _day_table(shifted)
    handle = scenario.case.handle
    scan = YearScan(scenario.grid, handle.n_nodes, handle.n_lines + handle.n_transformers,
                    steps, days, seconds_pf, time.perf_counter() - started)
    return scan, ev_kw


def _step_table_3ph(batch, non_slack_nodes: np.ndarray, limits: dict,
                    index: pd.DatetimeIndex) -> pd.DataFrame:
    """:func:`_step_table` of an unbalanced batch: extremes over every phase of the non-slack
    nodes and every conductor; a violation is one phase of a node or one conductor (or a
    node's VUF above ``vuf_max_percent`` where the case sets it)."""
    vm = np.asarray(batch.vm_pu)[:, non_slack_nodes, :].reshape(len(index), -1)
    loading = np.concatenate([np.asarray(batch.line_loading_percent),
                              np.asarray(batch.trafo_loading_percent)], axis=1)
    table = _limit_table(vm, loading.reshape(len(index), -1), batch, limits, index)
    vuf = np.asarray(batch.vuf_percent)[:, non_slack_nodes]
    if limits.get("vuf_max_percent") is not None:
        table["n_violations"] += (vuf > limits["vuf_max_percent"]).sum(axis=1)
    table["max_vuf_percent"] = vuf.max(axis=1)
    return table


def worst_winter_window(scan: YearScan, scenario: Scenario, start_hour: float = 8.0,
                        months: tuple[int, ...] = WINTER_MONTHS) -> Window:
    """The 96-step window from ``start_hour`` of the winter day with the highest score."""
    days = scan.days[scan.days.index.month.isin(months)]
    last_start = scenario.time_index[-1] - pd.Timedelta(hours=24) + pd.Timedelta(
        hours=scenario.params.step_h)
    days = days[days.index + pd.Timedelta(hours=start_hour) <= last_start]
    day = days["score"].idxmax()
    return window_of_day(scenario, day, start_hour)


def window_of_day(scenario: Scenario, day, start_hour: float = 8.0,
                  n_steps: int = STEPS_PER_DAY) -> Window:
    """The window of ``n_steps`` starting at ``start_hour`` on ``day`` (date or 'YYYY-MM-DD')."""
    stamp = pd.Timestamp(day).normalize() + pd.Timedelta(hours=start_hour)
    start = int(scenario.time_index.get_loc(stamp))
    if start + n_steps > scenario.n_steps:
        raise Error(f"window {stamp} + {n_steps} steps runs past the profile year")
    return Window(start, n_steps)


def write_scan(scan: YearScan, out_dir: Path) -> list[Path]:
    """Per-step CSV, per-day CSV and a PNG of the year; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    steps_csv, days_csv, png = (out_dir / "scan_steps.csv", out_dir / "scan_days.csv",
                                out_dir / "scan_year.png")
    scan.steps.to_csv(steps_csv, index_label="time")
    scan.days.to_csv(days_csv, index_label="day")
    fig, (ax_v, ax_l) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    ax_v.plot(scan.steps.index, scan.steps["min_vm_pu"], lw=0.4, label="min voltage")
    ax_v.plot(scan.steps.index, scan.steps["max_vm_pu"], lw=0.4, label="max voltage")
    ax_v.set_ylabel("voltage (pu)")
    ax_v.legend(loc="lower left")
    ax_l.plot(scan.steps.index, scan.steps["max_loading_percent"], lw=0.4, color="C3")
    ax_l.set_ylabel("max branch loading (%)")
    fig.suptitle(f"{scan.grid}: uncontrolled year ({scan.n_nodes} nodes)")
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return [steps_csv, days_csv, png]
