"""The closed loop of the case study (model.md section 7) and the year scan that picks its day.

Each step of a window: forecast (base load, PV) and schedules (EV from its remaining energy, heat
pump from its profile plus catch-up) -> power flow -> if a limit is violated, coordination
(``dercoord._core.run_step`` on the step's case) -> implement the set-points -> power flow of
what was implemented (the reported grid state) -> update EV energy and tank temperatures.

Steps without a violation cost one power flow (numpy injections, no JSON). A coordinated step
builds its case as JSON (about 2 ms on a 120-household grid), so no extra binding is needed.
Each coordinated step starts its solve from the solver point of the last coordinated step
(``LoopOptions.warm_start``; the step's ``warm_start`` column says whether it was used).
Every step is recorded, whatever its status.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from dercoord import _core
from dercoord.devices import EvFleet, TankFleet
from dercoord.errors import Error
from dercoord.scan import YearScan, _day_table
from dercoord.scenario import (STEPS_PER_DAY, Scenario, ev_sessions, uncontrolled_ev_kw,
                               uncontrolled_injections)

#: Violations below these are the solver's tolerance, not a grid problem (as the C++ re-check).
VOLTAGE_TOL_PU = 1e-6
LOADING_TOL_PERCENT = 1e-4
#: Options of a second coordination when the first one's set-points still violate a limit in
#: the power flow (its re-check rounds ran out): more rounds, wider tightening per round.
RETRY_COORDINATION_OPTIONS = {"max_recheck_rounds": 8, "tighten_margin_vm_pu": 1e-3,
                              "tighten_margin_loading_percent": 0.5}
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


# ----------------------------------------------------------------------------------- year scan


def year_scan(scenario: Scenario, start_hour: float = 8.0) -> tuple[YearScan, np.ndarray]:
    """Uncontrolled power flow over the whole year at 100 % penetration, in one batched call.

    EVs charge uncontrolled in day-windows starting at ``start_hour`` (one session each). Days are
    ranked over those day-windows (08:00 to 08:00 by default) so that a night is not split.
    Returns the scan and the EV power used (steps x households).
    """
    started = time.perf_counter()
    step_h = scenario.params.step_h
    first = int(round(start_hour / step_h))
    ev_kw = np.zeros_like(scenario.base_p_kw)
    sessions = ev_sessions(scenario.params, scenario.n_households, scenario.n_steps - first,
                           start_hour, _ev_rng(scenario))
    ev_kw[first:] = uncontrolled_ev_kw(sessions, scenario.n_steps - first, step_h)
    p_kw, q_kvar = uncontrolled_injections(scenario, slice(None), ev_kw)
    solved = time.perf_counter()
    batch = scenario.case.handle.power_flow_batch(p_kw, q_kvar)
    seconds_pf = time.perf_counter() - solved
    steps = _scan_steps(scenario, batch)
    shifted = steps.copy()
    shifted.index = steps.index - pd.Timedelta(hours=start_hour)
    days = _day_table(shifted)
    handle = scenario.case.handle
    scan = YearScan(scenario.grid, handle.n_nodes, handle.n_lines + handle.n_transformers,
                    steps, days, seconds_pf, time.perf_counter() - started)
    return scan, ev_kw


def _scan_steps(scenario: Scenario, batch) -> pd.DataFrame:
    limits = scenario.case.handle.limits
    vm = np.asarray(batch.vm_pu)[:, _non_slack(scenario)]
    loading = np.asarray(batch.loading_percent)
    n_violations = ((vm < limits["v_min_pu"]).sum(axis=1) + (vm > limits["v_max_pu"]).sum(axis=1)
                    + (loading > limits["loading_max_percent"]).sum(axis=1))
    return pd.DataFrame({
        "min_vm_pu": vm.min(axis=1), "max_vm_pu": vm.max(axis=1),
        "max_loading_percent": loading.max(axis=1),
        "losses_kw": np.asarray(batch.losses_kw), "n_violations": n_violations,
        "converged": np.array([s == "converged" for s in batch.status]),
    }, index=scenario.time_index)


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


def _ev_rng(scenario: Scenario) -> np.random.Generator:
    return np.random.default_rng([scenario.params.seed, 1])


def _non_slack(scenario: Scenario) -> np.ndarray:
    handle = scenario.case.handle
    return np.asarray(handle.node_ids) != scenario.case.data["slack"]["node"]


# ----------------------------------------------------------------------------------- the loop


@dataclass
class LoopOptions:
    control: bool = True
    coordination: dict = field(default_factory=dict)   # keyword options of run_step
    progress: bool = True
    #: Start each coordination solve from the previous coordinated step's solver point (same
    #: optimum to the solver's tolerance, a fraction of the iterations; docs/coordination.md).
    warm_start: bool = True


class _WarmStart:
    """The solver point the next coordinated step starts from (None: cold start)."""

    def __init__(self, enabled: bool):
        self.enabled, self.point = enabled, None

    def keep(self, step: dict) -> None:
        if self.enabled and step.get("solver_point") is not None:
            self.point = step["solver_point"]


@dataclass
class LoopResult:
    """Everything one run of a window produced; arrays are (steps x households) unless noted."""

    scenario: Scenario
    window: Window
    controlled: bool
    steps: pd.DataFrame                 # one row per step: statuses, grid state, timings
    households: dict                    # name -> (steps x H) array
    vm_pu_schedule: np.ndarray          # (steps x nodes) power flow at the schedules
    vm_pu: np.ndarray                   # (steps x nodes) power flow at what was implemented
    loading_percent_schedule: np.ndarray
    loading_percent: np.ndarray         # (steps x branches)
    socp: dict                          # step -> {socp_vm_pu, socp_loading_percent, ...}
    ev: EvFleet
    tanks: TankFleet
    seconds_total: float

    @property
    def time_index(self) -> pd.DatetimeIndex:
        return self.scenario.time_index[self.window.rows]


_HOUSEHOLD_FIELDS = ("p_load_kw", "q_load_kvar", "pv_p_fore_kw", "pv_p_kw", "pv_q_kvar",
                     "ev_p_sched_kw", "ev_p_kw", "ev_q_kvar", "ev_soc", "hp_p_profile_kw",
                     "hp_p_sched_kw", "hp_p_kw", "hp_q_kvar", "hp_temp_dev_degc")


def run_window(scenario: Scenario, window: Window, options: LoopOptions | None = None
               ) -> LoopResult:
    """Run the window step by step (with control, or without: schedules implemented as they are)."""
    from tqdm import tqdm

    options = options or LoopOptions()
    started = time.perf_counter()
    params = scenario.params
    sessions = ev_sessions(params, scenario.n_households, window.n_steps,
                           window.start_hour(params.step_h), _ev_rng(scenario))
    ev = EvFleet(sessions, params.step_h)
    tanks = TankFleet(scenario.hp_p_max_kw, scenario.tank_volume_l, params.hp_cop, params.step_h)
    recorder = _Recorder(scenario, window)
    warm = _WarmStart(options.warm_start)
    label = f"{scenario.grid} {'controlled' if options.control else 'uncontrolled'}"
    for k in tqdm(range(window.n_steps), desc=label, unit="step", disable=not options.progress,
                  leave=False):
        _one_step(scenario, window, k, ev, tanks, options, recorder, warm)
    return recorder.result(ev, tanks, options.control, time.perf_counter() - started)


def _one_step(scenario: Scenario, window: Window, k: int, ev: EvFleet, tanks: TankFleet,
              options: LoopOptions, recorder: "_Recorder", warm: _WarmStart) -> None:
    step_started = time.perf_counter()
    row = window.start_step + k
    plan = _step_plan(scenario, row, k, ev, tanks)
    pf_schedule = _power_flow(scenario, plan, _schedule_setpoints(scenario, plan))
    outcome = {"coordinated": False, "status": "not_needed"}
    setpoints = _schedule_setpoints(scenario, plan)
    if options.control and (pf_schedule["n_violations"] > 0 or not pf_schedule["converged"]):
        outcome, setpoints = _coordinate(scenario, plan, options.coordination, setpoints, warm)
    pf_implemented = _power_flow(scenario, plan, setpoints)
    if outcome["coordinated"] and pf_implemented["n_violations"] != 0:
        outcome, setpoints, pf_implemented = _retry_coordination(scenario, plan, options,
                                                                 outcome, setpoints,
                                                                 pf_implemented, warm)
    ev.apply(k, setpoints["ev_p_kw"])
    tanks.apply(setpoints["hp_p_kw"], plan["hp_p_profile_kw"])
    outcome["time_step_s"] = time.perf_counter() - step_started
    recorder.add(k, plan, setpoints, pf_schedule, pf_implemented, outcome)


def _step_plan(scenario: Scenario, row: int, k: int, ev: EvFleet, tanks: TankFleet) -> dict:
    """Forecasts, schedules and states of every household for step ``k`` of the window."""
    d = ev.day_of_step(k)
    day_start = int(ev.sessions.day_start_step[d])
    day_end = int(ev.sessions.departure_step[d].max())
    profile_kw = scenario.hp_p_profile_kw[row]
    return {
        "p_load_kw": scenario.base_p_kw[row], "q_load_kvar": scenario.base_q_kvar[row],
        "pv_p_fore_kw": scenario.pv_p_fore_kw[row],
        "ev_p_sched_kw": ev.schedule_kw(k), "ev_soc": ev.soc(k),
        "hp_p_profile_kw": profile_kw,
        "hp_p_sched_kw": np.minimum(tanks.schedule_kw(profile_kw), scenario.hp_p_max_kw),
        "hp_temp_dev_degc": tanks.temp_dev_degc.copy(),
        "t": k - day_start + 1, "t_max": day_end - day_start,
    }


def _schedule_setpoints(scenario: Scenario, plan: dict) -> dict:
    tan_hp = math.tan(math.acos(scenario.params.hp_pf))
    zeros = np.zeros(scenario.n_households)
    return {"pv_p_kw": plan["pv_p_fore_kw"].copy(), "pv_q_kvar": zeros.copy(),
            "ev_p_kw": plan["ev_p_sched_kw"].copy(), "ev_q_kvar": zeros.copy(),
            "hp_p_kw": plan["hp_p_sched_kw"].copy(),
            "hp_q_kvar": plan["hp_p_sched_kw"] * tan_hp}


def _power_flow(scenario: Scenario, plan: dict, setpoints: dict) -> dict:
    """Power flow of one step at given set-points, and its check against the case's limits."""
    p_kw = setpoints["pv_p_kw"] - plan["p_load_kw"] - setpoints["ev_p_kw"] - setpoints["hp_p_kw"]
    q_kvar = (setpoints["pv_q_kvar"] + setpoints["ev_q_kvar"] - setpoints["hp_q_kvar"]
              - plan["q_load_kvar"])
    handle = scenario.case.handle
    started = time.perf_counter()
    result = handle.power_flow(scenario.node_matrix(p_kw), scenario.node_matrix(q_kvar))
    seconds = time.perf_counter() - started
    vm = np.array(result.vm_pu)
    loading = np.array(result.loading_percent)
    return {"converged": bool(result.converged), "status": result.status, "vm_pu": vm,
            "loading_percent": loading, "losses_kw": float(result.losses_kw),
            "seconds": seconds, **_limit_check(scenario, vm, loading, bool(result.converged))}


def _limit_check(scenario: Scenario, vm_pu: np.ndarray, loading_percent: np.ndarray,
                 converged: bool) -> dict:
    limits = scenario.case.handle.limits
    vm = vm_pu[_non_slack(scenario)]
    if not converged:
        return {"n_violations": -1, "min_vm_pu": math.nan, "max_vm_pu": math.nan,
                "max_loading_percent": math.nan}
    n = (int((vm < limits["v_min_pu"] - VOLTAGE_TOL_PU).sum())
         + int((vm > limits["v_max_pu"] + VOLTAGE_TOL_PU).sum())
         + int((loading_percent > limits["loading_max_percent"] + LOADING_TOL_PERCENT).sum()))
    return {"n_violations": n, "min_vm_pu": float(vm.min()), "max_vm_pu": float(vm.max()),
            "max_loading_percent": float(loading_percent.max())}


# ------------------------------------------------------------------------------ coordination


def step_case_dict(scenario: Scenario, plan: dict) -> dict:
    """The case of one step: the scenario's case with this step's forecasts, schedules, states."""
    data = dict(scenario.case.data)
    households = []
    for j, household in enumerate(data["households"]):
        households.append(_household_of_step(household, plan, j))
    data["households"] = households
    data["step"] = {"t": int(plan["t"]), "t_max": int(plan["t_max"])}
    return data


def _household_of_step(household: dict, plan: dict, j: int) -> dict:
    out = dict(household)
    out.pop("meta", None)
    out["p_load_kw"] = float(plan["p_load_kw"][j])
    out["q_load_kvar"] = float(plan["q_load_kvar"][j])
    pv, ev, hp = dict(household["pv"]), dict(household["ev"]), dict(household["hp"])
    pv["p_fore_kw"] = min(float(plan["pv_p_fore_kw"][j]), pv["s_kva"])
    ev["p_sched_kw"] = min(float(plan["ev_p_sched_kw"][j]), ev["s_kva"])
    ev["soc"] = min(1.0, max(0.0, float(plan["ev_soc"][j])))
    hp["p_set_kw"] = min(max(0.0, float(plan["hp_p_sched_kw"][j])), hp["p_max_kw"])
    hp["temp_dev_degc"] = float(plan["hp_temp_dev_degc"][j])
    out.update(pv=pv, ev=ev, hp=hp)
    return out


def _retry_coordination(scenario: Scenario, plan: dict, options: LoopOptions, outcome: dict,
                        setpoints: dict, pf_implemented: dict,
                        warm: _WarmStart) -> tuple[dict, dict, dict]:
    """Coordinate again with RETRY_COORDINATION_OPTIONS; keep whichever result violates less
    (the step's ``retried`` column says it happened, ``status`` which one was kept)."""
    retry_options = {**options.coordination, **RETRY_COORDINATION_OPTIONS}
    second, second_setpoints = _coordinate(scenario, plan, retry_options, setpoints, warm)
    second_pf = _power_flow(scenario, plan, second_setpoints)
    first_time = outcome.get("time_coordination_s", 0.0)
    if second["coordinated"] and 0 <= second_pf["n_violations"] < pf_implemented["n_violations"] \
            or (pf_implemented["n_violations"] < 0 <= second_pf["n_violations"]):
        second["retried"] = True
        second["time_coordination_s"] = first_time + second.get("time_coordination_s", 0.0)
        return second, second_setpoints, second_pf
    outcome["retried"] = True
    outcome["status"] = f"{outcome['status']} (retry did not help)"
    return outcome, setpoints, pf_implemented


def _coordinate(scenario: Scenario, plan: dict, options: dict, schedule: dict,
                warm: _WarmStart) -> tuple[dict, dict]:
    """run_step on the step's case; on failure the schedules stand and the status says why."""
    started = time.perf_counter()
    try:
        handle = _core.CaseHandle.from_json(json.dumps(step_case_dict(scenario, plan)))
        seconds_case = time.perf_counter() - started
        step = _core.run_step(handle, warm_start=warm.point, **options)
        warm.keep(step)
    except (Error, _core.Error, RuntimeError, ValueError) as exc:
        return {"coordinated": False, "status": f"error: {exc}",
                "time_coordination_s": time.perf_counter() - started}, schedule
    setpoints = _setpoints_of_step(scenario, step)
    outcome = {
        "coordinated": bool(step["coordinated"]), "status": str(step["status"]),
        "ipopt_status": step.get("ipopt_status"), "iterations": step.get("iterations"),
        "rounds": len(step.get("rounds", [])),
        "warm_start": str(step.get("warm_start", "none")),
        "relaxation_gap_max_pu": step.get("relaxation_gap_max_pu"),
        "unmet_limits": len(step.get("unmet_limits", [])),
        "objective_eur_per_h": _objective_total(step.get("objective_eur_per_h")),
        "time_case_json_s": seconds_case,
        "time_solve_s": step.get("timings_s", {}).get("solve"),
        "time_coordination_s": time.perf_counter() - started,
        "socp": {"socp_vm_pu": np.asarray(step["socp_vm_pu"]),
                 "socp_loading_percent": np.asarray(step["socp_loading_percent"])},
    }
    return outcome, setpoints


def _objective_total(objective):
    if isinstance(objective, dict):
        return float(objective.get("total", sum(v for v in objective.values()
                                                if isinstance(v, (int, float)))))
    return objective


def _setpoints_of_step(scenario: Scenario, step: dict) -> dict:
    by_id = step["households"]
    names = {"pv_p_kw": "p_pv_kw", "pv_q_kvar": "q_pv_kvar", "ev_p_kw": "p_ev_kw",
             "ev_q_kvar": "q_ev_kvar", "hp_p_kw": "p_hp_kw", "hp_q_kvar": "q_hp_kvar"}
    out = {}
    for mine, theirs in names.items():
        out[mine] = np.array([float(by_id[int(i)][theirs]) for i in scenario.household_ids])
    for name in ("pv_p_kw", "ev_p_kw", "hp_p_kw"):
        out[name] = np.maximum(out[name], 0.0)
    return out


# --------------------------------------------------------------------------------- recording


class _Recorder:
    def __init__(self, scenario: Scenario, window: Window):
        self.scenario, self.window = scenario, window
        n, h = window.n_steps, scenario.n_households
        handle = scenario.case.handle
        n_nodes, n_branches = handle.n_nodes, handle.n_lines + handle.n_transformers
        self.households = {name: np.zeros((n, h)) for name in _HOUSEHOLD_FIELDS}
        self.vm_schedule, self.vm = np.zeros((n, n_nodes)), np.zeros((n, n_nodes))
        self.loading_schedule = np.zeros((n, n_branches))
        self.loading = np.zeros((n, n_branches))
        self.rows: list[dict] = []
        self.socp: dict = {}

    def add(self, k: int, plan: dict, setpoints: dict, before: dict, after: dict,
            outcome: dict) -> None:
        for name in _HOUSEHOLD_FIELDS:
            self.households[name][k] = plan[name] if name in plan else setpoints[name]
        self.vm_schedule[k], self.vm[k] = before["vm_pu"], after["vm_pu"]
        self.loading_schedule[k], self.loading[k] = before["loading_percent"], after["loading_percent"]
        socp = outcome.pop("socp", None)
        if socp is not None:
            self.socp[k] = {**socp, "vm_pu": after["vm_pu"],
                            "loading_percent": after["loading_percent"]}
        row = {"step": k, "t": plan["t"], **outcome}
        for prefix, pf in (("schedule", before), ("implemented", after)):
            for key in ("status", "n_violations", "min_vm_pu", "max_vm_pu",
                        "max_loading_percent", "losses_kw"):
                row[f"{prefix}_{key}"] = pf[key]
        row["time_power_flow_s"] = before["seconds"] + after["seconds"]
        self.rows.append(row)

    def result(self, ev: EvFleet, tanks: TankFleet, controlled: bool,
               seconds: float) -> LoopResult:
        steps = pd.DataFrame(self.rows)
        steps.index = self.scenario.time_index[self.window.rows]
        steps.index.name = "time"
        return LoopResult(self.scenario, self.window, controlled, steps, self.households,
                          self.vm_schedule, self.vm, self.loading_schedule, self.loading,
                          self.socp, ev, tanks, seconds)
