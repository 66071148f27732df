"""The grid's topology: buses fused by closed bus-bus switches into nodes, the branches that
connect them, and the check that the result is radial and connected to the slack."""
from __future__ import annotations

import numpy as np
import pandas as pd

from dercoord.errors import InputError
from dercoord.importers.pandapower._tables import _in_service, _text

try:  # dercoord.errors re-exports the core's classes
    from dercoord.errors import TopologyError
except ImportError:  # an errors module that does not (yet) name it
    from dercoord._core import TopologyError


class ImportTopologyError(TopologyError, InputError):
    """A pandapower net whose topology dercoord cannot take (a loop, an island).

    A ``TopologyError``, as ``Network::build`` raises for the same grid given as a case, and an
    ``InputError``, as every other refusal of the importer, so that either ``except`` catches it.
    """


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
    """Refuse loops (naming the branch that closes one) and islands (naming a bus), with an
    ``ImportTopologyError``."""
    sets = _UnionFind(set(node_of_bus.values()))
    for table, frame, (a, b) in (("line", lines, ("from_bus", "to_bus")),
                                 ("trafo", trafos, ("hv_bus", "lv_bus"))):
        for index, bus_a, bus_b in zip(frame.index, frame[a], frame[b]):
            if not sets.union(node_of_bus[int(bus_a)], node_of_bus[int(bus_b)]):
                raise ImportTopologyError(f"pandapower {table} {index}: closes a loop between buses "
                                 f"{int(bus_a)} and {int(bus_b)} (meshed grid; dercoord needs a "
                                 "radial one)")
    slack_root = sets.find(slack_node)
    islanded = sorted(bus for bus, node in node_of_bus.items() if sets.find(node) != slack_root)
    if islanded:
        bus = islanded[0]
        raise ImportTopologyError(f"pandapower bus {bus} ('{_text(net.bus.at[bus, 'name'])}'): not "
                         f"connected to the ext_grid bus (an island of {len(islanded)} in-service "
                         "buses; open switches or out-of-service branches split the grid)")


def _node_records(net, node_of_bus: dict[int, int]) -> list[dict]:
    nodes = sorted(set(node_of_bus.values()))
    return [{"id": node, "vn_kv": float(net.bus.at[node, "vn_kv"]),
             "name": _text(net.bus.at[node, "name"])} for node in nodes]
