"""pandapower net -> dercoord case dict (case format v1, see docs/case_format.md).

What is imported, and how (pandapower 3.x conventions, so that ``runpp`` and dercoord agree):

- **Nodes** are the in-service buses, after fusing the buses joined by closed bus-bus switches;
  a fused node takes the lowest bus index as its id and that bus's name. The mapping is kept in
  ``case["meta"]["pandapower"]["node_of_bus"]`` (``{"<bus>": node_id}``).
- **Lines** (in service, both buses in service, no open line switch): ``r_ohm = r_ohm_per_km *
  length_km / parallel`` (x likewise), ``b_us = 2 pi f c_nf_per_km length_km parallel 1e-3``,
  ``g_us = g_us_per_km length_km parallel``, ``i_max_a = max_i_ka 1000 df parallel``. A line with
  an open switch at either end is left out (pandapower would keep its charging from the closed
  end; LV cables make that a few var).
- **Transformers** (same rule): ``sn_kva = sn_mva 1000 parallel``, ``pfe_kw`` times parallel,
  ``vk``, ``vkr``, ``i0`` and ``shift_degree`` as they are. Taps follow pandapower: with
  ``tap_changer_type`` None/NaN the tap position is ignored (pandapower does; SimBench 1.6.3 has
  ``tap_pos = -1`` there, which lightsim2grid applies); with ``"Ratio"``, ``t = 1 + (tap_pos -
  tap_neutral) tap_step_percent / 100``: on the HV side ``tap_ratio = t``; on the LV side
  pandapower scales the rated LV voltage, which equals ``tap_ratio = 1/t`` with the series
  impedance scaled by ``t**2`` and the magnetising admittance by ``1/t**2`` (done here on
  ``vk``, ``vkr``, ``pfe_kw``, ``i0``). The loading base stays the rated current (pandapower's
  ``trafo_loading="current"``: ``sn / (sqrt(3) vn)`` per side).
- **Slack**: the single in-service ``ext_grid`` (``vm_pu``, ``va_degree``).
- **Households**: one per in-service load (``id`` = load index, ``p_load_kw = p_mw 1000
  scaling``, q likewise). Each in-service sgen becomes a PV (``s_kva = max(sn, |p + jq|)``,
  ``p_fore_kw``, ``q_sched_kvar``, scaled) of the first household at its node without a PV,
  else of a new household with zero load (ids after the largest load index). Each in-service
  storage adds its ``p_mw``/``q_mvar`` (pandapower's load convention: positive = charging =
  consumption) to the base load of the first household at its node, else to a new household.
  ``meta["pandapower"]`` of every household says which elements it holds.

Three-phase cases (``phase_model="unbalanced"``, the default when the net has in-service
``asymmetric_load`` / ``asymmetric_sgen``; docs/three_phase.md):

- each **asymmetric_load** (``type`` "wye") becomes households by :func:`phase_parts` of its
  scaled per-phase P/Q: a balanced triple one ``"abc"`` household, otherwise one single-phase
  household per phase that carries power (exact per phase; ids after the loads' ones); each
  **asymmetric_sgen** likewise PVs with their phase on households at its bus (the first without
  PV, else new ones with zero load); ``load``, ``sgen`` and ``storage`` stay three-phase
  (``"abc"``; a storage joins the first three-phase household at its bus);
- **lines** add ``r0_ohm``, ``x0_ohm`` (``r0_ohm_per_km``, ``x0_ohm_per_km``) and ``b0_us``
  (``c0_nf_per_km``) where the net has them; **transformers** add ``vector_group`` (pandapower's
  ``Dyn`` / ``YNyn``, checked against ``shift_degree``) and ``vk0_percent`` /
  ``vkr0_percent`` where given (pandapower's ``mag0_*`` / ``si0_hv_partial`` are not read);
- the **ext_grid**'s ``s_sc_max_mva`` / ``rx_max`` / ``x0x_max`` / ``r0x0_max``, when given,
  become a source line (``meta.source_impedance``) from a new ideal slack node (ids after the
  largest node / line id), ``source_impedance=False`` to keep the stiff slack.

With ``phase_model="balanced"`` the asymmetric elements are imported by their totals (one
household / PV each) and no three-phase field is written.

Refused with :class:`dercoord.errors.InputError` naming the table and index: in-service
``gen``, ``trafo3w``, ``impedance``, ``ward``, ``xward``, ``dcline``, ``shunt`` (and other
element tables the case cannot hold), delta-connected asymmetric loads / sgens,
loads with constant-impedance/current shares, sgens with negative power, no or several
in-service ``ext_grid``, closed bus-bus switches with an impedance, transformers with ``df != 1``,
tap changers other than ``"Ratio"``, tap tables, phase-shifting steps, leakage splits other than
50/50. Meshed grids (naming a line that closes a loop) and islands (naming a bus) are refused with
a :class:`dercoord.errors.TopologyError` that is also an ``InputError``.

One module per job (as lightsim2grid's ``from_pandapower/``): ``_refusals`` (what the case format
cannot hold), ``_topology`` (bus fusing, connected branches, radiality), ``_branches`` (line and
transformer records, taps), ``_households`` (loads, sgens, storages), ``balanced``
(``balanced_equivalent``) and ``_tables`` (reading pandapower's columns). This module assembles
the case.
"""
from __future__ import annotations

import math

import pandas as pd

from dercoord.errors import InputError
from dercoord.importers.pandapower._branches import _line_records, _transformer_records
from dercoord.importers.pandapower._households import _households, scaled_kw
from dercoord.importers.pandapower._refusals import (
    UNSUPPORTED_TABLES, _refuse_unsupported_tables, _single_ext_grid)
from dercoord.importers.pandapower._tables import _in_service, _number, _text
from dercoord.importers.pandapower._topology import (
    ImportTopologyError, _check_radial, _connected_branches, _fused_node_of_bus, _node_records)
from dercoord.importers.pandapower.balanced import balanced_equivalent

__all__ = ["from_pandapower", "balanced_equivalent", "scaled_kw", "UNSUPPORTED_TABLES",
           "ImportTopologyError"]


def from_pandapower(net, *, name: str | None = None, phase_model: str | None = None,
                    source_impedance: bool = True) -> dict:
    """Convert a radial pandapower net into a dercoord case dict.

    Parameters
    ----------
    net : pandapowerNet
        The network (its tables are only read).
    name : str, optional
        Case name; default ``net.name`` (or ``""``).
    phase_model : {"balanced", "unbalanced"}, optional
        Default: "unbalanced" when the net has in-service ``asymmetric_load`` or
        ``asymmetric_sgen`` elements, else "balanced". "unbalanced" writes the three-phase data
        (see the module docstring); "balanced" a version-1 case without them, the asymmetric
        elements by their totals.
    source_impedance : bool, default True
        In an unbalanced case, write the ext_grid's short-circuit impedance (``s_sc_max_mva``,
        ``rx_max``, ``x0x_max``, ``r0x0_max``, when given) as a source line.

    Returns
    -------
    dict
        A case dict (format v1) with ``meta["pandapower"]`` holding the bus -> node mapping,
        the elements left out and the transformers whose tap was ignored.

    Raises
    ------
    dercoord.errors.InputError
        For anything the case cannot represent; the message names the table and index.
    ImportTopologyError
        (a ``TopologyError`` and an ``InputError``) for a loop or an island.
    """
    _refuse_unsupported_tables(net)
    unbalanced = _phase_model(net, phase_model) == "unbalanced"
    ext_grid = _single_ext_grid(net)
    node_of_bus = _fused_node_of_bus(net)
    if int(ext_grid["bus"]) not in node_of_bus:
        raise InputError(f"pandapower ext_grid {ext_grid.name}: its bus {int(ext_grid['bus'])} "
                         "is out of service")
    lines, skipped_lines = _connected_branches(net, "line", ("from_bus", "to_bus"), "l",
                                               node_of_bus)
    trafos, skipped_trafos = _connected_branches(net, "trafo", ("hv_bus", "lv_bus"), "t",
                                                 node_of_bus)
    slack_node = node_of_bus[int(ext_grid["bus"])]
    # Looked up in this module when called, so that callers may replace it (the meshed
    # power-flow tests import meshed nets with the island part of the check only).
    _check_radial(net, node_of_bus, lines, trafos, slack_node)
    trafo_records, taps_ignored = _transformer_records(trafos, node_of_bus, unbalanced)
    households = _households(net, node_of_bus, unbalanced)
    f_hz = float(net.get("f_hz", 50.0))
    nodes = _node_records(net, node_of_bus)
    line_records = _line_records(lines, node_of_bus, f_hz, unbalanced)
    slack = {"node": slack_node, "vm_pu": float(ext_grid["vm_pu"]),
             "va_deg": float(ext_grid["va_degree"])}
    if unbalanced and source_impedance:
        source = _source_line(ext_grid, nodes, line_records, slack_node)
        if source is not None:
            nodes.append(source[0])
            line_records.append(source[1])
            slack["node"] = source[0]["id"]
    case = {
        "format": "dercoord-case",
        "version": 1,
        "name": _case_name(net, name),
        "f_hz": float(net.get("f_hz", 50.0)),
        "nodes": nodes,
        "slack": slack,
        "lines": line_records,
        "transformers": trafo_records,
        "households": households.records(),
        "meta": {"pandapower": {
            "node_of_bus": {str(bus): node for bus, node in node_of_bus.items()},
            "skipped": {"line": skipped_lines, "trafo": skipped_trafos},
            "trafo_taps_ignored": taps_ignored,
        }},
    }
    if unbalanced:
        case["phase_model"] = "unbalanced"
    return case


def _phase_model(net, phase_model: str | None) -> str:
    if phase_model is None:
        asymmetric = False
        for table in ("asymmetric_load", "asymmetric_sgen"):
            frame = net.get(table)
            if isinstance(frame, pd.DataFrame) and not frame.empty:
                asymmetric = asymmetric or bool(_in_service(frame).any())
        return "unbalanced" if asymmetric else "balanced"
    if phase_model not in ("balanced", "unbalanced"):
        raise InputError(f"from_pandapower: phase_model must be 'balanced' or 'unbalanced', got "
                         f"{phase_model!r}")
    return phase_model


def _source_line(ext_grid, nodes: list[dict], lines: list[dict], bus_node: int):
    """(ideal node, source line) from the ext_grid's short-circuit data, or None without them.

    |Z1| = vn_kv^2 / s_sc_max_mva (ohm; no IEC 60909 voltage factor), X1 = |Z1| / sqrt(1 +
    rx_max^2), R1 = rx_max X1; X0 = x0x_max X1, R0 = r0x0_max X0 (x0x_max, r0x0_max default 1
    and rx_max: the zero sequence equals the positive one)."""
    s_sc = _number(ext_grid.get("s_sc_max_mva"), math.nan)
    if math.isnan(s_sc):
        return None
    where = f"pandapower ext_grid {ext_grid.name}"
    if not s_sc > 0:
        raise InputError(f"{where}: s_sc_max_mva = {s_sc} must be > 0")
    rx = _number(ext_grid.get("rx_max"), math.nan)
    if math.isnan(rx) or rx < 0:
        raise InputError(f"{where}: rx_max = {rx} must be given (>= 0) with s_sc_max_mva")
    x0x = _number(ext_grid.get("x0x_max"), 1.0)
    r0x0 = _number(ext_grid.get("r0x0_max"), rx)
    vn_kv = next(n["vn_kv"] for n in nodes if n["id"] == bus_node)
    z1 = vn_kv ** 2 / s_sc
    x1 = z1 / math.sqrt(1.0 + rx * rx)
    r1 = rx * x1
    x0 = x0x * x1
    r0 = r0x0 * x0
    node_id = max(n["id"] for n in nodes) + 1
    line_id = max((l["id"] for l in lines), default=-1) + 1
    node = {"id": node_id, "vn_kv": vn_kv, "name": f"ext_grid {ext_grid.name} ideal source",
            "meta": {"pandapower": {"table": "ext_grid", "index": int(ext_grid.name)}}}
    line = {"id": line_id, "from_node": node_id, "to_node": bus_node, "r_ohm": r1, "x_ohm": x1,
            "r0_ohm": r0, "x0_ohm": x0,
            "i_max_a": s_sc * 1000.0 / (math.sqrt(3.0) * vn_kv),
            "name": f"ext_grid {ext_grid.name} source impedance",
            "meta": {"source_impedance": True,
                     "pandapower": {"table": "ext_grid", "index": int(ext_grid.name),
                                    "i_max_a": "the short-circuit current"}}}
    return node, line


def _case_name(net, name: str | None) -> str:
    if name is not None:
        return name
    return _text(net.get("name", ""))
