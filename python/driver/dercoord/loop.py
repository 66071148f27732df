"""The closed loop of the case study (model.md section 7).

Each step of a window: forecast (base load, PV) and schedules (EV from its remaining energy, heat
pump from its profile plus catch-up) -> ``StepSession.step`` (power flow; if a limit is
violated, coordination and its re-check rounds) -> implement the set-points (the grid state of
what was implemented is the session's last power flow) -> update EV energy and tank
temperatures.

The case is bound once per window (``dercoord._core.StepSession``): a step passes only arrays
in household order, no JSON, no network rebuild; the coordination model's structure is rebuilt
only when the device layout changes. A step without a violation costs one power flow, a
coordinated one R + 1 for R solves (each followed by its re-check). Each coordinated step starts
its solve from the solver point of the last coordinated step (``LoopOptions.warm_start``; the
step's ``warm_start`` column says whether it was used). Every step is recorded, whatever its
status. The year scan and the choice of the window are in ``dercoord.scan``.

On a three-phase case (``LoopOptions.phased_case``, e.g. from ``dercoord.assign_phases``) every
step is judged in the unbalanced power flow, each device on its phase: the state at the
schedules and the state of what was implemented, the violations per phase and conductor, the
voltage unbalance. ``decision="unbalanced"`` (the default there) decides on the unbalanced grid
(the step session on the phased case: its LinDist3Flow model, re-checked in the unbalanced
power flow); ``decision="balanced"`` decides with the balanced model and judges its set-points
in three phases (``dercoord.phase_states``), which is what a balanced coordination would do on
the real grid. Without control the schedules are judged in three phases (the session on the
phased case, never coordinating).
"""
from __future__ import annotations

import mmap
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from dercoord import _core
from dercoord.devices import EvFleet, TankFleet
from dercoord.errors import Error, input_error
from dercoord.scan import Window, window_of_day, worst_winter_window, year_scan  # noqa: F401
from dercoord.case import Case
from dercoord.phase_states import PhaseJudge
from dercoord.scenario import Scenario
from dercoord.sessions import window_sessions

#: Options of a second coordination when the first one's set-points still violate a limit in
#: the power flow (its re-check rounds ran out): more rounds, wider tightening per round.
RETRY_COORDINATION_OPTIONS = {"max_recheck_rounds": 8, "tighten_margin_vm_pu": 1e-3,
                              "tighten_margin_loading_percent": 0.5}
#: ... and, when the first one's solver did not converge (e.g. Ipopt's iteration limit), with
#: Ipopt's other linear solver: on a phased rural1 winter step the three-phase model stops at
#: 500 iterations with ldl and solves in 61 with MUMPS.
RETRY_LINEAR_SOLVER = {"ldl": "mumps", "mumps": "ldl"}
_CONVERGED = ("solved", "solved_acceptable")


# ----------------------------------------------------------------------------------- the loop


@dataclass
class LoopOptions:
    control: bool = True
    coordination: dict = field(default_factory=dict)   # keyword options of StepSession.step
    progress: bool = True
    #: Start each coordination solve from the previous coordinated step's solver point (same
    #: optimum to the solver's tolerance, a fraction of the iterations), and reuse that solve's
    #: Ipopt application and LDL' ordering where the model's sparsity is the same
    #: (docs/coordination.md, "Warm start").
    warm_start: bool = True
    #: Safety margin: the coordination aims at limits this much inside the case's (voltage pu
    #: on each side, loading percentage points), against forecast error. The KPIs are always
    #: checked against the case's own limits.
    margin_vm_pu: float = 0.0
    margin_loading_percent: float = 0.0
    #: The scenario's case dict with phase data (``dercoord.assign_phases``; its households in
    #: the scenario's order): every step is judged in the unbalanced power flow.
    phased_case: dict | None = None
    #: With ``phased_case``: "unbalanced" (default) decides on the unbalanced grid, "balanced"
    #: with the balanced model (its set-points judged in three phases).
    decision: str | None = None

    def decision_model(self) -> str:
        """The model the coordination decides on: "balanced" or "unbalanced"."""
        if self.decision not in (None, "balanced", "unbalanced"):
            raise Error(f"decision must be 'balanced' or 'unbalanced', got {self.decision!r}")
        if self.phased_case is None:
            if self.decision == "unbalanced":
                raise Error("decision 'unbalanced' needs a phased_case (the grid's phases)")
            return "balanced"
        return self.decision or "unbalanced"


#: The phase model the steps were judged in, per run: "balanced" or "unbalanced".
JUDGED_BALANCED, JUDGED_UNBALANCED = "balanced", "unbalanced"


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
    #: "balanced", or "unbalanced": then vm_pu* are (steps x nodes x 3), loading_percent*
    #: (steps x branches x 3), per phase a, b, c, and the steps carry the VUF.
    phase_model: str = JUDGED_BALANCED
    #: The model the coordination decided on ("balanced" or "unbalanced").
    decision: str = JUDGED_BALANCED
    phased_case: dict | None = None
    #: The limits the implemented states were checked against (the case's own, no margins).
    limits: dict | None = None

    @property
    def three_phase(self) -> bool:
        return self.phase_model == JUDGED_UNBALANCED

    @property
    def time_index(self) -> pd.DatetimeIndex:
        return self.scenario.time_index[self.window.rows]


_HOUSEHOLD_FIELDS = ("p_load_kw", "q_load_kvar", "pv_p_fore_kw", "pv_p_kw", "pv_q_kvar",
                     "ev_p_sched_kw", "ev_p_kw", "ev_q_kvar", "ev_soc", "ev_departure_step",
                     "hp_p_profile_kw", "hp_p_sched_kw", "hp_p_kw", "hp_q_kvar",
                     "hp_temp_dev_degc")
#: What actually happened, recorded under the second name (equal to the forecasts where they
#: are perfect): base load, the PV's available power, the heat pump's demand profile.
_ACTUAL_FIELDS = {"p_load_kw": "p_load_actual_kw", "q_load_kvar": "q_load_actual_kvar",
                  "pv_p_kw": "pv_p_available_kw", "hp_p_profile_kw": "hp_p_profile_actual_kw"}


def run_window(scenario: Scenario, window: Window, options: LoopOptions | None = None
               ) -> LoopResult:
    """Run the window step by step (with control, or without: schedules implemented as they are)."""
    from tqdm import tqdm

    options = options or LoopOptions()
    _require_window_in(scenario, window)
    started = time.perf_counter()
    params = scenario.params
    ev = EvFleet(window_sessions(scenario, window.start_step, window.n_steps), params.step_h)
    tanks = TankFleet(scenario.hp_p_max_kw, scenario.tank_volume_l, params.hp_cop, params.step_h)
    context = _context(scenario, window, options)
    label = f"{scenario.grid} {'controlled' if options.control else 'uncontrolled'}"
    for k in tqdm(range(window.n_steps), desc=label, unit="step", disable=not options.progress,
                  leave=False):
        _one_step(context, k, ev, tanks)
    return context.recorder.result(ev, tanks, options.control, time.perf_counter() - started,
                                   context)


def _require_window_in(scenario: Scenario, window: Window) -> None:
    end = window.start_step + window.n_steps
    if window.start_step < 0 or window.n_steps < 1 or end > scenario.n_steps:
        raise input_error("window", f"steps {window.start_step} to {end - 1} are not within "
                          f"the scenario's {scenario.n_steps} steps (0 to {scenario.n_steps - 1})")


@dataclass
class _Context:
    """What every step of one run shares: the decision session, and how steps are judged."""

    scenario: Scenario
    window: Window
    options: LoopOptions
    session: object                  # dercoord._core.StepSession of the decision model
    judge: PhaseJudge | None         # three-phase judge of balanced set-points (or None)
    limits: dict                     # the limits the implemented state is checked against
    decision: str
    phase_model: str
    recorder: "_Recorder"


def _context(scenario: Scenario, window: Window, options: LoopOptions) -> _Context:
    """The session and the judging of a run: the decision session's own states (the balanced
    grid; or the session on the phased case, deciding on the unbalanced grid or, without
    control, judging the schedules there), or, when the balanced model decides on a
    three-phase grid, the balanced session with a three-phase judge."""
    decision = options.decision_model()
    phased = options.phased_case is not None
    judged_on = Case.from_dict(options.phased_case) if phased else scenario.case
    balanced_decides = decision == JUDGED_BALANCED and options.control
    decides_on = scenario.case if balanced_decides else judged_on
    session = _core.StepSession(_decision_case(decides_on, options).handle,
                                warm_start=options.warm_start)
    judge = PhaseJudge(scenario, options.phased_case) if phased and balanced_decides else None
    phase_model = JUDGED_UNBALANCED if phased else JUDGED_BALANCED
    return _Context(scenario, window, options, session, judge, dict(judged_on.handle.limits),
                    decision, phase_model, _Recorder(scenario, window))


def _decision_case(case: Case, options: LoopOptions) -> Case:
    """The case the coordination decides on: ``case`` with the safety margins."""
    if options.margin_vm_pu == 0.0 and options.margin_loading_percent == 0.0:
        return case
    limits = dict(case.handle.limits)
    limits.update({
        "v_min_pu": limits["v_min_pu"] + options.margin_vm_pu,
        "v_max_pu": limits["v_max_pu"] - options.margin_vm_pu,
        "loading_max_percent": limits["loading_max_percent"] - options.margin_loading_percent})
    return case.with_changes(limits=limits)


@dataclass
class _Flow:
    """A grid state with its arrays (balanced: (nodes,), (branches,); three-phase: x 3)."""

    state: object
    vm_pu: np.ndarray
    loading_percent: np.ndarray


def _before(context: _Context, plan: dict, result) -> _Flow:
    """The grid at the schedules: the step's own before-state, or the three-phase judge's."""
    if context.judge is None:
        return _Flow(result.before, result.vm_pu_before, result.loading_percent_before)
    return _flow(context.judge.of_schedules(_step_inputs(plan)))


def _decided(context: _Context, plan: dict, result, before: _Flow) -> _Flow:
    """What the decision's set-points give on the forecasts: the step's own after-state, or the
    three-phase judge's (the before-state itself where nothing was coordinated)."""
    if context.judge is None:
        return _Flow(result.after, result.vm_pu_after, result.loading_percent_after)
    if not result.coordinated:
        return before
    return _flow(context.judge.of_step(plan["p_load_kw"], plan["q_load_kvar"], result))


def _flow(phase_flow) -> _Flow:
    return _Flow(phase_flow.state, phase_flow.vm_pu, phase_flow.loading_percent)


def _one_step(context: _Context, k: int, ev: EvFleet, tanks: TankFleet) -> None:
    step_started = time.perf_counter()
    scenario, options, session = context.scenario, context.options, context.session
    row = context.window.start_step + k
    plan = _step_plan(scenario, row, k, ev, tanks, context.window.n_steps)
    result, outcome = _step(session, plan, options.coordination, options.control)
    before = _before(context, plan, result)
    decided = _decided(context, plan, result, before)
    if result.coordinated and _n_violations(decided.state) != 0:
        result, outcome, decided = _retry_coordination(context, plan, result, outcome, decided,
                                                       before)
    setpoints = _setpoints_of_step(result)
    actual = _implemented(context, row, result, setpoints, plan, decided)
    ev.apply(k, setpoints["ev_p_kw"])
    tanks.apply(setpoints["hp_p_kw"], actual["hp_p_profile_kw"])
    outcome["time_step_s"] = time.perf_counter() - step_started
    context.recorder.add(k, plan, setpoints, result, outcome, actual, before, decided)


def _implemented(context: _Context, row: int, result, setpoints: dict, plan: dict,
                 decided: _Flow) -> dict:
    """What happened in the step: the actual base loads, PV and heat demand, and the power
    flow of the set-points under them (the decided state where the forecasts are perfect).
    The PV gives the actual sun, capped by its set-point only where it was curtailed;
    ``setpoints["pv_p_kw"]`` becomes what it gave."""
    scenario = context.scenario
    if scenario.actual is None:
        return {"p_load_kw": plan["p_load_kw"], "q_load_kvar": plan["q_load_kvar"],
                "pv_p_kw": plan["pv_p_fore_kw"], "hp_p_profile_kw": plan["hp_p_profile_kw"],
                "state": decided.state, "vm_pu": decided.vm_pu,
                "loading_percent": decided.loading_percent}
    sun_kw = np.minimum(scenario.actual["pv_p_fore_kw"][row], scenario.ratings["pv_s_kva"])
    curtailed = result.p_pv_dn_kw > 0.0
    setpoints["pv_p_kw"] = np.where(curtailed, np.minimum(setpoints["pv_p_kw"], sun_kw), sun_kw)
    p_load = scenario.actual["base_p_kw"][row]
    q_load = scenario.actual["base_q_kvar"][row]
    if context.judge is None:
        flow = context.session.implemented_power_flow(p_load, q_load, result,
                                                      p_pv_kw=setpoints["pv_p_kw"],
                                                      limits=context.limits)
    else:
        flow = context.judge.of_step(p_load, q_load, result, p_pv_kw=setpoints["pv_p_kw"])
    return {"p_load_kw": p_load, "q_load_kvar": q_load, "pv_p_kw": sun_kw,
            "hp_p_profile_kw": scenario.actual["hp_p_profile_kw"][row], "state": flow.state,
            "vm_pu": flow.vm_pu, "loading_percent": flow.loading_percent}


def _step_plan(scenario: Scenario, row: int, k: int, ev: EvFleet, tanks: TankFleet,
               n_steps: int) -> dict:
    """Forecasts, schedules and states of every household for step ``k`` of the window, each
    within its device's rating (a forecast above an inverter's rating is what it can give).
    Steps are counted in the window (t = k + 1, of ``n_steps``); each EV carries its own
    departure for the cost term c0 (1 - SoC) / (T_dep - t + 1)."""
    profile_kw = scenario.hp_p_profile_kw[row]
    ratings = scenario.ratings
    return {
        "p_load_kw": scenario.base_p_kw[row], "q_load_kvar": scenario.base_q_kvar[row],
        "pv_p_fore_kw": np.minimum(scenario.pv_p_fore_kw[row], ratings["pv_s_kva"]),
        "ev_p_sched_kw": np.minimum(ev.schedule_kw(k), ratings["ev_s_kva"]),
        "ev_soc": np.clip(ev.soc(k), 0.0, 1.0),
        "ev_departure_step": ev.departure_step_at(k),
        "hp_p_profile_kw": profile_kw,
        "hp_p_sched_kw": np.clip(tanks.schedule_kw(profile_kw), 0.0, ratings["hp_p_max_kw"]),
        "hp_temp_dev_degc": tanks.temp_dev_degc.copy(),
        "t": k + 1, "t_max": max(n_steps, k + 1),
    }


def _step(session, plan: dict, options: dict, control: bool = True):
    """One step of the session on the plan: (typed step result, the step table's columns).
    A step the coordination refuses (e.g. a meshed grid) is recorded with its reason as the
    status, and the schedules stand; inputs the case refuses raise."""
    started = time.perf_counter()
    inputs = _step_inputs(plan)
    try:
        result = session.step(**inputs, control=control, **options)
    except (Error, _core.Error, RuntimeError, ValueError) as exc:
        result = session.step(**inputs, control=False)
        return result, {"coordinated": False, "status": f"error: {exc}",
                        "time_coordination_s": time.perf_counter() - started}
    # feasible: the step's own after-state meets every limit (what was implemented is in the
    # implemented_* columns, which differ where the forecasts were wrong).
    counts = {"power_flow_solves": result.power_flow_solves,
              "structure_builds": result.structure_builds, "feasible": result.feasible}
    if not result.coordinated:
        return result, {"coordinated": False, "status": "not_needed", **counts}
    return result, {
        "coordinated": True, "status": result.status.name,
        "ipopt_status": result.ipopt_status, "iterations": result.iterations,
        "rounds": len(result.rounds), "warm_start": result.warm_start,
        "relaxation_gap_max_pu": result.relaxation_gap_max_pu,
        "unmet_limits": len(result.unmet_limits),
        "objective_eur_per_h": result.objective.total_eur_per_h,
        "time_solve_s": result.timings_s["solve"],
        "time_coordination_s": time.perf_counter() - started, **counts,
        "socp": {"socp_vm_pu": np.asarray(result.socp_vm_pu),
                 "socp_loading_percent": np.asarray(result.socp_loading_percent)},
    }


def _step_inputs(plan: dict) -> dict:
    """The keyword arguments of ``StepSession.step`` for a plan."""
    return {"p_load_kw": plan["p_load_kw"], "q_load_kvar": plan["q_load_kvar"],
            "pv_p_fore_kw": plan["pv_p_fore_kw"], "ev_p_sched_kw": plan["ev_p_sched_kw"],
            "ev_soc": plan["ev_soc"], "hp_p_set_kw": plan["hp_p_sched_kw"],
            "hp_temp_dev_degc": plan["hp_temp_dev_degc"], "t": int(plan["t"]),
            "t_max": int(plan["t_max"]),
            "ev_departure_step": np.asarray(plan["ev_departure_step"], np.int32)}


def _n_violations(state) -> int:
    """Violations of a grid state; -1 when its power flow did not converge."""
    if state.status != _core.PowerFlowStatus.converged:
        return -1
    return len(state.violations)


def _retry_coordination(context: _Context, plan: dict, result, outcome: dict,
                        decided: _Flow, before: _Flow):
    """Coordinate again with RETRY_COORDINATION_OPTIONS; keep whichever result violates less in
    the state it is judged in (three-phase where the run is; the step's ``retried`` column says
    it happened, ``status`` which one was kept). Returns (result, outcome, decided state)."""
    retry_options = {**context.options.coordination, **RETRY_COORDINATION_OPTIONS}
    if result.status.name not in _CONVERGED:
        solver = retry_options.get("linear_solver",
                                   _core.defaults()["coordination"]["linear_solver"])
        retry_options["linear_solver"] = RETRY_LINEAR_SOLVER.get(solver, solver)
    second, second_outcome = _step(context.session, plan, retry_options)
    second_decided = _decided(context, plan, second, before)
    first_n, second_n = _n_violations(decided.state), _n_violations(second_decided.state)
    first_time = outcome.get("time_coordination_s", 0.0)
    for count in ("power_flow_solves", "structure_builds"):
        second_outcome[count] = second_outcome.get(count, 0) + outcome.get(count, 0)
        outcome[count] = second_outcome[count]
    if second.coordinated and 0 <= second_n < first_n or (first_n < 0 <= second_n):
        second_outcome["retried"] = True
        second_outcome["time_coordination_s"] = (first_time
                                                 + second_outcome.get("time_coordination_s", 0.0))
        return second, second_outcome, second_decided
    outcome["retried"] = True
    outcome["status"] = f"{outcome['status']} (retry did not help)"
    return result, outcome, decided


def _setpoints_of_step(result) -> dict:
    return {"pv_p_kw": result.p_pv_kw, "pv_q_kvar": result.q_pv_kvar,
            "ev_p_kw": result.p_ev_kw, "ev_q_kvar": result.q_ev_kvar,
            "hp_p_kw": result.p_hp_kw, "hp_q_kvar": result.q_hp_kvar}


def step_case_dict(scenario: Scenario, plan: dict) -> dict:
    """The case of one step as a case dict (an export: a file ``dercoord_cli`` can replay):
    the scenario's case with this step's forecasts, schedules and states."""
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
    pv["p_fore_kw"] = float(plan["pv_p_fore_kw"][j])
    ev["p_sched_kw"] = float(plan["ev_p_sched_kw"][j])
    ev["soc"] = float(plan["ev_soc"][j])
    if "ev_departure_step" in plan and int(plan["ev_departure_step"][j]) > 0:
        ev["departure_step"] = int(plan["ev_departure_step"][j])
    hp["p_set_kw"] = float(plan["hp_p_sched_kw"][j])
    hp["temp_dev_degc"] = float(plan["hp_temp_dev_degc"][j])
    out.update(pv=pv, ev=ev, hp=hp)
    return out


# --------------------------------------------------------------------------------- recording


def _state_row(state) -> dict:
    """The step table's columns of one grid state (NaN extremes when it did not converge); the
    VUF is NaN on a balanced grid."""
    converged = state.status == _core.PowerFlowStatus.converged
    nan = float("nan")
    vuf = getattr(state, "vuf_max_percent", nan)
    return {"status": state.status.name, "n_violations": _n_violations(state),
            "min_vm_pu": state.vm_min_pu if converged else nan,
            "max_vm_pu": state.vm_max_pu if converged else nan,
            "max_loading_percent": state.loading_max_percent if converged else nan,
            "losses_kw": state.losses_kw if converged else nan,
            "max_vuf_percent": vuf if converged and vuf is not None else nan}


def _phase_counts(state) -> dict:
    """Violations of a three-phase state per phase ("unbalance" has none)."""
    phases = [getattr(v, "phase", None) for v in state.violations]
    return {f"n_violations_{p}": sum(1 for q in phases if q == p) for p in "abc"}


#: Household columns that are the scenario's own rows (forecast and actual series, unchanged by
#: the loop): the run's arrays are read-only views of them, not copies.
_SCENARIO_SERIES = {"p_load_kw": "base_p_kw", "q_load_kvar": "base_q_kvar",
                    "hp_p_profile_kw": "hp_p_profile_kw"}
#: ... and the ones the loop writes, step by step.
_STEP_FIELDS = tuple(name for name in _HOUSEHOLD_FIELDS if name not in _SCENARIO_SERIES)
_STEP_ACTUAL_FIELDS = {name: recorded for name, recorded in _ACTUAL_FIELDS.items()
                       if name not in _SCENARIO_SERIES}


def _write_once_array(shape: tuple) -> np.ndarray:
    """A zeroed float array for results written once per step, in pages of the kernel's own
    choosing. numpy asks for transparent huge pages on large arrays; on a machine whose memory is
    fragmented (a long-running VM) the kernel then compacts memory at each first touch, and a
    year's result arrays took 4-10 s to fill instead of 0.3 s (numpy/numpy#31590). A result
    written row by row gains nothing from huge pages."""
    n_bytes = int(np.prod(shape)) * np.dtype(float).itemsize
    if n_bytes == 0:
        return np.zeros(shape)
    return np.frombuffer(mmap.mmap(-1, n_bytes), dtype=float).reshape(shape)


def _scenario_view(series: np.ndarray, rows: slice) -> np.ndarray:
    view = series[rows]
    view.flags.writeable = False
    return view


class _Recorder:
    def __init__(self, scenario: Scenario, window: Window):
        self.scenario, self.window = scenario, window
        n, h = window.n_steps, scenario.n_households
        views = {}
        for name, series in _SCENARIO_SERIES.items():
            views[name] = _scenario_view(getattr(scenario, series), window.rows)
            views[_ACTUAL_FIELDS[name]] = _scenario_view(scenario.actual_of(series), window.rows)
        self.households = {name: views[name] if name in views else _write_once_array((n, h))
                           for name in _HOUSEHOLD_FIELDS + tuple(_ACTUAL_FIELDS.values())}
        # (steps x nodes) or (steps x nodes x 3), shaped by the first step's arrays.
        self.arrays: dict[str, np.ndarray] = {}
        self.rows: list[dict] = []
        self.socp: dict = {}

    def _store(self, name: str, k: int, values) -> None:
        values = np.asarray(values, float)
        if name not in self.arrays:
            self.arrays[name] = _write_once_array((self.window.n_steps,) + values.shape)
        self.arrays[name][k] = values

    def add(self, k: int, plan: dict, setpoints: dict, result, outcome: dict,
            actual: dict, before: "_Flow", decided: "_Flow") -> None:
        for name in _STEP_FIELDS:
            self.households[name][k] = plan[name] if name in plan else setpoints[name]
        for name, recorded in _STEP_ACTUAL_FIELDS.items():
            self.households[recorded][k] = actual[name]
        self._store("vm_schedule", k, before.vm_pu)
        self._store("vm", k, actual["vm_pu"])
        self._store("loading_schedule", k, before.loading_percent)
        self._store("loading", k, actual["loading_percent"])
        socp = outcome.pop("socp", None)
        if socp is not None:
            self.socp[k] = {**socp, "vm_pu": self.arrays["vm"][k].copy(),
                            "loading_percent": self.arrays["loading"][k].copy()}
        row = {"step": k, "t": plan["t"], "t_max": plan["t_max"], **outcome}
        three_phase = np.ndim(actual["vm_pu"]) == 2
        for prefix, state in (("schedule", before.state), ("implemented", actual["state"])):
            row.update({f"{prefix}_{key}": value for key, value in _state_row(state).items()})
            if three_phase:
                row.update({f"{prefix}_{key}": value
                            for key, value in _phase_counts(state).items()})
        # What the decision expected of its set-points (the forecast's after-state, judged as
        # the run is): a step violating only in the implemented state violates because the
        # forecast was wrong.
        row["decided_n_violations"] = _n_violations(decided.state)
        timings = result.timings_s
        row["time_power_flow_s"] = timings["power_flow_before"] + timings["recheck"]
        self.rows.append(row)

    def result(self, ev: EvFleet, tanks: TankFleet, controlled: bool,
               seconds: float, context: "_Context") -> LoopResult:
        steps = pd.DataFrame(self.rows)
        steps.index = self.scenario.time_index[self.window.rows]
        steps.index.name = "time"
        a = self.arrays
        return LoopResult(self.scenario, self.window, controlled, steps, self.households,
                          a["vm_schedule"], a["vm"], a["loading_schedule"], a["loading"],
                          self.socp, ev, tanks, seconds, phase_model=context.phase_model,
                          decision=context.decision if controlled else "none",
                          phased_case=context.options.phased_case, limits=context.limits)
