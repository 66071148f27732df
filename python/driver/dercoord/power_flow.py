"""Power flow through the C++ core, with pandapower-style result tables on demand.

``power_flow(case)`` solves one operating point (the case's scheduled household injections, or
the node injections you pass) with the backward-forward sweep of ``dercoord._core``;
``power_flow_batch(case, p_kw, q_kvar)`` solves many steps (steps x nodes) in one C++ call.

The wrappers hold the core result and build nothing up front (a solve stays in microseconds).
The numpy arrays are the core's own (dercoord units: kW, kvar, A, deg). The tables are built
on first access (``functools.cached_property``) in pandapower's names and units (MW, Mvar,
kA), indexed by the case's element ids, which the pandapower importer takes from the net's
indices, so ``result.res_line`` lines up with ``net.res_line``:

- ``res_bus``: ``vm_pu``, ``va_degree``;
- ``res_line``: ``p_from_mw, q_from_mvar, p_to_mw, q_to_mvar, pl_mw, ql_mvar, i_from_ka,
  i_to_ka, i_ka, vm_from_pu, va_from_degree, vm_to_pu, va_to_degree, loading_percent``;
- ``res_trafo``: ``p_hv_mw, q_hv_mvar, p_lv_mw, q_lv_mvar, pl_mw, ql_mvar, i_hv_ka, i_lv_ka,
  vm_hv_pu, va_hv_degree, vm_lv_pu, va_lv_degree, loading_percent``.

"from"/"to" are the line's own ``from_node``/``to_node``; for transformers, from = HV side.

Three-phase cases (``"phase_model": "unbalanced"``, docs/three_phase.md) are solved by the
unbalanced engine (``CaseHandle.power_flow_3ph``); ``power_flow`` then returns a
:class:`PowerFlow3phResult` with pandapower's three-phase tables (``res_bus_3ph``,
``res_line_3ph``, ``res_trafo_3ph``) and ``power_flow_batch`` a :class:`PowerFlow3phBatchResult`.
``phase_model="balanced"`` / ``"unbalanced"`` overrides the case's own choice. Injections of the
unbalanced engine are (nodes, 3) per phase (a, b, c; batch: (steps, nodes, 3)).

Tables of a result that did not converge raise :class:`PowerFlowNotConverged` (its numbers are
not a solution); the raw arrays stay readable for diagnosis.
"""
from __future__ import annotations

from functools import cached_property

import numpy as np
import pandas as pd

from dercoord.case import Case
from dercoord.errors import Error, InputError

__all__ = ["PowerFlow3phBatchResult", "PowerFlow3phResult", "PowerFlowBatchResult",
           "PowerFlowNotConverged", "PowerFlowResult", "power_flow", "power_flow_batch"]

PHASES = ("a", "b", "c")


class PowerFlowNotConverged(Error):
    """Raised when the tables of a power flow that did not converge are requested."""


def power_flow(case, *, p_kw=None, q_kvar=None, tol_pu: float | None = None,
               max_iter: int | None = None, method: str | None = None,
               verify: bool | None = None, phase_model: str | None = None):
    """Solve one power flow.

    Parameters
    ----------
    case : dercoord.case.Case or dict
        The network (a dict is read with ``Case.from_dict``; pass a ``Case`` to reuse its
        parsed network across calls).
    p_kw, q_kvar : array_like, shape (nodes,), optional
        Net injection per node (case node order, generation positive, kW / kvar); default: the
        case's scheduled household injections. Unbalanced: shape (nodes, 3), per phase a, b, c.
    tol_pu : float, optional
        Convergence tolerance on the largest voltage update (pu); default: the case's
        ``power_flow.tol_pu`` (1e-10 unless the case sets it).
    max_iter : int, optional
        Iteration cap; default: the case's ``power_flow.max_iter`` (100 unless the case sets it).
    method : {"auto", "sweep", "newton"}, optional
        Default: the case's ``power_flow.method`` ("auto": sweep on radial grids with Newton as
        fallback, Newton on meshed ones). ``result.method`` says which ran and why.
    verify : bool, optional
        Also solve with the other engine and report ``result.verify_max_dv_pu`` (balanced only).
    phase_model : {"balanced", "unbalanced"}, optional
        Default: the case's ``phase_model``. "unbalanced" solves the three-phase power flow.

    Returns
    -------
    PowerFlowResult, or PowerFlow3phResult for the unbalanced power flow
    """
    case = as_case(case)
    if _unbalanced(case, phase_model, "power_flow"):
        if verify:
            raise InputError("power_flow: verify is available for the balanced power flow only")
        p_kw, q_kvar = _phase_arrays(case, p_kw, q_kvar, batch=False)
        solve = _require_3ph(case, "power_flow_3ph")
        core = solve(p_kw, q_kvar, tol_pu=tol_pu, max_iter=max_iter, method=method)
        return PowerFlow3phResult(core, case)
    p_kw, q_kvar = _node_vectors(case, p_kw, q_kvar)
    core = case.handle.power_flow(p_kw, q_kvar, tol_pu=tol_pu, max_iter=max_iter,
                                  method=method, verify=verify)
    return PowerFlowResult(core, case)


def power_flow_batch(case, p_kw, q_kvar, *, tol_pu: float | None = None,
                     max_iter: int | None = None,
                     index=None, method: str | None = None,
                     verify: bool | None = None, phase_model: str | None = None):
    """Solve many steps of one network in one call (each step starts from the previous one).

    Parameters
    ----------
    case : dercoord.case.Case or dict
    p_kw, q_kvar : array_like, shape (steps, nodes)
        Net injections (case node order, generation positive, kW / kvar). Unbalanced: shape
        (steps, nodes, 3).
    tol_pu, max_iter : optional
        As for :func:`power_flow` (default: the case's ``power_flow`` options).
    index : array_like, optional
        Row labels (e.g. time stamps) for the frames; default ``0 ... steps-1``.
    method, verify, phase_model
        As for :func:`power_flow`.

    Returns
    -------
    PowerFlowBatchResult, or PowerFlow3phBatchResult for the unbalanced power flow
    """
    case = as_case(case)
    if _unbalanced(case, phase_model, "power_flow_batch"):
        if verify:
            raise InputError("power_flow_batch: verify is available for the balanced power "
                             "flow only")
        p_kw, q_kvar = _phase_arrays(case, p_kw, q_kvar, batch=True)
        solve = _require_3ph(case, "power_flow_3ph_batch")
        core = solve(p_kw, q_kvar, tol_pu=tol_pu, max_iter=max_iter, method=method)
        return PowerFlow3phBatchResult(core, case, index)
    p_kw, q_kvar = _step_matrices(case, p_kw, q_kvar)
    core = case.handle.power_flow_batch(p_kw, q_kvar, tol_pu=tol_pu, max_iter=max_iter,
                                        method=method, verify=verify)
    return PowerFlowBatchResult(core, case, index)


def as_case(case) -> Case:
    """A ``Case`` as it is, a case dict read with ``Case.from_dict``."""
    if isinstance(case, Case):
        return case
    if isinstance(case, dict):
        return Case.from_dict(case)
    raise TypeError(f"expected a dercoord.case.Case or a case dict, got {type(case).__name__}")


def _unbalanced(case: Case, phase_model: str | None, where: str) -> bool:
    if phase_model is None:
        phase_model = case.data.get("phase_model", "balanced")
    if phase_model not in ("balanced", "unbalanced"):
        raise InputError(f"{where}: phase_model must be 'balanced' or 'unbalanced', got "
                         f"{phase_model!r}")
    return phase_model == "unbalanced"


def _require_3ph(case: Case, name: str):
    solve = getattr(case.handle, name, None)
    if solve is None:
        raise Error(f"this build of dercoord._core has no three-phase power flow "
                    f"(CaseHandle.{name}); rebuild the package from a source tree that has it")
    return solve


def _phase_arrays(case: Case, p_kw, q_kvar, *, batch: bool):
    """(nodes, 3) or (steps, nodes, 3) float arrays, or (None, None) for the scheduled ones."""
    where = "power_flow_batch" if batch else "power_flow"
    if p_kw is None and q_kvar is None and not batch:
        return None, None
    if p_kw is None or q_kvar is None:
        raise InputError(f"{where}: pass both p_kw and q_kvar" + ("" if batch else ", or neither"))
    n_nodes = case.handle.n_nodes
    arrays = [_real_array(where, name, v) for name, v in (("p_kw", p_kw), ("q_kvar", q_kvar))]
    expected = "(steps, %d, 3)" % n_nodes if batch else "(%d, 3)" % n_nodes
    for name, array in zip(("p_kw", "q_kvar"), arrays):
        ok = (array.ndim == 3 and array.shape[1:] == (n_nodes, 3)) if batch \
            else array.shape == (n_nodes, 3)
        if not ok:
            raise InputError(f"{where}: {name} has shape {array.shape}, expected {expected} "
                             f"(per node and phase a, b, c, kW / kvar)")
    if arrays[0].shape != arrays[1].shape:
        raise InputError(f"{where}: p_kw {arrays[0].shape} and q_kvar {arrays[1].shape} "
                         f"differ in shape")
    return arrays


def _refuse_elements(where: str, name: str, values) -> None:
    """Lists, tuples and object arrays: the elements' own types (numpy would make ``True`` 1.0
    and ``"1.5"`` 1.5 without a word)."""
    for x in np.asarray(values, dtype=object).ravel():
        if isinstance(x, (bool, np.bool_)):
            raise InputError(f"{where}: {name} holds a boolean ({x!r}); pass numbers (kW / kvar)")
        if isinstance(x, (str, bytes)):
            raise ValueError(f"{where}: {name} holds text ({x!r}); pass numbers (kW / kvar)")
        if isinstance(x, (complex, np.complexfloating)):
            raise InputError(f"{where}: {name} is complex; pass active power (kW) and reactive "
                             f"power (kvar) as two real arrays")


def _real_array(where: str, name: str, values) -> np.ndarray:
    """float64, C-contiguous. Refused: complex (casting would drop the imaginary part), masked
    entries (np.asarray would drop the mask), booleans (InputError), text (ValueError)."""
    if isinstance(values, np.ma.MaskedArray):
        if np.ma.getmaskarray(values).any():
            raise InputError(f"{where}: {name} is a masked array with masked entries; fill them "
                             f"(.filled(value)) or drop those steps: the mask would be ignored")
        values = values.filled()
    if not isinstance(values, np.ndarray) or values.dtype == object:
        _refuse_elements(where, name, values)
    array = np.asarray(values)
    if np.iscomplexobj(array):
        raise InputError(f"{where}: {name} is complex; pass active power (kW) and reactive "
                         f"power (kvar) as two real arrays")
    if array.dtype.kind == "b":
        raise InputError(f"{where}: {name} is a boolean array; pass numbers (kW / kvar)")
    if array.dtype.kind in "USV":
        raise ValueError(f"{where}: {name} holds text (dtype {array.dtype}); pass numbers (kW / kvar)")
    if array.dtype.kind in "mM":
        raise InputError(f"{where}: {name} holds times (dtype {array.dtype}); pass numbers (kW / kvar)")
    return np.ascontiguousarray(array, dtype=np.float64)


def _node_vectors(case: Case, p_kw, q_kvar):
    if p_kw is None and q_kvar is None:
        return None, None
    if p_kw is None or q_kvar is None:
        raise InputError("power_flow: pass both p_kw and q_kvar, or neither")
    n_nodes = case.handle.n_nodes
    vectors = [_real_array("power_flow", name, v) for name, v in (("p_kw", p_kw), ("q_kvar", q_kvar))]
    for name, vector in zip(("p_kw", "q_kvar"), vectors):
        if vector.shape != (n_nodes,):
            raise InputError(f"power_flow: {name} has shape {vector.shape}, expected "
                             f"({n_nodes},) (one value per node)")
    return vectors


def _step_matrices(case: Case, p_kw, q_kvar):
    n_nodes = case.handle.n_nodes
    matrices = [_real_array("power_flow_batch", name, m)
                for name, m in (("p_kw", p_kw), ("q_kvar", q_kvar))]
    for name, matrix in zip(("p_kw", "q_kvar"), matrices):
        if matrix.ndim != 2 or matrix.shape[1] != n_nodes:
            raise InputError(f"power_flow_batch: {name} has shape {matrix.shape}, expected "
                             f"(steps, {n_nodes})")
    if matrices[0].shape != matrices[1].shape:
        raise InputError(f"power_flow_batch: p_kw {matrices[0].shape} and q_kvar "
                         f"{matrices[1].shape} differ in shape")
    return matrices


class _Layout:
    """Element ids and terminal node positions of a case, in the core's result order."""

    def __init__(self, case: Case):
        handle = case.handle
        self.node_ids = np.asarray(handle.node_ids)
        self.line_ids = np.asarray(handle.line_ids)
        self.trafo_ids = np.asarray(handle.trafo_ids)
        self.n_lines = len(self.line_ids)
        position = {int(node_id): i for i, node_id in enumerate(self.node_ids)}
        data = case.data
        self.line_from = np.array([position[l["from_node"]] for l in data.get("lines", [])],
                                  dtype=np.int64)
        self.line_to = np.array([position[l["to_node"]] for l in data.get("lines", [])],
                                dtype=np.int64)
        self.trafo_hv = np.array([position[t["hv_node"]] for t in data.get("transformers", [])],
                                 dtype=np.int64)
        self.trafo_lv = np.array([position[t["lv_node"]] for t in data.get("transformers", [])],
                                 dtype=np.int64)


class _SolvedPoint:
    """What both single-point results share: the core result and the case, status, engine,
    losses and slack power, and the layout of the tables."""

    def __init__(self, core, case: Case):
        self.core = core
        self.case = case

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(status={self.status!r}, iterations={self.iterations}, "
                f"losses_kw={self.losses_kw:.6g})")

    status = property(lambda self: self.core.status, doc="'converged' or why not (str).")
    converged = property(lambda self: bool(self.core.converged), doc="Whether it converged.")
    iterations = property(lambda self: int(self.core.iterations), doc="Iterations done.")
    method = property(lambda self: self.core.method, doc="Engine that ran: sweep or newton.")
    method_reason = property(lambda self: self.core.method_reason, doc="Why that engine ran.")
    losses_kw = property(lambda self: float(self.core.losses_kw), doc="Active losses (kW).")
    p_slack_kw = property(lambda self: float(self.core.p_slack_kw), doc="Slack P (kW).")
    q_slack_kvar = property(lambda self: float(self.core.q_slack_kvar), doc="Slack Q (kvar).")

    def _require_converged(self, table: str) -> None:
        if not self.converged:
            raise PowerFlowNotConverged(
                f"{table}: the power flow did not converge (status '{self.status}' after "
                f"{self.iterations} iterations); its numbers are not a solution")

    @cached_property
    def _layout(self) -> _Layout:
        return _Layout(self.case)


class PowerFlowResult(_SolvedPoint):
    """One solved operating point (wraps ``dercoord._core.PowerFlowResult``).

    Attributes are the core's arrays (node arrays in case node order; branch arrays: lines
    first, then transformers, case order): ``vm_pu``, ``va_deg``, ``i_from_a``, ``i_to_a``,
    ``loading_percent``, ``p_from_kw``, ``q_from_kvar``, ``p_to_kw``, ``q_to_kvar``; scalars
    ``losses_kw``, ``p_slack_kw``, ``q_slack_kvar``; ``violations``; ``status``, ``converged``,
    ``iterations``. Tables: ``res_bus``, ``res_line``, ``res_trafo`` (see the module docstring).
    """

    vm_pu = property(lambda self: self.core.vm_pu, doc="Voltage magnitude per node (pu).")
    va_deg = property(lambda self: self.core.va_deg, doc="Voltage angle per node (deg).")
    i_from_a = property(lambda self: self.core.i_from_a, doc="Current at the from/HV end (A).")
    i_to_a = property(lambda self: self.core.i_to_a, doc="Current at the to/LV end (A).")
    loading_percent = property(lambda self: self.core.loading_percent,
                               doc="Max over ends of current / rating (%).")
    p_from_kw = property(lambda self: self.core.p_from_kw, doc="P into the from end (kW).")
    q_from_kvar = property(lambda self: self.core.q_from_kvar, doc="Q into the from end (kvar).")
    p_to_kw = property(lambda self: self.core.p_to_kw, doc="P into the to end (kW).")
    q_to_kvar = property(lambda self: self.core.q_to_kvar, doc="Q into the to end (kvar).")
    violations = property(lambda self: list(self.core.violations),
                          doc="(kind, element, id, value, limit) tuples.")
    verify_max_dv_pu = property(lambda self: float(self.core.verify_max_dv_pu),
                                doc="Largest |dV| against the other engine (pu); NaN if not run.")

    @cached_property
    def res_bus(self) -> pd.DataFrame:
        """Per node (index = node id): ``vm_pu``, ``va_degree``."""
        self._require_converged("res_bus")
        index = pd.Index(self._layout.node_ids, name="bus")
        return pd.DataFrame({"vm_pu": self.vm_pu, "va_degree": self.va_deg}, index=index)

    @cached_property
    def res_line(self) -> pd.DataFrame:
        """Per line (index = line id), pandapower's ``res_line`` columns and units."""
        self._require_converged("res_line")
        layout = self._layout
        lines = slice(0, layout.n_lines)
        columns = _branch_columns(self, lines, ("from", "to"), layout.line_from, layout.line_to)
        return pd.DataFrame(columns, index=pd.Index(layout.line_ids, name="line"))

    @cached_property
    def res_trafo(self) -> pd.DataFrame:
        """Per transformer (index = transformer id), pandapower's ``res_trafo`` columns."""
        self._require_converged("res_trafo")
        layout = self._layout
        trafos = slice(layout.n_lines, None)
        columns = _branch_columns(self, trafos, ("hv", "lv"), layout.trafo_hv, layout.trafo_lv)
        return pd.DataFrame(columns, index=pd.Index(layout.trafo_ids, name="trafo"))


def _branch_columns(result: PowerFlowResult, rows: slice, ends: tuple[str, str],
                    from_nodes: np.ndarray, to_nodes: np.ndarray) -> dict[str, np.ndarray]:
    """pandapower branch columns (MW, Mvar, kA) for the branch rows ``rows``."""
    a, b = ends
    p_from_mw, p_to_mw = result.p_from_kw[rows] / 1e3, result.p_to_kw[rows] / 1e3
    q_from_mvar, q_to_mvar = result.q_from_kvar[rows] / 1e3, result.q_to_kvar[rows] / 1e3
    i_from_ka, i_to_ka = result.i_from_a[rows] / 1e3, result.i_to_a[rows] / 1e3
    columns = {
        f"p_{a}_mw": p_from_mw, f"q_{a}_mvar": q_from_mvar,
        f"p_{b}_mw": p_to_mw, f"q_{b}_mvar": q_to_mvar,
        "pl_mw": p_from_mw + p_to_mw, "ql_mvar": q_from_mvar + q_to_mvar,
        f"i_{a}_ka": i_from_ka, f"i_{b}_ka": i_to_ka,
    }
    if a == "from":
        columns["i_ka"] = np.maximum(i_from_ka, i_to_ka)
    columns.update({
        f"vm_{a}_pu": result.vm_pu[from_nodes], f"va_{a}_degree": result.va_deg[from_nodes],
        f"vm_{b}_pu": result.vm_pu[to_nodes], f"va_{b}_degree": result.va_deg[to_nodes],
        "loading_percent": result.loading_percent[rows],
    })
    return columns


class _BatchSteps:
    """What both batch results share: the core result, the case, the step index and the
    per-step status."""

    def __init__(self, core, case: Case, index=None):
        self.core = core
        self.case = case
        self.index = pd.RangeIndex(len(core.status), name="step") if index is None \
            else pd.Index(index)
        if len(self.index) != len(core.status):
            raise InputError(f"power_flow_batch: index has {len(self.index)} labels for "
                             f"{len(core.status)} steps")

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(steps={len(self)}, "
                f"n_not_converged={self.n_not_converged})")

    def __len__(self) -> int:
        return len(self.core.status)

    status = property(lambda self: list(self.core.status), doc="Status per step (str).")
    iterations = property(lambda self: np.asarray(self.core.iterations),
                          doc="Iterations per step.")
    n_not_converged = property(lambda self: int(self.core.n_not_converged),
                               doc="Steps that did not converge.")
    losses_kw = property(lambda self: np.asarray(self.core.losses_kw), doc="Per step (kW).")

    @cached_property
    def converged(self) -> np.ndarray:
        """Whether each step converged (bool array)."""
        return np.array([s == "converged" for s in self.core.status], dtype=bool)

    @cached_property
    def _layout(self) -> _Layout:
        return _Layout(self.case)


class PowerFlowBatchResult(_BatchSteps):
    """Many solved steps (wraps ``dercoord._core.PowerFlowBatchResult``).

    Arrays (rows = steps): ``vm_pu``, ``va_deg`` (steps x nodes); ``loading_percent``,
    ``i_from_a``, ``i_to_a``, ``p_from_kw``, ``q_from_kvar`` (steps x branches, lines first);
    ``losses_kw``, ``p_slack_kw``, ``iterations`` (per step); ``status`` (list of str),
    ``converged`` (bool per step), ``n_not_converged``.

    Frames on demand: ``bus_frame(q)``, ``line_frame(q)``, ``trafo_frame(q)`` give steps x
    element-id tables of an array attribute ``q``; rows of steps that did not converge are NaN.
    """

    _NODE_QUANTITIES = ("vm_pu", "va_deg")
    _BRANCH_QUANTITIES = ("loading_percent", "i_from_a", "i_to_a", "p_from_kw", "q_from_kvar")

    vm_pu = property(lambda self: self.core.vm_pu, doc="steps x nodes (pu).")
    va_deg = property(lambda self: self.core.va_deg, doc="steps x nodes (deg).")
    loading_percent = property(lambda self: self.core.loading_percent, doc="steps x branches (%).")
    i_from_a = property(lambda self: self.core.i_from_a, doc="steps x branches (A).")
    i_to_a = property(lambda self: self.core.i_to_a, doc="steps x branches (A).")
    p_from_kw = property(lambda self: self.core.p_from_kw, doc="steps x branches (kW).")
    q_from_kvar = property(lambda self: self.core.q_from_kvar, doc="steps x branches (kvar).")
    p_slack_kw = property(lambda self: np.asarray(self.core.p_slack_kw), doc="Per step (kW).")

    def bus_frame(self, quantity: str = "vm_pu") -> pd.DataFrame:
        """steps x node ids table of ``vm_pu`` or ``va_deg``."""
        _check_quantity(quantity, self._NODE_QUANTITIES)
        return self._frame(getattr(self, quantity), self._layout.node_ids, "bus")

    def line_frame(self, quantity: str = "loading_percent") -> pd.DataFrame:
        """steps x line ids table of a branch quantity (see the class docstring)."""
        _check_quantity(quantity, self._BRANCH_QUANTITIES)
        values = getattr(self, quantity)[:, :self._layout.n_lines]
        return self._frame(values, self._layout.line_ids, "line")

    def trafo_frame(self, quantity: str = "loading_percent") -> pd.DataFrame:
        """steps x transformer ids table of a branch quantity (from = HV side)."""
        _check_quantity(quantity, self._BRANCH_QUANTITIES)
        values = getattr(self, quantity)[:, self._layout.n_lines:]
        return self._frame(values, self._layout.trafo_ids, "trafo")

    def _frame(self, values: np.ndarray, ids: np.ndarray, element: str) -> pd.DataFrame:
        values = np.array(values, dtype=np.float64, copy=True)
        values[~self.converged] = np.nan
        return pd.DataFrame(values, index=self.index, columns=pd.Index(ids, name=element))


def _check_quantity(quantity: str, allowed: tuple[str, ...]) -> None:
    if quantity not in allowed:
        raise ValueError(f"unknown quantity '{quantity}'; choose one of {', '.join(allowed)}")


# --- three-phase results ---------------------------------------------------------------------

def _phase_frame(values: np.ndarray, index: pd.Index, pattern: str, unit_scale: float = 1.0
                 ) -> dict[str, np.ndarray]:
    """{pattern.format(phase): column} of an (elements, 3) array."""
    values = np.asarray(values, dtype=np.float64)
    return {pattern.format(p=p): values[:, k] * unit_scale for k, p in enumerate(PHASES)}


class PowerFlow3phResult(_SolvedPoint):
    """One solved three-phase operating point (wraps the core's ``power_flow_3ph`` result).

    Arrays are the core's, per phase a, b, c in the last axis: ``vm_pu``, ``va_deg``
    (nodes, 3; phase-to-neutral voltage in pu of ``vn_kv / sqrt(3)``), ``vuf_percent`` (nodes,;
    negative- over positive-sequence voltage), ``line_i_from_a``, ``line_i_to_a``,
    ``line_p_from_kw``, ``line_q_from_kvar``, ``line_p_to_kw``, ``line_q_to_kvar``,
    ``line_loading_percent`` (lines, 3) and the same with ``trafo_`` (from = HV side);
    ``losses_kw``, ``p_slack_kw``, ``q_slack_kvar``; ``status``, ``converged``,
    ``iterations``, ``method``, ``method_reason``; ``violations`` (list of dicts with ``kind``,
    ``element``, ``id``, ``phase``, ``value``, ``limit``).

    Tables in pandapower's three-phase names and units (MW, Mvar, kA), indexed by the case's
    element ids: ``res_bus_3ph`` (``vm_a_pu, va_a_degree, vm_b_pu, va_b_degree, vm_c_pu,
    va_c_degree, unbalance_percent``), ``res_line_3ph`` (``p_a_from_mw, q_a_from_mvar, ...,
    p_a_to_mw, ..., p_a_l_mw, q_a_l_mvar, ..., i_a_from_ka, i_a_to_ka, ..., i_a_ka, ...,
    loading_a_percent, loading_b_percent, loading_c_percent, loading_percent``),
    ``res_trafo_3ph`` (the same with ``hv``/``lv`` for ``from``/``to``, no ``i_a_ka``) and
    ``violations_frame``. The neutral is Kron-reduced (docs/case_format.md), so there are no
    neutral currents (pandapower's ``i_n_*``).
    """

    _ARRAYS = ("vm_pu", "va_deg", "vuf_percent")
    _BRANCH = ("i_from_a", "i_to_a", "p_from_kw", "q_from_kvar", "p_to_kw", "q_to_kvar",
               "loading_percent")

    def __getattr__(self, name: str):
        # Branch arrays: line_i_from_a, trafo_loading_percent, ... straight from the core.
        if name.startswith(("line_", "trafo_")) and name.split("_", 1)[1] in self._BRANCH:
            return np.asarray(getattr(self.core, name))
        raise AttributeError(name)

    vm_pu = property(lambda self: np.asarray(self.core.vm_pu),
                     doc="(nodes, 3) phase-to-neutral voltage magnitude (pu of vn_kv/sqrt(3)).")
    va_deg = property(lambda self: np.asarray(self.core.va_deg),
                      doc="(nodes, 3) phase-to-neutral voltage angle (deg).")
    vuf_percent = property(lambda self: np.asarray(self.core.vuf_percent),
                           doc="(nodes,) voltage unbalance factor |V2|/|V1| (%).")
    violations = property(lambda self: [dict(v) for v in self.core.violations],
                          doc="Limit violations (dicts: kind, element, id, phase, value, limit).")

    @cached_property
    def res_bus_3ph(self) -> pd.DataFrame:
        """Per node (index = node id): ``vm_{a,b,c}_pu``, ``va_{a,b,c}_degree`` (in
        (-180, 180], as pandapower reports them; ``va_deg`` keeps phases b and c 120 deg behind
        and ahead of a), ``unbalance_percent``."""
        self._require_converged("res_bus_3ph")
        vm, va = self.vm_pu, 180.0 - np.mod(180.0 - self.va_deg, 360.0)
        columns = {}
        for k, p in enumerate(PHASES):
            columns[f"vm_{p}_pu"] = vm[:, k]
            columns[f"va_{p}_degree"] = va[:, k]
        columns["unbalance_percent"] = self.vuf_percent
        return pd.DataFrame(columns, index=pd.Index(self._layout.node_ids, name="bus"))

    @cached_property
    def res_line_3ph(self) -> pd.DataFrame:
        """Per line (index = line id), pandapower's ``res_line_3ph`` columns (no neutral)."""
        self._require_converged("res_line_3ph")
        return pd.DataFrame(self._branch_columns("line", ("from", "to")),
                            index=pd.Index(self._layout.line_ids, name="line"))

    @cached_property
    def res_trafo_3ph(self) -> pd.DataFrame:
        """Per transformer (index = transformer id), pandapower's ``res_trafo_3ph`` columns."""
        self._require_converged("res_trafo_3ph")
        return pd.DataFrame(self._branch_columns("trafo", ("hv", "lv")),
                            index=pd.Index(self._layout.trafo_ids, name="trafo"))

    @cached_property
    def violations_frame(self) -> pd.DataFrame:
        """One row per violation: ``kind, element, id, phase, value, limit``."""
        columns = ["kind", "element", "id", "phase", "value", "limit"]
        rows = [{c: v.get(c) for c in columns} for v in self.violations]
        return pd.DataFrame(rows, columns=columns)

    def _branch_columns(self, prefix: str, ends: tuple[str, str]) -> dict[str, np.ndarray]:
        a, b = ends
        get = lambda q: np.asarray(getattr(self.core, f"{prefix}_{q}"), dtype=np.float64)
        p_from, q_from = get("p_from_kw") / 1e3, get("q_from_kvar") / 1e3
        p_to, q_to = get("p_to_kw") / 1e3, get("q_to_kvar") / 1e3
        i_from, i_to = get("i_from_a") / 1e3, get("i_to_a") / 1e3
        loading = get("loading_percent")
        columns: dict[str, np.ndarray] = {}
        for k, p in enumerate(PHASES):
            columns[f"p_{p}_{a}_mw"] = p_from[:, k]
            columns[f"q_{p}_{a}_mvar"] = q_from[:, k]
        for k, p in enumerate(PHASES):
            columns[f"p_{p}_{b}_mw"] = p_to[:, k]
            columns[f"q_{p}_{b}_mvar"] = q_to[:, k]
        for k, p in enumerate(PHASES):
            columns[f"p_{p}_l_mw"] = p_from[:, k] + p_to[:, k]
            columns[f"q_{p}_l_mvar"] = q_from[:, k] + q_to[:, k]
        for k, p in enumerate(PHASES):
            columns[f"i_{p}_{a}_ka"] = i_from[:, k]
            columns[f"i_{p}_{b}_ka"] = i_to[:, k]
        if prefix == "line":
            for k, p in enumerate(PHASES):
                columns[f"i_{p}_ka"] = np.maximum(i_from[:, k], i_to[:, k])
        for k, p in enumerate(PHASES):
            columns[f"loading_{p}_percent"] = loading[:, k]
        columns["loading_percent"] = loading.max(axis=1) if len(loading) else \
            np.zeros(0)
        return columns


class PowerFlow3phBatchResult(_BatchSteps):
    """Many solved three-phase steps (wraps the core's ``power_flow_3ph_batch`` result).

    Arrays (rows = steps): ``vm_pu`` (steps, nodes, 3), ``vuf_percent`` (steps, nodes),
    ``line_loading_percent`` (steps, lines, 3), ``trafo_loading_percent`` (steps, trafos, 3);
    ``losses_kw``, ``iterations`` (per step); ``status`` (list of str), ``converged``,
    ``n_not_converged``.

    Frames: ``bus_frame(quantity, phase)`` (``"vm_pu"`` per phase or ``"vuf_percent"``),
    ``line_frame(phase)`` and ``trafo_frame(phase)`` (loading %), steps x element ids; with
    ``phase=None`` the columns are (element id, phase) pairs, for a phase ``"a"``/``"b"``/
    ``"c"`` that phase only, and ``"max"`` the largest of the three (for loadings). Rows of
    steps that did not converge are NaN.
    """

    vm_pu = property(lambda self: np.asarray(self.core.vm_pu), doc="(steps, nodes, 3) pu.")
    vuf_percent = property(lambda self: np.asarray(self.core.vuf_percent),
                           doc="(steps, nodes) voltage unbalance factor (%).")
    line_loading_percent = property(lambda self: np.asarray(self.core.line_loading_percent),
                                    doc="(steps, lines, 3) %.")
    trafo_loading_percent = property(lambda self: np.asarray(self.core.trafo_loading_percent),
                                     doc="(steps, transformers, 3) %.")

    def bus_frame(self, quantity: str = "vm_pu", phase: str | None = None) -> pd.DataFrame:
        """steps x node ids table of ``vm_pu`` (per phase, see the class docstring) or
        ``vuf_percent`` (no phase)."""
        _check_quantity(quantity, ("vm_pu", "vuf_percent"))
        ids = self._layout.node_ids
        if quantity == "vuf_percent":
            if phase is not None:
                raise ValueError("vuf_percent has no phase; leave phase out")
            return self._frame(self.vuf_percent, pd.Index(ids, name="bus"))
        return self._phased(self.vm_pu, ids, "bus", phase, allow_max=False)

    def line_frame(self, phase: str | None = "max") -> pd.DataFrame:
        """steps x line ids table of the loading (%) of phase ``phase`` (default the largest)."""
        return self._phased(self.line_loading_percent, self._layout.line_ids, "line", phase)

    def trafo_frame(self, phase: str | None = "max") -> pd.DataFrame:
        """steps x transformer ids table of the loading (%) (default the largest phase)."""
        return self._phased(self.trafo_loading_percent, self._layout.trafo_ids, "trafo", phase)

    def _phased(self, values: np.ndarray, ids, element: str, phase, allow_max: bool = True
                ) -> pd.DataFrame:
        values = np.asarray(values, dtype=np.float64)
        if phase is None:
            columns = pd.MultiIndex.from_product([ids, list(PHASES)], names=[element, "phase"])
            return self._frame(values.reshape(values.shape[0], -1), columns)
        if phase == "max" and allow_max:
            reduced = values.max(axis=2) if values.shape[1] else values[:, :, 0]
            return self._frame(reduced, pd.Index(ids, name=element))
        if phase not in PHASES:
            allowed = "'a', 'b', 'c'" + (", 'max'" if allow_max else "") + " or None"
            raise ValueError(f"unknown phase {phase!r}; choose {allowed}")
        return self._frame(values[:, :, PHASES.index(phase)], pd.Index(ids, name=element))

    def _frame(self, values: np.ndarray, columns: pd.Index) -> pd.DataFrame:
        values = np.array(values, dtype=np.float64, copy=True)
        values[~self.converged] = np.nan
        return pd.DataFrame(values, index=self.index, columns=columns)
