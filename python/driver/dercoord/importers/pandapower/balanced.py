"""Asymmetric pandapower nets as their balanced (positive-sequence) equivalent."""
from __future__ import annotations

import pandas as pd

from dercoord.importers.pandapower._tables import _in_service, _number, _text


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
