"""The three-phase grid state of a step decided by the balanced model.

A closed loop on a three-phase case (``LoopOptions.phased_case``) judges every step in the
unbalanced power flow. When the balanced model decides (``decision="balanced"``), its
set-points (per household, the same order as the phased case) are evaluated by a step session
bound to the phased case: the state at the schedules is that session's own power flow of the
step's inputs (``step(..., control=False)``), the state of the set-points its
``implemented_power_flow`` (each device on its phase, a three-phase one a third on each;
docs/three_phase.md). Violations are those of the step's re-check: every phase of every
non-slack node, every conductor, and the VUF where the case sets ``limits.vuf_max_percent``,
beyond the re-check tolerances.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dercoord import _core
from dercoord.case import Case
from dercoord.scenario import Scenario


@dataclass
class PhaseFlow:
    """A three-phase grid state (``GridState``) with its arrays: vm_pu (nodes, 3),
    loading_percent (branches, 3)."""

    state: object
    vm_pu: np.ndarray
    loading_percent: np.ndarray


class PhaseJudge:
    """The unbalanced power flow of a balanced step's schedules and set-points, on
    ``phased_case`` (the scenario's case dict with phase data; its households and nodes in the
    scenario's order)."""

    def __init__(self, scenario: Scenario, phased_case: dict):
        self.case = Case.from_dict(phased_case)
        handle = self.case.handle
        if list(handle.household_ids) != list(scenario.household_ids):
            raise ValueError("phased_case: its households must be the scenario's, in the same "
                             "order (dercoord.assign_phases(scenario.case) gives such a case)")
        if list(handle.node_ids) != list(scenario.case.handle.node_ids):
            raise ValueError("phased_case: its nodes must be the scenario's, in the same order")
        self.limits = dict(handle.limits)
        self.session = _core.StepSession(handle)

    def of_schedules(self, inputs: dict) -> PhaseFlow:
        """The state with every device at its schedule: ``inputs`` are the step's keyword
        arguments (``StepSession.step``)."""
        result = self.session.step(**inputs, control=False)
        return PhaseFlow(result.before, np.asarray(result.vm_pu_before),
                         np.asarray(result.loading_percent_before))

    def of_step(self, p_load_kw, q_load_kvar, result, p_pv_kw=None) -> PhaseFlow:
        """The state of a (balanced) step result's set-points under these base loads (kW /
        kvar per household); ``p_pv_kw`` replaces the PV set-points by what the PV gave."""
        flow = self.session.implemented_power_flow(p_load_kw, q_load_kvar, result,
                                                   p_pv_kw=p_pv_kw, limits=self.limits)
        return PhaseFlow(flow.state, np.asarray(flow.vm_pu), np.asarray(flow.loading_percent))
