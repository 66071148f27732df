"""What the case format cannot represent: refused with an ``InputError`` naming the table and
index (unsupported element tables, no or several slacks, transformer features, voltage-dependent
loads)."""
from __future__ import annotations

import pandas as pd

from dercoord.errors import InputError
from dercoord.importers.pandapower._tables import (
    _changer_type, _has_tap_offset, _in_service, _number)

#: Element tables the case format cannot represent (refused when an element is in service).
UNSUPPORTED_TABLES = (
    "gen", "trafo3w", "impedance", "ward", "xward", "dcline", "shunt", "motor", "svc", "tcsc", "ssc", "vsc", "b2b_vsc", "line_dc", "bus_dc",
    "source_dc", "load_dc",
)
_LOAD_VOLTAGE_DEPENDENCE_COLUMNS = (
    "const_z_p_percent", "const_i_p_percent", "const_z_q_percent", "const_i_q_percent",
    "const_z_percent", "const_i_percent",
)
_LEAKAGE_SPLIT_COLUMNS = ("leakage_resistance_ratio_hv", "leakage_reactance_ratio_hv")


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


def _refuse_voltage_dependent_loads(loads: pd.DataFrame) -> None:
    for column in _LOAD_VOLTAGE_DEPENDENCE_COLUMNS:
        if column not in loads:
            continue
        nonzero = loads[column].fillna(0.0).to_numpy(float) != 0.0
        if nonzero.any():
            index = loads.index[nonzero][0]
            raise InputError(f"pandapower load {index}: {column} = {loads.at[index, column]} "
                             "!= 0; only constant-power loads are supported")
