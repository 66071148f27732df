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

Refused with :class:`dercoord.errors.InputError` naming the table and index: in-service
``gen``, ``trafo3w``, ``impedance``, ``ward``, ``xward``, ``dcline``, ``shunt``,
``asymmetric_load``, ``asymmetric_sgen`` (and other element tables the case cannot hold),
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

from dercoord.errors import InputError
from dercoord.importers.pandapower._branches import _line_records, _transformer_records
from dercoord.importers.pandapower._households import _households, scaled_kw
from dercoord.importers.pandapower._refusals import (
    UNSUPPORTED_TABLES, _refuse_unsupported_tables, _single_ext_grid)
from dercoord.importers.pandapower._tables import _text
from dercoord.importers.pandapower._topology import (
    ImportTopologyError, _check_radial, _connected_branches, _fused_node_of_bus, _node_records)
from dercoord.importers.pandapower.balanced import balanced_equivalent

__all__ = ["from_pandapower", "balanced_equivalent", "scaled_kw", "UNSUPPORTED_TABLES",
           "ImportTopologyError"]


def from_pandapower(net, *, name: str | None = None) -> dict:
    """Convert a radial, balanced pandapower net into a dercoord case dict.

    Parameters
    ----------
    net : pandapowerNet
        The network (its tables are only read).
    name : str, optional
        Case name; default ``net.name`` (or ``""``).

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
    trafo_records, taps_ignored = _transformer_records(trafos, node_of_bus)
    households = _households(net, node_of_bus)
    case = {
        "format": "dercoord-case",
        "version": 1,
        "name": _case_name(net, name),
        "f_hz": float(net.get("f_hz", 50.0)),
        "nodes": _node_records(net, node_of_bus),
        "slack": {"node": slack_node, "vm_pu": float(ext_grid["vm_pu"]),
                  "va_deg": float(ext_grid["va_degree"])},
        "lines": _line_records(lines, node_of_bus, float(net.get("f_hz", 50.0))),
        "transformers": trafo_records,
        "households": households.records(),
        "meta": {"pandapower": {
            "node_of_bus": {str(bus): node for bus, node in node_of_bus.items()},
            "skipped": {"line": skipped_lines, "trafo": skipped_trafos},
            "trafo_taps_ignored": taps_ignored,
        }},
    }
    return case


def _case_name(net, name: str | None) -> str:
    if name is not None:
        return name
    return _text(net.get("name", ""))
