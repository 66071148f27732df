"""Line and transformer records of the case, with pandapower's tap conventions."""
from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd

from dercoord.errors import InputError
from dercoord.importers.pandapower._refusals import _check_transformer_supported
from dercoord.importers.pandapower._tables import (
    _changer_type, _has_tap_offset, _number, _text)


def _line_records(lines: pd.DataFrame, node_of_bus: dict[int, int], f_hz: float,
                  unbalanced: bool = False) -> list[dict]:
    length_km = lines["length_km"].to_numpy(float)
    parallel = lines["parallel"].to_numpy(float)
    g_per_km = lines["g_us_per_km"].fillna(0.0).to_numpy(float) if "g_us_per_km" in lines \
        else np.zeros(len(lines))
    r_ohm = lines["r_ohm_per_km"].to_numpy(float) * length_km / parallel
    x_ohm = lines["x_ohm_per_km"].to_numpy(float) * length_km / parallel
    b_us = 2.0 * math.pi * f_hz * lines["c_nf_per_km"].to_numpy(float) * length_km * parallel * 1e-3
    g_us = g_per_km * length_km * parallel
    i_max_a = lines["max_i_ka"].to_numpy(float) * 1000.0 * lines["df"].to_numpy(float) * parallel
    records = [{"id": int(index), "from_node": node_of_bus[int(f)],
                "to_node": node_of_bus[int(t)], "r_ohm": float(r), "x_ohm": float(x),
                "g_us": float(g), "b_us": float(b), "i_max_a": float(i), "name": _text(line_name)}
               for index, f, t, r, x, g, b, i, line_name in zip(
                   lines.index, lines["from_bus"], lines["to_bus"], r_ohm, x_ohm, g_us, b_us,
                   i_max_a, lines["name"])]
    if unbalanced:
        _add_zero_sequence(records, lines, length_km, parallel, f_hz)
    return records


def _add_zero_sequence(records: list[dict], lines: pd.DataFrame, length_km, parallel,
                       f_hz: float) -> None:
    """``r0_ohm``, ``x0_ohm`` (per km x length / parallel) and ``b0_us`` (2 pi f c0 length
    parallel) where the line has ``r0_ohm_per_km`` / ``x0_ohm_per_km`` / ``c0_nf_per_km``; a
    line without them keeps the format's default (zero sequence = positive sequence)."""
    def column(name):
        if name not in lines:
            return np.full(len(lines), np.nan)
        return pd.to_numeric(lines[name], errors="coerce").to_numpy(float)

    r0, x0, c0 = column("r0_ohm_per_km"), column("x0_ohm_per_km"), column("c0_nf_per_km")
    for k, record in enumerate(records):
        has_r0, has_x0 = not np.isnan(r0[k]), not np.isnan(x0[k])
        if has_r0 != has_x0:
            missing = "x0_ohm_per_km" if has_r0 else "r0_ohm_per_km"
            raise InputError(f"pandapower line {record['id']}: {missing} is missing (give "
                             "r0_ohm_per_km and x0_ohm_per_km together)")
        if has_r0:
            record["r0_ohm"] = float(r0[k] * length_km[k] / parallel[k])
            record["x0_ohm"] = float(x0[k] * length_km[k] / parallel[k])
        if not np.isnan(c0[k]):
            record["b0_us"] = float(2.0 * math.pi * f_hz * c0[k] * length_km[k] * parallel[k]
                                    * 1e-3)


def _transformer_records(trafos: pd.DataFrame, node_of_bus,
                         unbalanced: bool = False) -> tuple[list[dict], list[int]]:
    records, taps_ignored = [], []
    for index, trafo in trafos.iterrows():
        _check_transformer_supported(index, trafo)
        tap = _tap_ratio_and_scaling(index, trafo)
        if tap is None:
            tap = (1.0, 1.0)
            if _has_tap_offset(trafo):
                taps_ignored.append(int(index))
        record = _transformer_record(index, trafo, node_of_bus, *tap)
        if unbalanced:
            _add_transformer_phase_data(index, trafo, record, tap[1])
        records.append(record)
    return records, taps_ignored


#: pandapower vector groups (without clock number) -> the case's.
_VECTOR_GROUPS = {"dyn": "Dyn", "ynyn": "YNyn"}


def _add_transformer_phase_data(index, trafo: pd.Series, record: dict, impedance_scale: float
                                ) -> None:
    """``vector_group`` from pandapower's (``Dyn``, ``YNyn``, with or without the clock number,
    which must then be ``shift_degree / 30``; absent: Dyn for an odd clock, refused for an even
    one), ``vk0_percent`` / ``vkr0_percent`` where
    given (scaled like ``vk`` by an LV tap)."""
    group = _text(trafo.get("vector_group")).strip()
    clock = round(record["shift_deg"] / 30.0) % 12
    if group:
        match = re.fullmatch(r"([A-Za-z]+)(\d*)", group)
        vector_group = _VECTOR_GROUPS.get(match.group(1).lower()) if match else None
        if vector_group is None:
            raise InputError(f"pandapower trafo {index}: vector_group '{group}' is not supported "
                             "in a three-phase case (only Dyn and YNyn)")
        if match.group(2) and int(match.group(2)) % 12 != clock:
            raise InputError(f"pandapower trafo {index}: vector_group '{group}' says clock "
                             f"{match.group(2)} but shift_degree is {record['shift_deg']}")
    else:
        vector_group = "Dyn" if clock % 2 == 1 else None
        if vector_group is None:
            raise InputError(f"pandapower trafo {index}: no vector_group and shift_degree "
                             f"{record['shift_deg']}; give vector_group (Dyn or YNyn)")
    if (vector_group == "Dyn") != (clock % 2 == 1) or \
            abs(record["shift_deg"] - 30.0 * round(record["shift_deg"] / 30.0)) > 1e-9:
        raise InputError(f"pandapower trafo {index}: shift_degree {record['shift_deg']} does not "
                         f"fit vector group {vector_group} (Dyn: an odd multiple of 30 deg, "
                         "YNyn: an even one)")
    record["vector_group"] = vector_group
    vk0 = _number(trafo.get("vk0_percent"), math.nan)
    vkr0 = _number(trafo.get("vkr0_percent"), math.nan)
    if not math.isnan(vk0):
        record["vk0_percent"] = vk0 * impedance_scale
    if not math.isnan(vkr0):
        record["vkr0_percent"] = vkr0 * impedance_scale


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
