"""Households: one per load, with the sgens as PV and the storages as load added to them; the
asymmetric loads and sgens per phase (three-phase cases) or as their totals (balanced)."""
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

    def first_at(self, node: int, three_phase: bool = False) -> dict | None:
        """The first household at ``node`` (with ``three_phase``: the first whose base load is
        on all three phases)."""
        for household_id in self.at_node.get(node, []):
            record = self.by_id[household_id]
            if not three_phase or record.get("phase", "abc") == "abc":
                return record
        return None

    def records(self) -> list[dict]:
        return list(self.by_id.values())


def _households(net, node_of_bus: dict[int, int], unbalanced: bool = False) -> _HouseholdBook:
    first_new_id = int(net.load.index.max()) + 1 if len(net.load) else 0
    book = _HouseholdBook(next_new_id=first_new_id)
    _add_loads(net, node_of_bus, book)
    _add_asymmetric_loads(net, node_of_bus, book, unbalanced)
    _add_sgens(net, node_of_bus, book, unbalanced)
    _add_asymmetric_sgens(net, node_of_bus, book, unbalanced)
    _add_storages(net, node_of_bus, book, unbalanced)
    return book


_PHASES = ("a", "b", "c")


def phase_parts(p_kw: np.ndarray, q_kvar: np.ndarray) -> list[tuple[str, float, float]]:
    """How a per-phase (a, b, c) triple becomes case records: [(phase, p_kw, q_kvar), ...].

    Balanced (the three P equal and the three Q equal): one ``"abc"`` part with the totals.
    Otherwise one single-phase part per phase that carries power (P or Q not zero), exact per
    phase: a triple with one such phase is one single-phase record, a mixed triple (e.g. 2, 1, 0
    kW) two or three. All zero: one ``"abc"`` part of zero."""
    p_kw, q_kvar = np.asarray(p_kw, float), np.asarray(q_kvar, float)
    if (p_kw == p_kw[0]).all() and (q_kvar == q_kvar[0]).all():
        return [("abc", float(p_kw.sum()), float(q_kvar.sum()))]
    return [(_PHASES[k], float(p_kw[k]), float(q_kvar[k])) for k in range(3)
            if p_kw[k] != 0.0 or q_kvar[k] != 0.0]


def _phase_columns(frame: pd.DataFrame, table: str) -> tuple[np.ndarray, np.ndarray]:
    """(p_kw, q_kvar) arrays (elements, 3), scaled."""
    for column in [f"{x}_{p}_{u}" for x, u in (("p", "mw"), ("q", "mvar")) for p in _PHASES]:
        if column not in frame:
            raise InputError(f"pandapower {table}: column '{column}' is missing")
    p = np.stack([scaled_kw(frame, f"p_{ph}_mw") for ph in _PHASES], axis=1)
    q = np.stack([scaled_kw(frame, f"q_{ph}_mvar") for ph in _PHASES], axis=1)
    return p, q


def _refuse_delta(frame: pd.DataFrame, table: str) -> None:
    if "type" not in frame:
        return
    for index, kind in zip(frame.index, frame["type"]):
        if _text(kind) not in ("", "wye"):
            raise InputError(f"pandapower {table} {index}: type '{_text(kind)}' is not supported "
                             "(only 'wye', phase to neutral)")


def _add_asymmetric_loads(net, node_of_bus, book: _HouseholdBook, unbalanced: bool) -> None:
    loads = _active_elements(net, "asymmetric_load", node_of_bus)
    if loads.empty:
        return
    _refuse_delta(loads, "asymmetric_load")
    p, q = _phase_columns(loads, "asymmetric_load")
    names = loads["name"] if "name" in loads else [""] * len(loads)
    for row, (index, bus, load_name) in enumerate(zip(loads.index, loads["bus"], names)):
        node = node_of_bus[int(bus)]
        parts = phase_parts(p[row], q[row]) if unbalanced else \
            [(None, float(p[row].sum()), float(q[row].sum()))]
        for phase, p_kw, q_kvar in parts:
            meta = {"table": "asymmetric_load", "index": int(index)}
            record = book.add_new(node, meta)
            record["p_load_kw"], record["q_load_kvar"] = p_kw, q_kvar
            record["name"] = _text(load_name)
            if phase is not None:
                record["phase"] = phase
                meta["phase"] = phase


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


def _add_sgens(net, node_of_bus, book: _HouseholdBook, unbalanced: bool = False) -> None:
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
        if unbalanced:
            household["pv"]["phase"] = "abc"
        household["meta"]["pandapower"]["pv"] = {"table": "sgen", "index": int(index)}


def _add_asymmetric_sgens(net, node_of_bus, book: _HouseholdBook, unbalanced: bool) -> None:
    """Each phase part (``phase_parts``) of an asymmetric sgen is a PV of the first household at
    its node without a PV, else of a new household with zero load; its rating is the sgen's
    ``sn_mva`` shared in proportion to the parts' apparent power."""
    sgens = _active_elements(net, "asymmetric_sgen", node_of_bus)
    if sgens.empty:
        return
    _refuse_delta(sgens, "asymmetric_sgen")
    p, q = _phase_columns(sgens, "asymmetric_sgen")
    sn_kva = (sgens["sn_mva"].fillna(0.0).to_numpy(float) * 1000.0 if "sn_mva" in sgens
              else np.zeros(len(sgens)))
    for row, (index, bus) in enumerate(zip(sgens.index, sgens["bus"])):
        if (p[row] < 0.0).any():
            raise InputError(f"pandapower asymmetric_sgen {index}: a phase power times scaling "
                             f"is < 0 ({(p[row] / 1000.0).tolist()} MW); a PV cannot consume")
        node = node_of_bus[int(bus)]
        parts = phase_parts(p[row], q[row]) if unbalanced else \
            [(None, float(p[row].sum()), float(q[row].sum()))]
        total_s = sum(math.hypot(pk, qk) for _, pk, qk in parts)
        for phase, p_kw, q_kvar in parts:
            share = math.hypot(p_kw, q_kvar) / total_s if total_s > 0 else 1.0 / len(parts)
            household = book.first_without_pv(node)
            if household is None:
                household = book.add_new(node, {"table": "asymmetric_sgen", "index": int(index),
                                                "created": "household with zero load created "
                                                "for this sgen (no load without PV at its bus)"})
            household["pv"] = _pv_record(p_kw, q_kvar, float(sn_kva[row]) * share)
            meta = {"table": "asymmetric_sgen", "index": int(index)}
            if phase is not None:
                household["pv"]["phase"] = phase
                meta["phase"] = phase
            household["meta"]["pandapower"]["pv"] = meta


def _pv_record(p_kw: float, q_kvar: float, rating_kva: float) -> dict:
    """PV fields; the rating is the larger of sn and |p + jq| (so that p^2 + q^2 <= s^2 holds)."""
    s_kva = max(rating_kva, math.hypot(p_kw, q_kvar))
    while s_kva * s_kva < p_kw * p_kw + q_kvar * q_kvar:
        s_kva = math.nextafter(s_kva, math.inf)
    record = {"p_fore_kw": p_kw, "q_sched_kvar": q_kvar}
    if s_kva > 0.0:
        record["s_kva"] = s_kva
    return record


def _add_storages(net, node_of_bus, book: _HouseholdBook, unbalanced: bool = False) -> None:
    storages = _active_elements(net, "storage", node_of_bus)
    for index, bus, p_kw, q_kvar in zip(storages.index, storages["bus"],
                                        scaled_kw(storages, "p_mw"),
                                        scaled_kw(storages, "q_mvar")):
        node = node_of_bus[int(bus)]
        household = book.first_at(node, three_phase=unbalanced)
        if household is None:
            household = book.add_new(node, {"table": "storage", "index": int(index), "created": (
                "household with zero load created for this storage (no household at its bus)")})
        household["p_load_kw"] += float(p_kw)
        household["q_load_kvar"] += float(q_kvar)
        household["meta"]["pandapower"].setdefault("storage", []).append(int(index))
