"""The real-time step from Python: ``dercoord.run_step(case, **options)``.

Power flow at the schedules, the limit check, the coordination SOCP only when a limit is
violated, its power-flow re-check rounds; the result is the dict of the step JSON
(docs/coordination.md, "Step result"), with household keys as the case's own household ids
(ints) and the node / branch vectors as numpy arrays in case order. Set-points are in kW / kvar.
A coordinated step also returns its ``"solver_point"``, the warm start of the next step.
``"feasible"`` says whether the after-state converged and violates no limit; ``"after_unmet"``
lists every limit it still violates with its ``"cause"`` (``soft_limit_slack``,
``rounds_exhausted``, ``solver_failure``, ``power_flow_not_converged``, ``not_controlled``;
docs/bad_input.md, section 11). ``"unmet_limits"`` keeps the SOCP's own unmet soft limits.

A case with ``"phase_model": "unbalanced"`` is decided on the three-phase model and judged in
the unbalanced power flow (docs/coordination.md, "Three-phase model (LinDist3Flow)"): the
result has ``"phase_model": "unbalanced"``, ``"vuf_max_percent"`` in ``"before"`` / ``"after"``,
a ``"phase"`` (``"a"``, ``"b"``, ``"c"``; None for ``unbalance``) on every violation and unmet
limit, and (nodes, 3) / (branches, 3) arrays for the voltages and loadings.
"""
from __future__ import annotations

import os

from dercoord.case import Case

__all__ = ["run_step", "StepSession", "SolveStatus", "PowerFlowStatus"]


#: StepSession: a case bound once and stepped with per-household arrays (README, "Python").
from dercoord._core import PowerFlowStatus, SolveStatus, StepSession  # noqa: E402


def run_step(case, warm_start=None, **options) -> dict:
    """Run one real-time step of `case`.

    Parameters
    ----------
    case : dercoord.Case, dict or path
        A ``Case`` (its parsed C++ network is reused across calls), a case dict, or the path of
        a case file.
    warm_start : dict, optional
        The result of an earlier step of the same grid (or its ``"solver_point"``): the solve
        starts where that one stopped (docs/coordination.md, "Warm start"). Only speed depends
        on it; the result's ``"warm_start"`` says whether it was used and if not, why. A
        malformed point raises ``dercoord.InputError`` naming ``warm_start.<key>``.
    **options
        Coordination options over the case's ``coordination`` object, e.g. ``tol``,
        ``max_recheck_rounds``, ``linear_solver="ldl" | "mumps"``, ``slack_penalty``,
        ``print_level`` (table in docs/coordination.md). Unknown names and bad values raise
        ``dercoord.InputError`` naming ``coordination.<name>``.
    """
    from dercoord import _core

    return _core.run_step(_as_case(case).handle, warm_start=warm_start, **options)


def _as_case(case) -> Case:
    if isinstance(case, Case):
        return case
    if isinstance(case, dict):
        return Case.from_dict(case)
    if isinstance(case, (str, os.PathLike)):
        return Case.load(case)
    raise TypeError(f"expected a dercoord.Case, a case dict or a path, got {type(case).__name__}")
