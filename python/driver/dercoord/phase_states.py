"""The three-phase grid state of a step: schedules or set-points, each device on its phase.

A closed loop on a three-phase case (``LoopOptions.phased_case``) judges every step in the
unbalanced power flow: the state at the schedules (before) and at what was implemented. When
the balanced model decides, its set-points (per household, the same order as the phased case)
are put on the phases of the phased case here and solved by the unbalanced power flow
(``CaseHandle.power_flow_3ph``). A single-phase device puts all of its power on its phase, a
three-phase one (``"abc"``) a third on each (docs/three_phase.md).

Violations are counted as the step's re-check counts them: a phase voltage of a non-slack node
beyond its limit by more than ``recheck_tol_vm_pu``, a conductor above its loading limit by more
than ``recheck_tol_loading_percent``, a node's VUF above ``limits.vuf_max_percent`` (when the
case sets it).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dercoord import _core
from dercoord.case import Case
from dercoord.scenario import PHASES, Scenario, device_phases

_TOLERANCES = _core.defaults()["coordination"]
VOLTAGE_TOL_PU = _TOLERANCES["recheck_tol_vm_pu"]
LOADING_TOL_PERCENT = _TOLERANCES["recheck_tol_loading_percent"]


@dataclass
class PhaseBreach:
    """One violated limit of a three-phase state (as ``LimitBreach``: kind, phase, value)."""

    kind: str            # "under_voltage", "over_voltage", "overloading", "unbalance"
    phase: str | None    # "a", "b", "c"; None for "unbalance"
    index: int           # node or branch position (branches: lines, then transformers)
    value: float
    limit: float


@dataclass
class PhaseState:
    """The grid state of one unbalanced power flow, shaped like the step's ``GridState``."""

    status: object                       # dercoord._core.PowerFlowStatus
    vm_min_pu: float                     # over every phase of the non-slack nodes
    vm_max_pu: float
    loading_max_percent: float           # over every conductor
    losses_kw: float
    vuf_max_percent: float               # over the non-slack nodes
    violations: list = field(default_factory=list)


@dataclass
class PhaseFlow:
    """A three-phase state with its arrays: vm_pu (nodes, 3), loading_percent (branches, 3)."""

    state: PhaseState
    vm_pu: np.ndarray
    loading_percent: np.ndarray
    vuf_percent: np.ndarray              # (nodes,)


class PhaseJudge:
    """Solves the unbalanced power flow of a step's schedules or set-points on ``phased_case``
    (the scenario's case dict with phase data; its households in the scenario's order)."""

    def __init__(self, scenario: Scenario, phased_case: dict):
        self.case = Case.from_dict(phased_case)
        handle = self.case.handle
        if list(handle.household_ids) != list(scenario.household_ids):
            raise ValueError("phased_case: its households must be the scenario's, in the same "
                             "order (dercoord.assign_phases(scenario.case) gives such a case)")
        if list(handle.node_ids) != list(scenario.case.handle.node_ids):
            raise ValueError("phased_case: its nodes must be the scenario's, in the same order")
        self.limits = dict(handle.limits)
        self.node_position = np.asarray(scenario.node_position)
        self.n_nodes = handle.n_nodes
        self.non_slack = np.asarray(handle.node_ids) != self.case.data["slack"]["node"]
        phases = device_phases(phased_case)
        self.phases = {kind: phases[kind] for kind in ("base", "pv", "ev", "hp")}
        self._balanced = _core.StepSession(scenario.case.handle)

    # ------------------------------------------------------------------ injections per phase

    def node_injections(self, values: dict) -> tuple[np.ndarray, np.ndarray]:
        """(nodes, 3) kW and kvar (generation positive) of per-household values:
        ``{kind: (p_kw, q_kvar)}`` with kind "base", "pv", "ev", "hp" and every value already
        signed as an injection."""
        p_kw, q_kvar = np.zeros((self.n_nodes, 3)), np.zeros((self.n_nodes, 3))
        for kind, (p, q) in values.items():
            _put(p_kw, self.node_position, self.phases[kind], p)
            _put(q_kvar, self.node_position, self.phases[kind], q)
        return p_kw, q_kvar

    def of_setpoints(self, p_load_kw, q_load_kvar, setpoints: dict) -> PhaseFlow:
        """The state of base loads and device set-points (kW / kvar per household, consumption
        of load, EV and heat pump positive; PV and EV reactive power as injections, the heat
        pump's as consumption: the step result's conventions)."""
        values = {"base": (-np.asarray(p_load_kw), -np.asarray(q_load_kvar)),
                  "pv": (setpoints["pv_p_kw"], setpoints["pv_q_kvar"]),
                  "ev": (-np.asarray(setpoints["ev_p_kw"]), setpoints["ev_q_kvar"]),
                  "hp": (-np.asarray(setpoints["hp_p_kw"]), -np.asarray(setpoints["hp_q_kvar"]))}
        return self.solve(*self.node_injections(values))

    def of_schedules(self, plan: dict) -> PhaseFlow:
        """The state with every device at its schedule (the step's before-state), each phase's
        injection by the core's own power-factor arithmetic."""
        series = (("base", plan["p_load_kw"]), ("base", plan["q_load_kvar"]),
                  ("pv", plan["pv_p_fore_kw"]), ("ev", plan["ev_p_sched_kw"]),
                  ("hp", plan["hp_p_sched_kw"]))
        p_kw, q_kvar = np.zeros((self.n_nodes, 3)), np.zeros((self.n_nodes, 3))
        for k, phase in enumerate(PHASES + ("abc",)):
            masked = [np.asarray(v, float)[None, :] * (self.phases[kind] == phase)
                      for kind, v in series]
            p, q = self._balanced.scheduled_injections(*masked)
            columns = [k] if k < 3 else [0, 1, 2]
            share = 1.0 if k < 3 else 1.0 / 3.0
            p_kw[:, columns] += share * p[0][:, None]
            q_kvar[:, columns] += share * q[0][:, None]
        return self.solve(p_kw, q_kvar)

    # ----------------------------------------------------------------------------- the state

    def solve(self, p_kw: np.ndarray, q_kvar: np.ndarray) -> PhaseFlow:
        flow = self.case.handle.power_flow_3ph(p_kw, q_kvar)
        vm = np.asarray(flow.vm_pu)
        loading = np.concatenate([np.asarray(flow.line_loading_percent).reshape(-1, 3),
                                  np.asarray(flow.trafo_loading_percent).reshape(-1, 3)])
        vuf = np.asarray(flow.vuf_percent)
        status = _status(flow.status)
        converged = status == _core.PowerFlowStatus.converged
        nan = float("nan")
        checked = vm[self.non_slack]
        state = PhaseState(
            status=status,
            vm_min_pu=float(checked.min()) if converged else nan,
            vm_max_pu=float(checked.max()) if converged else nan,
            loading_max_percent=float(loading.max()) if converged and loading.size else nan,
            losses_kw=float(flow.losses_kw) if converged else nan,
            vuf_max_percent=float(vuf[self.non_slack].max()) if converged else nan,
            violations=breaches(vm, loading, vuf, self.non_slack, self.limits) if converged
            else [])
        return PhaseFlow(state, vm, loading, vuf)


def _status(status) -> "_core.PowerFlowStatus":
    """The unbalanced power flow's status (a name) as the step's enum."""
    if isinstance(status, str):
        return _core.PowerFlowStatus.__members__[status]
    return status


def _put(target: np.ndarray, node_position: np.ndarray, phases: np.ndarray,
         values) -> None:
    """Add per-household ``values`` to (nodes, 3) ``target``: on the household's phase, or a
    third on each for "abc"."""
    values = np.broadcast_to(np.asarray(values, float), node_position.shape)
    for k, phase in enumerate(PHASES):
        on = phases == phase
        np.add.at(target[:, k], node_position[on], values[on])
    three = phases == "abc"
    for k in range(3):
        np.add.at(target[:, k], node_position[three], values[three] / 3.0)


def breaches(vm_pu: np.ndarray, loading_percent: np.ndarray, vuf_percent: np.ndarray,
             non_slack: np.ndarray, limits: dict) -> list[PhaseBreach]:
    """Every violated limit of a state: (nodes, 3) voltages, (branches, 3) loadings,
    (nodes,) VUF, with the re-check tolerances."""
    out = []
    rows = np.flatnonzero(non_slack)
    checks = (("under_voltage", vm_pu[rows] < limits["v_min_pu"] - VOLTAGE_TOL_PU,
               vm_pu[rows], limits["v_min_pu"], rows),
              ("over_voltage", vm_pu[rows] > limits["v_max_pu"] + VOLTAGE_TOL_PU,
               vm_pu[rows], limits["v_max_pu"], rows),
              ("overloading", loading_percent > limits["loading_max_percent"]
               + LOADING_TOL_PERCENT, loading_percent, limits["loading_max_percent"],
               np.arange(len(loading_percent))))
    for kind, mask, values, limit, index in checks:
        for i, k in zip(*np.nonzero(mask)):
            out.append(PhaseBreach(kind, PHASES[k], int(index[i]), float(values[i, k]), limit))
    vuf_max = limits.get("vuf_max_percent")
    if vuf_max is not None:
        for i in rows[vuf_percent[rows] > vuf_max]:
            out.append(PhaseBreach("unbalance", None, int(i), float(vuf_percent[i]), vuf_max))
    return out
