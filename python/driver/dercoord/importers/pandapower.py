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
50/50, meshed grids (naming a line that closes a loop) and islands (naming a bus).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from dercoord.errors import InputError

#: Element tables the case format cannot represent (refused when an element is in service).
UNSUPPORTED_TABLES = (
    "gen", "trafo3w", "impedance", "ward", "xward", "dcline", "shunt", "asymmetric_load",
    "asymmetric_sgen", "motor", "svc", "tcsc", "ssc", "vsc", "b2b_vsc", "line_dc", "bus_dc",
    "source_dc", "load_dc",
)
_LOAD_VOLTAGE_DEPENDENCE_COLUMNS = (
    "const_z_p_percent", "const_i_p_percent", "const_z_q_percent", "const_i_q_percent",
    "const_z_percent", "const_i_percent",
)
_LEAKAGE_SPLIT_COLUMNS = ("leakage_resistance_ratio_hv", "leakage_reactance_ratio_hv")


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


# ----------------------------------------------------------------------------- refusals


def _refuse_unsupported_tables(net) -> None:
    for table in UNSUPPORTED_TABLES:
        frame = net.get(table)
        if not isinstance(frame, pd.DataFrame) or frame.empty:
            continue
        active = _in_service(frame)
        if active.any():
            index = frame.index[active][0]
            raise InputError(f"pandapower {table} {index}: element table '{table}' is not "
                             f"supported by the case format ({int(active.sum())} in service)")


def _single_ext_grid(net) -> pd.Series:
    ext_grids = net.ext_grid[_in_service(net.ext_grid)]
    if len(ext_grids) != 1:
        listed = ", ".join(str(i) for i in ext_grids.index) or "none"
        raise InputError(f"pandapower ext_grid: exactly one in-service ext_grid is required "
                         f"(the slack), found {len(ext_grids)}: {listed}")
    return ext_grids.iloc[0]


def _in_service(frame: pd.DataFrame) -> np.ndarray:
    if "in_service" not in frame:
        return np.ones(len(frame), dtype=bool)
    return frame["in_service"].fillna(False).to_numpy(dtype=bool)


# ----------------------------------------------------------------------------- topology


class _UnionFind:
    """Disjoint sets over hashable keys; ``union`` returns False when already joined."""

    def __init__(self, keys):
        self.parent = {key: key for key in keys}

    def find(self, key):
        root = key
        while self.parent[root] != root:
            root = self.parent[root]
        while self.parent[key] != root:
            self.parent[key], key = root, self.parent[key]
        return root

    def union(self, a, b) -> bool:
        root_a, root_b = self.find(a), self.find(b)
        if root_a == root_b:
            return False
        low, high = sorted((root_a, root_b))
        self.parent[high] = low
        return True


def _fused_node_of_bus(net) -> dict[int, int]:
    """In-service bus index -> node id (the lowest index among buses joined by closed
    bus-bus switches)."""
    buses = [int(b) for b in net.bus.index[_in_service(net.bus)]]
    sets = _UnionFind(buses)
    for index, switch in _closed_bus_bus_switches(net).iterrows():
        bus_a, bus_b = int(switch["bus"]), int(switch["element"])
        if bus_a in sets.parent and bus_b in sets.parent:
            _check_switch_has_no_impedance(index, switch)
            sets.union(bus_a, bus_b)
    node_of_bus = {bus: sets.find(bus) for bus in buses}
    _check_fused_voltages(net, node_of_bus)
    return node_of_bus


def _closed_bus_bus_switches(net) -> pd.DataFrame:
    switch = net.get("switch")
    if not isinstance(switch, pd.DataFrame) or switch.empty:
        return pd.DataFrame(columns=["bus", "element", "closed"])
    return switch[(switch["et"] == "b") & switch["closed"].fillna(False).astype(bool)]


def _check_switch_has_no_impedance(index, switch: pd.Series) -> None:
    z_ohm = float(switch.get("z_ohm", 0.0) or 0.0)
    if z_ohm > 0.0:
        raise InputError(f"pandapower switch {index}: closed bus-bus switch with z_ohm = {z_ohm} "
                         "> 0 (pandapower models it as an impedance, which the case cannot hold)")


def _check_fused_voltages(net, node_of_bus: dict[int, int]) -> None:
    for bus, node in node_of_bus.items():
        if bus != node and net.bus.at[bus, "vn_kv"] != net.bus.at[node, "vn_kv"]:
            raise InputError(f"pandapower bus {bus}: joined by closed switches to bus {node} of a "
                             f"different vn_kv ({net.bus.at[bus, 'vn_kv']} vs "
                             f"{net.bus.at[node, 'vn_kv']})")


def _connected_branches(net, table: str, bus_columns: tuple[str, str], switch_et: str,
                        node_of_bus: dict[int, int]) -> tuple[pd.DataFrame, list[dict]]:
    """In-service branches with both buses in service and no open switch; plus the skipped ones."""
    frame = net[table]
    both_buses_in = (frame[bus_columns[0]].isin(node_of_bus.keys())
                     & frame[bus_columns[1]].isin(node_of_bus.keys())).to_numpy()
    switched_out = frame.index.isin(_open_switch_elements(net, switch_et))
    keep = _in_service(frame) & both_buses_in & ~switched_out
    skipped = [{"index": int(i), "reason": _skip_reason(frame, i, node_of_bus, bus_columns,
                                                        switched)}
               for i, switched in zip(frame.index[~keep], switched_out[~keep])]
    return frame[keep], skipped


def _open_switch_elements(net, switch_et: str) -> np.ndarray:
    switch = net.get("switch")
    if not isinstance(switch, pd.DataFrame) or switch.empty:
        return np.array([], dtype=np.int64)
    is_open = ~switch["closed"].fillna(False).astype(bool)
    return switch.loc[(switch["et"] == switch_et) & is_open, "element"].to_numpy(dtype=np.int64)


def _skip_reason(frame, index, node_of_bus, bus_columns, switched_out) -> str:
    if not bool(frame.at[index, "in_service"]):
        return "out of service"
    if switched_out:
        return "open switch"
    missing = [int(frame.at[index, c]) for c in bus_columns
               if int(frame.at[index, c]) not in node_of_bus]
    return f"bus out of service: {missing}"


def _check_radial(net, node_of_bus, lines: pd.DataFrame, trafos: pd.DataFrame,
                  slack_node: int) -> None:
    """Refuse loops (naming the branch that closes one) and islands (naming a bus)."""
    sets = _UnionFind(set(node_of_bus.values()))
    for table, frame, (a, b) in (("line", lines, ("from_bus", "to_bus")),
                                 ("trafo", trafos, ("hv_bus", "lv_bus"))):
        for index, bus_a, bus_b in zip(frame.index, frame[a], frame[b]):
            if not sets.union(node_of_bus[int(bus_a)], node_of_bus[int(bus_b)]):
                raise InputError(f"pandapower {table} {index}: closes a loop between buses "
                                 f"{int(bus_a)} and {int(bus_b)} (meshed grid; dercoord needs a "
                                 "radial one)")
    slack_root = sets.find(slack_node)
    islanded = sorted(bus for bus, node in node_of_bus.items() if sets.find(node) != slack_root)
    if islanded:
        bus = islanded[0]
        raise InputError(f"pandapower bus {bus} ('{_text(net.bus.at[bus, 'name'])}'): not "
                         f"connected to the ext_grid bus (an island of {len(islanded)} in-service "
                         "buses; open switches or out-of-service branches split the grid)")


# ----------------------------------------------------------------------------- records


def _case_name(net, name: str | None) -> str:
    if name is not None:
        return name
    return _text(net.get("name", ""))


def _text(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return str(value)


def _node_records(net, node_of_bus: dict[int, int]) -> list[dict]:
    nodes = sorted(set(node_of_bus.values()))
    return [{"id": node, "vn_kv": float(net.bus.at[node, "vn_kv"]),
             "name": _text(net.bus.at[node, "name"])} for node in nodes]


def _line_records(lines: pd.DataFrame, node_of_bus: dict[int, int], f_hz: float) -> list[dict]:
    length_km = lines["length_km"].to_numpy(float)
    parallel = lines["parallel"].to_numpy(float)
    g_per_km = lines["g_us_per_km"].fillna(0.0).to_numpy(float) if "g_us_per_km" in lines \
        else np.zeros(len(lines))
    r_ohm = lines["r_ohm_per_km"].to_numpy(float) * length_km / parallel
    x_ohm = lines["x_ohm_per_km"].to_numpy(float) * length_km / parallel
    b_us = 2.0 * math.pi * f_hz * lines["c_nf_per_km"].to_numpy(float) * length_km * parallel * 1e-3
    g_us = g_per_km * length_km * parallel
    i_max_a = lines["max_i_ka"].to_numpy(float) * 1000.0 * lines["df"].to_numpy(float) * parallel
    return [{"id": int(index), "from_node": node_of_bus[int(f)], "to_node": node_of_bus[int(t)],
             "r_ohm": float(r), "x_ohm": float(x), "g_us": float(g), "b_us": float(b),
             "i_max_a": float(i), "name": _text(line_name)}
            for index, f, t, r, x, g, b, i, line_name in zip(
                lines.index, lines["from_bus"], lines["to_bus"], r_ohm, x_ohm, g_us, b_us,
                i_max_a, lines["name"])]


def _transformer_records(trafos: pd.DataFrame, node_of_bus) -> tuple[list[dict], list[int]]:
    records, taps_ignored = [], []
    for index, trafo in trafos.iterrows():
        _check_transformer_supported(index, trafo)
        tap = _tap_ratio_and_scaling(index, trafo)
        if tap is None:
            tap = (1.0, 1.0)
            if _has_tap_offset(trafo):
                taps_ignored.append(int(index))
        records.append(_transformer_record(index, trafo, node_of_bus, *tap))
    return records, taps_ignored


def _transformer_record(index, trafo: pd.Series, node_of_bus, tap_ratio: float,
                        impedance_scale: float) -> dict:
    parallel = float(trafo["parallel"])
    return {
        "id": int(index),
        "hv_node": node_of_bus[int(trafo["hv_bus"])],
        "lv_node": node_of_bus[int(trafo["lv_bus"])],
        "sn_kva": float(trafo["sn_mva"]) * 1000.0 * parallel,
        "vn_hv_kv": float(trafo["vn_hv_kv"]),
        "vn_lv_kv": float(trafo["vn_lv_kv"]),
        "vk_percent": float(trafo["vk_percent"]) * impedance_scale,
        "vkr_percent": float(trafo["vkr_percent"]) * impedance_scale,
        "pfe_kw": float(trafo["pfe_kw"]) * parallel / impedance_scale,
        "i0_percent": float(trafo["i0_percent"]) / impedance_scale,
        "shift_deg": float(_number(trafo.get("shift_degree"), 0.0)),
        "tap_ratio": tap_ratio,
        "name": _text(trafo.get("name")),
    }


def _number(value, default: float) -> float:
    if value is None or pd.isna(value):
        return default
    return float(value)


def _check_transformer_supported(index, trafo: pd.Series) -> None:
    df = _number(trafo.get("df"), 1.0)
    if df != 1.0:
        raise InputError(f"pandapower trafo {index}: df = {df} != 1 is not supported (the case's "
                         "rating sn_kva also sets the impedance base)")
    for column in _LEAKAGE_SPLIT_COLUMNS:
        ratio = _number(trafo.get(column), 0.5)
        if ratio != 0.5:
            raise InputError(f"pandapower trafo {index}: {column} = {ratio}; dercoord splits the "
                             "leakage impedance 50/50")
    if bool(_number(trafo.get("tap_dependency_table"), 0.0)):
        raise InputError(f"pandapower trafo {index}: tap_dependency_table is not supported")
    if _changer_type(trafo.get("tap2_changer_type")) is not None and _has_tap_offset(trafo, "2"):
        raise InputError(f"pandapower trafo {index}: a second tap changer (tap2_*) is not "
                         "supported")


def _changer_type(value) -> str | None:
    if value is None or (isinstance(value, float) and math.isnan(value)) or value is pd.NA:
        return None
    return str(value) if str(value) not in ("", "None", "nan") else None


def _has_tap_offset(trafo: pd.Series, which: str = "") -> bool:
    position = _number(trafo.get(f"tap{which}_pos"), math.nan)
    neutral = _number(trafo.get(f"tap{which}_neutral"), 0.0)
    return not math.isnan(position) and position != neutral


def _tap_ratio_and_scaling(index, trafo: pd.Series) -> tuple[float, float] | None:
    """(tap_ratio on the HV side, series-impedance scale) of a "Ratio" tap; None if ignored."""
    changer = _changer_type(trafo.get("tap_changer_type"))
    if changer is None:
        return None
    if changer != "Ratio":
        raise InputError(f"pandapower trafo {index}: tap_changer_type '{changer}' is not "
                         "supported (only 'Ratio', or None to ignore the tap)")
    step_degree = _number(trafo.get("tap_step_degree"), 0.0)
    if step_degree != 0.0 and _has_tap_offset(trafo):
        raise InputError(f"pandapower trafo {index}: tap_step_degree = {step_degree} (a phase-"
                         "shifting tap) is not supported")
    if not _has_tap_offset(trafo):
        return 1.0, 1.0
    steps = _number(trafo.get("tap_pos"), 0.0) - _number(trafo.get("tap_neutral"), 0.0)
    voltage_factor = 1.0 + steps * _number(trafo.get("tap_step_percent"), 0.0) / 100.0
    side = _text(trafo.get("tap_side"))
    if side == "hv":
        return voltage_factor, 1.0
    if side == "lv":
        return 1.0 / voltage_factor, voltage_factor ** 2
    raise InputError(f"pandapower trafo {index}: tap_side '{side}' must be 'hv' or 'lv'")


# ----------------------------------------------------------------------------- households


@dataclass
class _HouseholdBook:
    """Households in creation order, with the per-node lookups the sgen/storage rules need."""

    next_new_id: int
    by_id: dict[int, dict] = field(default_factory=dict)
    at_node: dict[int, list[int]] = field(default_factory=dict)

    def add(self, household_id: int, node: int, meta: dict, p_kw=0.0, q_kvar=0.0) -> dict:
        record = {"id": household_id, "name": "", "node": node, "p_load_kw": p_kw,
                  "q_load_kvar": q_kvar, "meta": {"pandapower": meta}}
        self.by_id[household_id] = record
        self.at_node.setdefault(node, []).append(household_id)
        return record

    def add_new(self, node: int, meta: dict) -> dict:
        record = self.add(self.next_new_id, node, meta)
        self.next_new_id += 1
        return record

    def first_without_pv(self, node: int) -> dict | None:
        for household_id in self.at_node.get(node, []):
            if "pv" not in self.by_id[household_id]:
                return self.by_id[household_id]
        return None

    def first_at(self, node: int) -> dict | None:
        ids = self.at_node.get(node, [])
        return self.by_id[ids[0]] if ids else None

    def records(self) -> list[dict]:
        return list(self.by_id.values())


def _households(net, node_of_bus: dict[int, int]) -> _HouseholdBook:
    first_new_id = int(net.load.index.max()) + 1 if len(net.load) else 0
    book = _HouseholdBook(next_new_id=first_new_id)
    _add_loads(net, node_of_bus, book)
    _add_sgens(net, node_of_bus, book)
    _add_storages(net, node_of_bus, book)
    return book


def _active_elements(net, table: str, node_of_bus) -> pd.DataFrame:
    frame = net.get(table)
    if not isinstance(frame, pd.DataFrame) or frame.empty:
        return pd.DataFrame(columns=["bus", "p_mw", "q_mvar", "scaling"])
    keep = _in_service(frame) & frame["bus"].isin(node_of_bus.keys()).to_numpy()
    return frame[keep]


def scaled_kw(frame: pd.DataFrame, column: str) -> np.ndarray:
    """``column`` (MW or Mvar) times ``scaling``, in kW / kvar."""
    scaling = frame["scaling"].fillna(1.0).to_numpy(float) if "scaling" in frame else 1.0
    return frame[column].fillna(0.0).to_numpy(float) * scaling * 1000.0


def _add_loads(net, node_of_bus, book: _HouseholdBook) -> None:
    loads = _active_elements(net, "load", node_of_bus)
    _refuse_voltage_dependent_loads(loads)
    for index, bus, p_kw, q_kvar, load_name in zip(
            loads.index, loads["bus"], scaled_kw(loads, "p_mw"), scaled_kw(loads, "q_mvar"),
            loads["name"] if "name" in loads else [""] * len(loads)):
        record = book.add(int(index), node_of_bus[int(bus)], {"table": "load", "index": int(index)},
                          float(p_kw), float(q_kvar))
        record["name"] = _text(load_name)


def _refuse_voltage_dependent_loads(loads: pd.DataFrame) -> None:
    for column in _LOAD_VOLTAGE_DEPENDENCE_COLUMNS:
        if column not in loads:
            continue
        nonzero = loads[column].fillna(0.0).to_numpy(float) != 0.0
        if nonzero.any():
            index = loads.index[nonzero][0]
            raise InputError(f"pandapower load {index}: {column} = {loads.at[index, column]} "
                             "!= 0; only constant-power loads are supported")


def _add_sgens(net, node_of_bus, book: _HouseholdBook) -> None:
    sgens = _active_elements(net, "sgen", node_of_bus)
    sn_kva = (sgens["sn_mva"].fillna(0.0).to_numpy(float) * 1000.0 if "sn_mva" in sgens
              else np.zeros(len(sgens)))
    for index, bus, p_kw, q_kvar, rating_kva in zip(
            sgens.index, sgens["bus"], scaled_kw(sgens, "p_mw"), scaled_kw(sgens, "q_mvar"),
            sn_kva):
        if p_kw < 0.0:
            raise InputError(f"pandapower sgen {index}: p_mw * scaling = {p_kw / 1000.0} < 0; a "
                             "PV cannot consume (model it as a load)")
        node = node_of_bus[int(bus)]
        household = book.first_without_pv(node)
        if household is None:
            household = book.add_new(node, {"table": "sgen", "index": int(index), "created": (
                "household with zero load created for this sgen (no load without PV at its bus)")})
        household["pv"] = _pv_record(float(p_kw), float(q_kvar), float(rating_kva))
        household["meta"]["pandapower"]["pv"] = {"table": "sgen", "index": int(index)}


def _pv_record(p_kw: float, q_kvar: float, rating_kva: float) -> dict:
    """PV fields; the rating is the larger of sn and |p + jq| (so that p^2 + q^2 <= s^2 holds)."""
    s_kva = max(rating_kva, math.hypot(p_kw, q_kvar))
    while s_kva * s_kva < p_kw * p_kw + q_kvar * q_kvar:
        s_kva = math.nextafter(s_kva, math.inf)
    record = {"p_fore_kw": p_kw, "q_sched_kvar": q_kvar}
    if s_kva > 0.0:
        record["s_kva"] = s_kva
    return record


def _add_storages(net, node_of_bus, book: _HouseholdBook) -> None:
    storages = _active_elements(net, "storage", node_of_bus)
    for index, bus, p_kw, q_kvar in zip(storages.index, storages["bus"],
                                        scaled_kw(storages, "p_mw"),
                                        scaled_kw(storages, "q_mvar")):
        node = node_of_bus[int(bus)]
        household = book.first_at(node)
        if household is None:
            household = book.add_new(node, {"table": "storage", "index": int(index), "created": (
                "household with zero load created for this storage (no household at its bus)")})
        household["p_load_kw"] += float(p_kw)
        household["q_load_kvar"] += float(q_kvar)
        household["meta"]["pandapower"].setdefault("storage", []).append(int(index))


# ----------------------------------------------------------------------------- balanced equivalents


def balanced_equivalent(net):
    """A copy of ``net`` with asymmetric loads/sgens replaced by balanced ones of the same totals.

    Each in-service ``asymmetric_load`` (``asymmetric_sgen``) becomes a ``load`` (``sgen``) at
    its bus with ``p_mw = p_a_mw + p_b_mw + p_c_mw`` and ``q_mvar`` likewise (same scaling and
    name), and the asymmetric tables are emptied. This is the positive-sequence study of the
    grid: phase imbalance, neutral currents and zero-sequence data are not represented (lines
    and transformers keep their positive-sequence parameters). Used for the IEEE European LV
    feeder (``pandapower.networks.ieee_european_lv_asymmetric``). A missing
    ``trafo.tap_dependency_table`` column (nets saved before pandapower 3.0) is added as False,
    which is what pandapower assumes, to avoid its deprecation warning.
    """
    import copy

    import pandapower

    balanced = copy.deepcopy(net)
    for table, target in (("asymmetric_load", "load"), ("asymmetric_sgen", "sgen")):
        frame = balanced.get(table)
        if not isinstance(frame, pd.DataFrame) or frame.empty:
            continue
        for index, element in frame[_in_service(frame)].iterrows():
            p_mw = float(element[["p_a_mw", "p_b_mw", "p_c_mw"]].sum())
            q_mvar = float(element[["q_a_mvar", "q_b_mvar", "q_c_mvar"]].sum())
            create = pandapower.create_load if target == "load" else pandapower.create_sgen
            create(balanced, bus=int(element["bus"]), p_mw=p_mw, q_mvar=q_mvar,
                   scaling=_number(element.get("scaling"), 1.0), name=_text(element.get("name")))
        balanced[table] = frame.iloc[0:0]
    if "tap_dependency_table" not in balanced.trafo:  # nets saved before pandapower 3.0
        balanced.trafo["tap_dependency_table"] = False
    return balanced
