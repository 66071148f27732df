"""Households: one per load, with the sgens as PV and the storages as load added to them."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from dercoord.errors import InputError
from dercoord.importers.pandapower._refusals import _refuse_voltage_dependent_loads
from dercoord.importers.pandapower._tables import _in_service, _text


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
