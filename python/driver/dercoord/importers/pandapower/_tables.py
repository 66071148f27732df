"""Reading pandapower's tables: in-service masks, and cells that may be missing or NaN."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd


def _in_service(frame: pd.DataFrame) -> np.ndarray:
    if "in_service" not in frame:
        return np.ones(len(frame), dtype=bool)
    return frame["in_service"].fillna(False).to_numpy(dtype=bool)


def _text(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return str(value)


def _number(value, default: float) -> float:
    if value is None or pd.isna(value):
        return default
    return float(value)


def _changer_type(value) -> str | None:
    if value is None or (isinstance(value, float) and math.isnan(value)) or value is pd.NA:
        return None
    return str(value) if str(value) not in ("", "None", "nan") else None


def _has_tap_offset(trafo: pd.Series, which: str = "") -> bool:
    position = _number(trafo.get(f"tap{which}_pos"), math.nan)
    neutral = _number(trafo.get(f"tap{which}_neutral"), 0.0)
    return not math.isnan(position) and position != neutral
