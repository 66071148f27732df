"""The pandapower importer's three-phase part: asymmetric loads and sgens per phase, zero-
sequence line data, transformer vector groups and zero sequence, the ext_grid's short-circuit
impedance as a source line.

Reference: power-grid-model's asymmetric power flow of the *pandapower net* converted by
``power_grid_model_io``'s ``PandaPowerConverter`` (independent of dercoord), against
power-grid-model of the *case dict* the importer wrote (``pgm_reference``); agreement 1e-9 pu
(measured: 2.5e-11 pu on the small feeder, 3.1e-11 pu on pandapower's IEEE European LV feeder).
The converter models the ext_grid as a Thevenin source with sk = s_sc_max_mva (no voltage
factor), as the importer's source line does.
"""
from __future__ import annotations

import logging
import math

import numpy as np
import pandapower as pp
import pytest

from dercoord.errors import InputError  # noqa: E402
from dercoord.importers.pandapower import from_pandapower  # noqa: E402
from dercoord.importers.pandapower._households import phase_parts  # noqa: E402
from pgm_reference import solve_pgm  # noqa: E402

TOL_PU = 1e-9


def asym_net(short_circuit: bool = True):
    """MV ext_grid -- Dyn5 0.25 MVA -- four LV cable sections with zero-sequence data; single-
    phase, balanced and mixed asymmetric loads, a three-phase load, a single-phase and a
    three-phase PV."""
    net = pp.create_empty_network(f_hz=50.0)
    mv = pp.create_bus(net, 20.0, name="MV")
    lv = pp.create_bus(net, 0.4, name="LV busbar")
    buses = [pp.create_bus(net, 0.4, name=f"LV{i}") for i in range(4)]
    pp.create_ext_grid(net, mv, vm_pu=1.02, va_degree=0.0,
                       s_sc_max_mva=100.0 if short_circuit else math.nan, rx_max=0.1,
                       x0x_max=1.0, r0x0_max=0.1)
    pp.create_transformer_from_parameters(
        net, mv, lv, sn_mva=0.25, vn_hv_kv=20, vn_lv_kv=0.4, vk_percent=4.0, vkr_percent=1.2,
        pfe_kw=0.6, i0_percent=0.24, shift_degree=150, vector_group="Dyn", vk0_percent=4.0,
        vkr0_percent=1.2, mag0_percent=100, mag0_rx=0, si0_hv_partial=0.9)
    prev = lv
    for i, bus in enumerate(buses):
        pp.create_line_from_parameters(
            net, prev, bus, length_km=0.1 + 0.05 * i, r_ohm_per_km=0.206, x_ohm_per_km=0.080,
            c_nf_per_km=261, max_i_ka=0.27, r0_ohm_per_km=0.824, x0_ohm_per_km=0.32,
            c0_nf_per_km=150)
        prev = bus
    pp.create_asymmetric_load(net, buses[0], p_a_mw=0.004, q_a_mvar=0.001)
    pp.create_asymmetric_load(net, buses[1], p_b_mw=0.005, q_b_mvar=0.0015)
    pp.create_asymmetric_load(net, buses[2], p_a_mw=0.003, p_b_mw=0.003, p_c_mw=0.003,
                              q_a_mvar=0.001, q_b_mvar=0.001, q_c_mvar=0.001)
    pp.create_asymmetric_load(net, buses[3], p_a_mw=0.006, p_b_mw=0.002, p_c_mw=0.0,
                              q_a_mvar=0.001, q_b_mvar=0.0005, scaling=0.8)
    pp.create_load(net, buses[3], p_mw=0.009, q_mvar=0.002)
    pp.create_asymmetric_sgen(net, buses[3], p_c_mw=0.004, sn_mva=0.005)
    pp.create_sgen(net, buses[1], p_mw=0.006, q_mvar=0.0)
    return net


def _pgm_io_vm(net, stiff: bool = False):
    from power_grid_model import ComponentType, PowerGridModel
    from power_grid_model_io.converters import PandaPowerConverter

    logging.getLogger("power_grid_model_io").setLevel(logging.ERROR)
    data, _ = PandaPowerConverter(system_frequency=50.0).load_input_data(net)
    if stiff:
        data[ComponentType.source]["sk"] = 1e15
        data[ComponentType.source]["rx_ratio"] = 0.1
    node = PowerGridModel(data).calculate_power_flow(
        symmetric=False, error_tolerance=1e-10)[ComponentType.node]
    # The converter numbers PGM ids from the bus indices (0 ... n-1 here).
    return {int(b): (node["u_pu"][k], np.degrees(node["u_angle"][k]))
            for k, b in enumerate(net.bus.index)}


def _case_vm(case):
    vm, va = solve_pgm(case)
    node_of_bus = case["meta"]["pandapower"]["node_of_bus"]
    position = {n["id"]: i for i, n in enumerate(case["nodes"])}
    return {int(b): (vm[position[node]], va[position[node]]) for b, node in node_of_bus.items()}


@pytest.mark.parametrize("short_circuit", [True, False])
def test_small_feeder_against_pgm_io(short_circuit):
    net = asym_net(short_circuit)
    case = from_pandapower(net)
    assert case["phase_model"] == "unbalanced"
    reference = _pgm_io_vm(net, stiff=not short_circuit)
    got = _case_vm(case)
    dv = max(np.abs(got[b][0] - reference[b][0]).max() for b in reference)
    da = max(np.abs((got[b][1] - reference[b][1] + 180) % 360 - 180).max() for b in reference)
    assert dv < TOL_PU and da < 1e-6
    assert len(case["nodes"]) == len(net.bus) + (1 if short_circuit else 0)


def test_ieee_european_lv_from_pandapower_against_pgm_io():
    """pandapower's own copy of the feeder (its phase b/c reactive powers are wrong, which does
    not matter here: both sides read the same net)."""
    import pandapower.networks as pn

    net = pn.ieee_european_lv_asymmetric("on_peak_566")
    case = from_pandapower(net)
    reference = _pgm_io_vm(net)
    got = _case_vm(case)
    assert max(np.abs(got[b][0] - reference[b][0]).max() for b in reference) < TOL_PU
    assert case["transformers"][0]["vector_group"] == "Dyn"
    assert case["transformers"][0]["shift_deg"] == 30.0


def test_records_of_the_small_feeder():
    net = asym_net()
    case = from_pandapower(net)
    by_table = {}
    for h in case["households"]:
        meta = h["meta"]["pandapower"]
        by_table.setdefault((meta["table"], meta["index"]), []).append(h)
    (single,) = by_table[("asymmetric_load", 0)]
    assert (single["phase"], single["p_load_kw"], single["q_load_kvar"]) == ("a", 4.0, 1.0)
    (balanced,) = by_table[("asymmetric_load", 2)]
    assert balanced["phase"] == "abc"
    assert balanced["p_load_kw"] == pytest.approx(9.0) and balanced["q_load_kvar"] == pytest.approx(3.0)
    mixed = by_table[("asymmetric_load", 3)]  # scaling 0.8: a 4.8 + j0.8, b 1.6 + j0.4
    assert [(h["phase"], h["p_load_kw"], h["q_load_kvar"]) for h in mixed] == \
        [("a", pytest.approx(4.8), pytest.approx(0.8)), ("b", pytest.approx(1.6), pytest.approx(0.4))]
    (three_phase_load,) = by_table[("load", 0)]
    assert "phase" not in three_phase_load  # "abc" by default
    assert three_phase_load["pv"] == {"p_fore_kw": 4.0, "q_sched_kvar": 0.0, "s_kva": 5.0,
                                      "phase": "c"}
    line = case["lines"][0]
    assert line["r0_ohm"] == pytest.approx(0.824 * 0.1) and line["x0_ohm"] == pytest.approx(0.032)
    assert line["b0_us"] == pytest.approx(2 * math.pi * 50 * 150 * 0.1 * 1e-3)
    source = case["lines"][-1]
    assert source["meta"]["source_impedance"] is True
    z1 = 20.0 ** 2 / 100.0
    assert source["x_ohm"] == pytest.approx(z1 / math.sqrt(1.01))
    assert source["r_ohm"] == pytest.approx(0.1 * z1 / math.sqrt(1.01))
    assert case["slack"]["node"] == source["from_node"] != 0


def test_phase_parts_rules():
    assert phase_parts([1, 1, 1], [0.2, 0.2, 0.2]) == [("abc", 3.0, pytest.approx(0.6))]
    assert phase_parts([0, 2, 0], [0, 0.5, 0]) == [("b", 2.0, 0.5)]
    assert phase_parts([2, 1, 0], [0, 0, 0.1]) == [("a", 2.0, 0.0), ("b", 1.0, 0.0),
                                                   ("c", 0.0, 0.1)]
    assert phase_parts([0, 0, 0], [0, 0, 0]) == [("abc", 0.0, 0.0)]


def test_balanced_option_sums_the_phases():
    import dercoord

    net = asym_net()
    case = from_pandapower(net, phase_model="balanced")
    assert "phase_model" not in case
    assert all("phase" not in h and "phase" not in h.get("pv", {}) for h in case["households"])
    assert all("r0_ohm" not in l for l in case["lines"])
    total_p = sum(h["p_load_kw"] for h in case["households"])
    expected = 1e3 * (net.load.p_mw.sum() + (net.asymmetric_load[["p_a_mw", "p_b_mw", "p_c_mw"]]
                                             .sum(axis=1) * net.asymmetric_load.scaling).sum())
    assert total_p == pytest.approx(expected, rel=1e-12)
    dercoord.Case.from_dict(case)  # a version-1 balanced case as before


def test_source_impedance_option():
    case = from_pandapower(asym_net(), source_impedance=False)
    assert case["slack"]["node"] == 0
    assert not any(l.get("meta", {}).get("source_impedance") for l in case["lines"])


def test_refusals_name_the_element():
    net = asym_net()
    net.asymmetric_load.loc[1, "type"] = "delta"
    with pytest.raises(InputError, match="asymmetric_load 1: type 'delta'"):
        from_pandapower(net)
    net = asym_net()
    net.trafo.loc[0, "vector_group"] = "Yzn"
    with pytest.raises(InputError, match="trafo 0: vector_group 'Yzn'"):
        from_pandapower(net)
    net = asym_net()
    net.trafo.loc[0, "vector_group"] = "Dyn11"
    with pytest.raises(InputError, match="trafo 0: vector_group 'Dyn11' says clock 11 but "
                                         "shift_degree is 150.0"):
        from_pandapower(net)
    net.trafo.loc[0, "vector_group"] = "Dyn5"
    assert from_pandapower(net)["transformers"][0]["vector_group"] == "Dyn"
    net = asym_net()
    net.trafo.loc[0, "shift_degree"] = 0.0
    with pytest.raises(InputError, match="trafo 0: shift_degree 0.0 does not fit vector group Dyn"):
        from_pandapower(net)
    net = asym_net()
    net.line.loc[2, "x0_ohm_per_km"] = math.nan
    with pytest.raises(InputError, match="line 2: x0_ohm_per_km is missing"):
        from_pandapower(net)
    with pytest.raises(InputError, match="phase_model must be"):
        from_pandapower(asym_net(), phase_model="3ph")
    net = asym_net()
    net.asymmetric_sgen.loc[0, "p_c_mw"] = -0.001
    with pytest.raises(InputError, match="asymmetric_sgen 0"):
        from_pandapower(net)
