"""The three-phase case dicts the importers and the phase assignment write use only the fields
of docs/case_format.md (version 1 plus "Three-phase (unbalanced) cases", whose table is read
from the document here) and keep its rules: r_abc_ohm / x_abc_ohm together and not with
r0_ohm / x0_ohm, b_abc_us only with r_abc_ohm, 3x3 symmetric matrices, phases and vector groups
among the allowed values. Until the C++ reader knows the three-phase fields, this is the check
that the dicts are what the format says."""
from __future__ import annotations

import math
import os
import re

import numpy as np
import pytest

import dercoord
from dercoord.importers.pandapower import from_pandapower
from dercoord.phasing import assign_phases

DOC = os.path.join(os.path.dirname(__file__), "..", "..", "docs", "case_format.md")

V1 = {
    "top": {"format", "version", "name", "f_hz", "nodes", "slack", "lines", "transformers",
            "households", "limits", "costs", "step", "power_flow", "coordination", "meta"},
    "nodes[]": {"id", "vn_kv", "name", "meta"},
    "slack": {"node", "vm_pu", "va_deg", "meta"},
    "lines[]": {"id", "from_node", "to_node", "r_ohm", "x_ohm", "g_us", "b_us", "i_max_a",
                "name", "meta"},
    "transformers[]": {"id", "hv_node", "lv_node", "sn_kva", "vn_hv_kv", "vn_lv_kv",
                       "vk_percent", "vkr_percent", "pfe_kw", "i0_percent", "shift_deg",
                       "tap_ratio", "name", "meta"},
    "households[]": {"id", "node", "name", "p_load_kw", "q_load_kvar", "pv", "ev", "hp", "meta"},
    "pv": {"s_kva", "p_fore_kw", "pf_min", "q_sched_kvar", "meta"},
    "ev": {"s_kva", "p_sched_kw", "pf_min", "soc", "q_sched_kvar", "departure_step", "meta"},
    "hp": {"p_max_kw", "p_set_kw", "pf", "temp_dev_degc", "temp_band_degc", "meta"},
}


def _three_phase_fields() -> dict[str, set[str]]:
    """{where: fields} of the document's three-phase table."""
    text = open(DOC, encoding="utf-8").read()
    section = text[text.index("## Three-phase (unbalanced) cases"):text.index("## Full example")]
    fields: dict[str, set[str]] = {}
    for where, names in re.findall(r"^\| (top level|`[^|]+`) \| ([^|]+) \|", section, re.M):
        where = "top" if where == "top level" else where.strip("`")
        for place in [w.strip(" `") for w in where.split(",")]:
            fields.setdefault(place, set()).update(re.findall(r"`(\w+)`", names))
    return fields


def allowed_fields() -> dict[str, set[str]]:
    allowed = {k: set(v) for k, v in V1.items()}
    for where, names in _three_phase_fields().items():
        allowed.setdefault(where, set()).update(names)
    return allowed


def check_case(case: dict) -> None:
    allowed = allowed_fields()
    assert set(case) <= allowed["top"], set(case) - allowed["top"]
    assert case.get("phase_model", "balanced") in ("balanced", "unbalanced")
    assert set(case["slack"]) <= allowed["slack"]
    for table in ("nodes", "lines", "transformers", "households"):
        for i, record in enumerate(case.get(table, [])):
            extra = set(record) - allowed[table + "[]"]
            assert not extra, f"{table}[{i}]: {extra}"
    for line in case.get("lines", []):
        assert ("r_abc_ohm" in line) == ("x_abc_ohm" in line)
        assert not ("r_abc_ohm" in line and ("r0_ohm" in line or "x0_ohm" in line))
        assert "b_abc_us" not in line or "r_abc_ohm" in line
        for key in ("r_abc_ohm", "x_abc_ohm", "b_abc_us"):
            if key in line:
                m = np.asarray(line[key], dtype=float)
                assert m.shape == (3, 3) and np.allclose(m, m.T, rtol=0, atol=1e-15)
        for key in ("r_ohm", "x_ohm", "r0_ohm", "x0_ohm", "g0_us", "b0_us"):
            if key in line:
                assert math.isfinite(line[key]) and 0 <= line[key] <= 1e6, (line["id"], key)
    for trafo in case.get("transformers", []):
        assert trafo.get("vector_group", "Dyn") in ("Dyn", "YNyn")
        assert 0 < trafo.get("vk0_percent", trafo["vk_percent"]) <= 100
    for h in case.get("households", []):
        assert h.get("phase", "abc") in ("a", "b", "c", "abc")
        for kind in ("pv", "ev", "hp"):
            if kind in h:
                assert set(h[kind]) <= allowed[kind], (h["id"], kind, set(h[kind]))
                assert h[kind].get("phase", "abc") in ("a", "b", "c", "abc")


def test_the_document_table_is_read():
    fields = _three_phase_fields()
    assert {"r0_ohm", "x0_ohm", "r_abc_ohm", "b_abc_us"} <= fields["lines[]"]
    assert {"vector_group", "vk0_percent"} <= fields["transformers[]"]
    assert fields["top"] == {"phase_model"} and "phase" in fields["pv"]


def test_from_opendss_case_fields():
    from opendss_reference import IEEE_EU_LV

    check_case(dercoord.from_opendss(IEEE_EU_LV, 565))


def test_from_pandapower_case_fields():
    import pandapower.networks as pn

    from test_import_pandapower_3ph import asym_net

    check_case(from_pandapower(asym_net()))
    check_case(from_pandapower(pn.ieee_european_lv_asymmetric("on_peak_566")))


def test_assign_phases_case_fields(simbench_grid):
    import copy

    case = copy.deepcopy(simbench_grid("1-LV-rural1--0-sw").case)
    for h in case["households"]:
        h["pv"], h["ev"], h["hp"] = {"s_kva": 5.0}, {"s_kva": 11.0}, {"p_max_kw": 3.0}
    phased = assign_phases(case, method="random", seed=1, ev="abc", devices="independent")
    check_case(phased)
    assert {h["pv"]["phase"] for h in phased["households"]} <= {"a", "b", "c"}
