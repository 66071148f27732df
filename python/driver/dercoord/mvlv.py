"""SimBench MV+LV datasets split into LV feeders and the MV grid they hang under.

A ``1-MVLV-<rural|semiurb|urban|comm>-all-<0|1|2>-sw`` net holds one MV grid and every LV grid
under it, each LV grid behind its own MV/LV transformer. :func:`split_mvlv` cuts it into

- one :class:`Feeder` per MV/LV transformer: the transformer, its HV bus (the feeder's slack,
  an ``ext_grid`` at ``LV_SLACK_VM_PU`` as in SimBench's own LV grids) and every LV bus reached
  from its LV bus through in-service lines and closed switches, with the loads, sgens and
  storages on them. The island agrees with the bus ``subnet`` column (checked);
- the :class:`MvGrid`: every bus, line, switch, load and sgen of the HV and MV levels, the
  HV/MV transformers (parallel ones between the same fused buses merged into one with
  ``parallel`` = their number, which pandapower computes identically) and the ``ext_grid``;
  each feeder's point of connection is its transformer's HV bus. The open switches of the MV
  rings stay open, so the MV grid is radial.

Feeders carry no profile tables: they share one :class:`ProfileShapes` (SimBench's per-unit
shapes of the dataset, plus SimBench's heat-pump shapes where the dataset has none, as the
scenario needs them), so that a feeder pickles to a few hundred kB instead of ~19 MB.
Every feeder keeps its own loads (their rated values and profile names).
"""
from __future__ import annotations

import copy
import functools
import hashlib
import io
import logging
import pickle
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from dercoord.errors import InputError

#: The SimBench LV grids' slack voltage (their ext_grid at the MV side of the transformer).
LV_SLACK_VM_PU = 1.025
#: Where the heat-pump shapes come from when the MV+LV dataset has none (scenario 0).
HP_SHAPE_GRID = "1-LV-rural2--2-sw"
#: Element tables a feeder takes from the MV+LV net (by bus).
_ELEMENT_TABLES = ("load", "sgen", "storage")


@dataclass
class ProfileShapes:
    """SimBench's per-unit profile tables (``net.profiles``: name -> steps x shapes), shared by
    every feeder of a dataset."""

    tables: dict

    @property
    def sha256(self) -> str:
        digest = hashlib.sha256()
        for name in sorted(self.tables):
            frame = self.tables[name]
            digest.update(name.encode())
            digest.update(",".join(map(str, frame.columns)).encode())
            digest.update(np.ascontiguousarray(frame.select_dtypes("number").to_numpy()).tobytes())
        return digest.hexdigest()


@dataclass
class Feeder:
    """One LV feeder: a small pandapower net (no profiles) and where it hangs in the MV grid."""

    name: str                 # the LV grid's subnet name, e.g. "LV1.201"
    net: object               # pandapower net, ext_grid at the transformer's HV bus
    mv_bus: int               # the transformer's HV bus in the MV+LV net
    trafo: int                # the MV/LV transformer's index in the MV+LV net
    topology: str = ""        # sha256 of the lines and transformer (same grid type: same hash)

    def net_with(self, shapes: ProfileShapes):
        """The feeder's net with the shared profile tables attached (a shallow copy)."""
        net = copy.copy(self.net)
        net["profiles"] = shapes.tables
        return net

    @property
    def sha256(self) -> str:
        """Hash of the feeder's own data (buses, branches, elements; not the shared shapes)."""
        digest = hashlib.sha256()
        for table in ("bus", "line", "trafo", "switch", "ext_grid", *_ELEMENT_TABLES):
            frame = self.net[table]
            columns = [c for c in frame.columns if c not in ("geo",)]
            digest.update(table.encode())
            digest.update(pd.util.hash_pandas_object(frame[columns].astype(str),
                                                     index=True).to_numpy().tobytes())
        return digest.hexdigest()


@dataclass
class MvGrid:
    """The HV+MV part of an MV+LV net (pandapower, radial), the feeders' points of connection
    and the MV-level loads' and sgens' own profiles (absolute, MW / Mvar, steps x elements)."""

    net: object
    feeder_bus: dict                    # feeder name -> MV bus (its transformer's HV bus)
    profiles: dict = field(default_factory=dict)  # ("load"|"sgen", "p_mw"|"q_mvar") -> frame


def is_mvlv_code(code: str) -> bool:
    return isinstance(code, str) and code.startswith("1-MVLV-") and code.endswith("-sw")


def load_mvlv(code: str, *, cache_dir=None):
    """The SimBench MV+LV net ``code`` (e.g. ``1-MVLV-semiurb-all-0-sw``), with its profiles."""
    import simbench

    from dercoord.importers.simbench import load_simbench

    if not is_mvlv_code(code) or code not in simbench.collect_all_simbench_codes():
        raise InputError(f"unknown SimBench MV+LV code {code!r} (e.g. 1-MVLV-semiurb-all-0-sw)")
    return load_simbench(code, cache_dir=cache_dir)


def mv_lv_trafos(net) -> pd.DataFrame:
    """The in-service MV/LV transformers (HV side >= 1 kV, LV side < 1 kV)."""
    t = net.trafo
    return t[(t["vn_hv_kv"] >= 1.0) & (t["vn_lv_kv"] < 1.0) & t["in_service"].astype(bool)]


def _graph_components(net, buses: pd.Index) -> dict[int, int]:
    """Union-find over in-service lines and closed switches among ``buses`` (transformers not
    included): bus -> root."""
    parent = {int(b): int(b) for b in buses}

    def find(b):
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        return b

    def join(a, b):
        if a in parent and b in parent:
            ra, rb = find(a), find(b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)

    line = net.line[net.line["in_service"].astype(bool)]
    open_line = set(net.switch.loc[(net.switch["et"] == "l") & ~net.switch["closed"].astype(bool),
                                   "element"].astype(int))
    for idx, f, t in zip(line.index, line["from_bus"], line["to_bus"]):
        if int(idx) not in open_line:
            join(int(f), int(t))
    bb = net.switch[(net.switch["et"] == "b") & net.switch["closed"].astype(bool)]
    for b, e in zip(bb["bus"], bb["element"]):
        join(int(b), int(e))
    return {b: find(b) for b in parent}


def split_mvlv(net, shapes_from=None) -> tuple[list[Feeder], MvGrid, ProfileShapes]:
    """Feeders (one per MV/LV transformer, in transformer order), the MV grid and the shared
    profile shapes of an MV+LV net. ``shapes_from``: a SimBench net to take heat-pump shapes
    from when ``net`` has none (default: ``HP_SHAPE_GRID``, loaded on demand)."""
    trafos = mv_lv_trafos(net)
    if trafos.empty:
        raise InputError("the net has no MV/LV transformer (HV side >= 1 kV, LV side < 1 kV)")
    lv_buses = net.bus.index[net.bus["vn_kv"] < 1.0]
    root = _graph_components(net, lv_buses)
    members: dict[int, list[int]] = {}
    for bus, r in root.items():
        members.setdefault(r, []).append(bus)
    feeders, used = [], set()
    for t_idx, trafo in trafos.iterrows():
        island = sorted(members[root[int(trafo["lv_bus"])]])
        r = root[int(trafo["lv_bus"])]
        if r in used:
            raise InputError(f"trafo {t_idx}: its LV island is fed by a second transformer "
                             "(meshed LV grids are not split)")
        used.add(r)
        subnets = set(net.bus.loc[island, "subnet"].astype(str)) if "subnet" in net.bus else set()
        name = subnets.pop() if len(subnets) == 1 else f"trafo{t_idx}"
        if len(subnets) > 0:
            raise InputError(f"trafo {t_idx}: its LV island spans several subnets")
        feeders.append(_feeder_net(net, name, int(t_idx), int(trafo["hv_bus"]), island))
    names = [f.name for f in feeders]
    if len(set(names)) != len(names):
        raise InputError("two feeders share a subnet name")
    mv = _mv_grid(net, lv_buses, {f.name: f.mv_bus for f in feeders})
    return feeders, mv, _shapes(net, shapes_from)


@functools.lru_cache(maxsize=1)
def _empty_net():
    import pandapower as pp

    return pp.create_empty_network()   # ~0.3 s: made once, copied per feeder


def _subnet(net, buses, trafos=None):
    """The tables of ``net`` on ``buses`` (copies; lines and switches with both ends inside),
    in an otherwise empty net: ``pandapower.toolbox.select_subnet`` without its cost (it
    copies the whole net's other tables, ~1 s per feeder on a 9,099-bus net)."""
    sub = copy.deepcopy(_empty_net())
    sub["f_hz"], sub["sn_mva"] = net.f_hz, net.sn_mva
    buses = pd.Index(buses)
    sub["bus"] = net.bus.loc[buses].copy()
    line = net.line[net.line["from_bus"].isin(buses) & net.line["to_bus"].isin(buses)]
    sub["line"] = line.copy()
    trafo = (net.trafo[net.trafo["hv_bus"].isin(buses) & net.trafo["lv_bus"].isin(buses)]
             if trafos is None else net.trafo.loc[trafos])
    sub["trafo"] = trafo.copy()
    sw = net.switch[net.switch["bus"].isin(buses)]
    keep = (((sw["et"] == "b") & sw["element"].isin(buses))
            | ((sw["et"] == "l") & sw["element"].isin(line.index))
            | ((sw["et"] == "t") & sw["element"].isin(trafo.index)))
    sub["switch"] = sw[keep].copy()
    for table in _ELEMENT_TABLES:
        if table in net and len(net[table]):
            sub[table] = net[table][net[table]["bus"].isin(buses)].copy()
    if len(net.ext_grid):
        sub["ext_grid"] = net.ext_grid[net.ext_grid["bus"].isin(buses)].copy()
    return sub


def _feeder_net(net, name, t_idx, mv_bus, island) -> Feeder:
    import pandapower as pp

    sub = _subnet(net, [mv_bus, *island], trafos=[t_idx])
    for table in _ELEMENT_TABLES:   # nothing at the MV bus belongs to the feeder
        sub[table] = sub[table][sub[table]["bus"] != mv_bus]
    sub["ext_grid"] = sub.ext_grid.iloc[0:0]
    pp.create_ext_grid(sub, mv_bus, vm_pu=LV_SLACK_VM_PU, name=f"{name} slack")
    sub.name = name
    return Feeder(name, sub, mv_bus, t_idx, _topology_hash(sub, mv_bus))


def _topology_hash(sub, mv_bus) -> str:
    """Bus-index-free hash of a feeder's lines and transformer: equal for copies of one grid."""
    rank = {int(b): i for i, b in enumerate(sub.bus.index)}
    lines = sub.line
    rows = sorted((rank[int(f)], rank[int(t)], float(r), float(x), float(l), float(i))
                  for f, t, r, x, l, i in zip(lines["from_bus"], lines["to_bus"],
                                              lines["r_ohm_per_km"], lines["x_ohm_per_km"],
                                              lines["length_km"], lines["max_i_ka"]))
    trafo = sub.trafo.iloc[0]
    text = repr((rows, str(trafo["std_type"]), float(trafo["sn_mva"]), rank[mv_bus]))
    return hashlib.sha256(text.encode()).hexdigest()


def _mv_grid(net, lv_buses, feeder_bus: dict) -> MvGrid:
    from dercoord.importers.simbench import absolute_profiles

    mv_buses = net.bus.index.difference(lv_buses)
    mv = _subnet(net, mv_buses)
    mv.trafo = _merged_parallel(mv)
    mv.switch = mv.switch[~((mv.switch["et"] == "t") & ~mv.switch["element"].isin(mv.trafo.index))]
    mv.name = "MV"
    with_profiles = _subnet(net, mv_buses)
    with_profiles["profiles"] = net.profiles
    simbench_log = logging.getLogger("simbench")
    level = simbench_log.level
    simbench_log.setLevel(logging.ERROR)   # "profile column missing" for empty gen tables
    try:
        absolute = absolute_profiles(with_profiles)   # the MV elements only (the LV ones: GBs)
    finally:
        simbench_log.setLevel(level)
    profiles = {}
    for (table, column), frame in absolute.items():
        if table in ("load", "sgen") and column in ("p_mw", "q_mvar"):
            keep = frame.columns.intersection(mv[table].index)
            profiles[(table, column)] = frame[keep].copy()
    return MvGrid(mv, feeder_bus, profiles)


def _merged_parallel(mv) -> pd.DataFrame:
    """HV/MV transformers between the same fused bus pair (SimBench's substations join both
    sides with bus-bus switches) as one transformer with ``parallel`` = their number."""
    root = _graph_components(mv, mv.bus.index)
    trafo = mv.trafo.copy()
    key = [(root[int(h)], root[int(l)]) for h, l in zip(trafo["hv_bus"], trafo["lv_bus"])]
    trafo["_key"] = key
    keep = []
    for _, group in trafo.groupby("_key", sort=False):
        first = group.index[0]
        same = group.drop(columns=["_key", "name", "hv_bus", "lv_bus"]).astype(str)
        if len(group) > 1 and (same.nunique() > 1).any():
            raise InputError(f"transformers {list(group.index)} are parallel but differ; "
                             "they cannot be merged")
        trafo.loc[first, "parallel"] = int(group["parallel"].sum())
        keep.append(first)
    return trafo.loc[keep].drop(columns="_key")


def _shapes(net, shapes_from) -> ProfileShapes:
    from dercoord.scenario import _shape_names

    tables = {name: frame for name, frame in net.profiles.items()
              if isinstance(frame, pd.DataFrame)
              and name in ("load", "renewables", "powerplants", "storage")}
    try:
        _shape_names(net, "load", ("Air_", "Soil_"), "_pload")
    except ValueError:
        from dercoord.importers.simbench import load_simbench

        source = shapes_from if shapes_from is not None else load_simbench(HP_SHAPE_GRID)
        hp = [c for c in source.profiles["load"].columns if c.startswith(("Air_", "Soil_"))]
        tables["load"] = pd.concat([tables["load"], source.profiles["load"][hp]], axis=1)
    return ProfileShapes(tables)


def feeder_bytes(feeder: Feeder) -> int:
    """Size of a pickled feeder (bytes): what one task ships."""
    buffer = io.BytesIO()
    pickle.dump(feeder, buffer, protocol=pickle.HIGHEST_PROTOCOL)
    return buffer.tell()
