"""Line and transformer records of the case, with pandapower's tap conventions."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from dercoord.errors import InputError
from dercoord.importers.pandapower._refusals import _check_transformer_supported
from dercoord.importers.pandapower._tables import (
    _changer_type, _has_tap_offset, _number, _text)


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
