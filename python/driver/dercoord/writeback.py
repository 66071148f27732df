"""One step's set-points written back into the pandapower net the case came from.

``dercoord.apply_setpoints(net, case, step)``: after ``case = dercoord.from_pandapower(net)``
(devices added as needed) and ``step = dercoord.run_step(case)``, ``pp.runpp`` on the returned
net shows the controlled state of the step (the voltages of ``step["vm_pu_after"]``).
"""
from __future__ import annotations

import copy

import numpy as np

from dercoord import _core
from dercoord.errors import InputError

__all__ = ["apply_setpoints", "round_setpoints", "snap", "SETPOINT_ROUND_KW"]

#: The solver's accuracy (kW or kvar, 1 mW): a set-point this close to zero or to its schedule
#: is that value.
SETPOINT_ROUND_KW = 1e-6

#: Set-point key -> its schedule in the case (device, field), or None for a curtailment
#: (whose schedule is zero).
_SCHEDULE_OF = {
    "p_ev_kw": ("ev", "p_sched_kw"), "q_ev_kvar": ("ev", "q_sched_kvar"),
    "p_pv_kw": ("pv", "p_fore_kw"), "q_pv_kvar": ("pv", "q_sched_kvar"),
    "p_hp_kw": ("hp", "p_set_kw"), "q_hp_kvar": ("hp", None),
    "p_ev_dn_kw": None, "p_pv_dn_kw": None, "p_hp_up_kw": None, "p_hp_dn_kw": None,
}


def _schedule(household: dict, key: str) -> float:
    where = _SCHEDULE_OF.get(key)
    if where is None:
        return 0.0
    device, field = where
    record = household.get(device) or {}
    if field is not None:
        return float(record.get(field, 0.0))
    # The heat pump's reactive power follows its power factor (the core's arithmetic).
    pf = float(record.get("pf", _core.defaults()["heat_pump"]["pf"]))
    return float(record.get("p_set_kw", 0.0)) * _core.tan_of_power_factor(pf)


def snap(value, schedule, round_kw: float = SETPOINT_ROUND_KW):
    """``value`` (a number or an array) with entries within ``round_kw`` of zero set to 0 and
    those within ``round_kw`` of ``schedule`` set to the schedule: the solver's accuracy."""
    value = np.asarray(value, dtype=float)
    value = np.where(np.abs(value) <= round_kw, 0.0, value)
    out = np.where(np.abs(value - schedule) <= round_kw, schedule, value)
    return float(out) if out.ndim == 0 else out


def round_setpoints(case, households: dict, round_kw: float | None = SETPOINT_ROUND_KW
                    ) -> dict:
    """The step's household set-points rounded to the solver's accuracy.

    A value within ``round_kw`` (kW or kvar; default 1e-6, i.e. 1 mW) of zero becomes 0, one
    within ``round_kw`` of its schedule (EV ``p_sched_kw`` / ``q_sched_kvar``, PV ``p_fore_kw``
    / ``q_sched_kvar``, HP ``p_set_kw`` and its reactive power at ``pf``) becomes the
    schedule; curtailments snap to 0. ``round_kw=None`` or 0 keeps the values as solved.
    Returns a new dict keyed like ``households`` (the ``"households"`` of a step result).
    """
    data = _case_data(case)
    by_id = {int(h["id"]): h for h in data["households"]}
    tol = float(round_kw or 0.0)
    out = {}
    for key, setpoints in households.items():
        household = by_id.get(int(key), {})
        out[key] = {name: (snap(float(value), _schedule(household, name), tol)
                           if name in _SCHEDULE_OF and tol > 0.0 else value)
                    for name, value in setpoints.items()}
    return out


def apply_setpoints(net, case, step: dict, *, round_kw: float | None = SETPOINT_ROUND_KW,
                    inplace: bool = False):
    """Write one step's set-points into the pandapower ``net`` that ``case`` was imported from.

    Parameters
    ----------
    net : pandapowerNet
        The net given to ``dercoord.from_pandapower``.
    case : dict or dercoord.Case
        ``dercoord.from_pandapower(net)``, possibly with devices and base loads changed; its
        households' ``meta["pandapower"]`` name the elements each one holds.
    step : dict
        ``dercoord.run_step(case)`` (or its ``"households"``): set-points keyed by household id
        in kW / kvar, natural signs (consumption positive for base load, EV and heat pump,
        generation positive for PV; EV and PV reactive power positive when injected).
    round_kw : float or None
        Set-points are first rounded to the solver's accuracy (:func:`round_setpoints`): a value
        within ``round_kw`` (default 1e-6 kW = 1 mW) of zero or of its schedule is snapped to
        it, so a 2.97e-08 kW EV set-point is written as 0. None or 0: no rounding.
    inplace : bool
        Change ``net`` itself; by default a deep copy is changed and returned.

    Returns
    -------
    The net with, per household:

    - its ``load`` row (the pandapower load the household came from) holding the net
      consumption ``p_load_kw + p_ev_kw + p_hp_kw`` and ``q_load_kvar + q_hp_kvar - q_ev_kvar``
      (``scaling`` set to 1); a household created by the importer for an sgen or a storage
      (no load row of its own) gets a new load row at that element's bus, named
      ``"dercoord household <id>"``;
    - its PV in the ``sgen`` row it came from (``p_pv_kw``, ``q_pv_kvar``, ``scaling`` 1); a PV
      that has no sgen row (added to the case by hand) is subtracted from the load row instead;
    - its storages switched out of service: the importer folded their power into the base load.

    Elements that are not part of any household are left as they are.
    """
    data = _case_data(case)
    setpoints = step.get("households", step) if isinstance(step, dict) else step
    setpoints = round_setpoints(data, setpoints, round_kw)
    if not inplace:
        net = copy.deepcopy(net)
    for household in data["households"]:
        _write_household(net, household, _setpoints_of(setpoints, household["id"]))
    return net


def _case_data(case) -> dict:
    return case.data if hasattr(case, "data") and not isinstance(case, dict) else case


def _setpoints_of(setpoints: dict, household_id) -> dict:
    for key in (household_id, int(household_id), str(household_id)):
        if key in setpoints:
            return setpoints[key]
    raise InputError(f"step.households: no set-points for household {household_id}")


def _write_household(net, household: dict, sp: dict) -> None:
    import pandapower as pp

    hid = household["id"]
    meta = (household.get("meta") or {}).get("pandapower")
    if not meta:
        raise InputError(f"households[id={hid}].meta.pandapower: missing; the household does "
                         "not come from dercoord.from_pandapower(net)")
    p_kw = household.get("p_load_kw", 0.0) + sp.get("p_ev_kw", 0.0) + sp.get("p_hp_kw", 0.0)
    q_kvar = (household.get("q_load_kvar", 0.0) + sp.get("q_hp_kvar", 0.0)
              - sp.get("q_ev_kvar", 0.0))
    pv_sgen = (meta.get("pv") or {}).get("index") if (meta.get("pv") or {}).get(
        "table") == "sgen" else None
    if pv_sgen is not None:
        _set_row(net.sgen, int(pv_sgen), sp.get("p_pv_kw", 0.0), sp.get("q_pv_kvar", 0.0))
    else:
        p_kw -= sp.get("p_pv_kw", 0.0)
        q_kvar -= sp.get("q_pv_kvar", 0.0)
    for index in meta.get("storage", []):
        net.storage.at[int(index), "in_service"] = False
    if meta.get("table") == "load":
        _set_row(net.load, int(meta["index"]), p_kw, q_kvar)
    else:
        table, index = meta["table"], int(meta["index"])
        pp.create_load(net, bus=int(net[table].at[index, "bus"]), p_mw=p_kw / 1000.0,
                       q_mvar=q_kvar / 1000.0, name=f"dercoord household {hid}")


def _set_row(frame, index: int, p_kw: float, q_kvar: float) -> None:
    frame.at[index, "p_mw"] = p_kw / 1000.0
    frame.at[index, "q_mvar"] = q_kvar / 1000.0
    if "scaling" in frame:
        frame.at[index, "scaling"] = 1.0
