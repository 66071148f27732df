"""The pandapower importer: ids, bus fusing, households, taps, and every refusal.

Each refusal must raise ``dercoord.errors.InputError`` naming the pandapower table and index.
"""
from __future__ import annotations

import numpy as np
import pandapower as pp
import pytest

import dercoord
from dercoord.errors import InputError
from dercoord.importers.pandapower import from_pandapower

from conftest import assert_matches_pandapower, run_pandapower


def small_feeder():
    """MV bus 100 -- trafo 7 -- LV bus 10 -- line 20 -- bus 11 -- line 21 -- bus 12.

    Sparse, non-zero-based indices on purpose; loads 5 (bus 11) and 9 (bus 12), a PV at 12.
    """
    net = pp.create_empty_network(f_hz=50.0)
    pp.create_bus(net, vn_kv=20.0, index=100, name="MV")
    for index in (10, 11, 12):
        pp.create_bus(net, vn_kv=0.4, index=index, name=f"LV {index}")
    pp.create_ext_grid(net, bus=100, vm_pu=1.02, va_degree=0.0)
    pp.create_transformer(net, hv_bus=100, lv_bus=10, std_type="0.4 MVA 20/0.4 kV", index=7)
    pp.create_line(net, 10, 11, length_km=0.2, std_type="NAYY 4x150 SE", index=20)
    pp.create_line(net, 11, 12, length_km=0.15, std_type="NAYY 4x150 SE", index=21)
    pp.create_load(net, bus=11, p_mw=0.03, q_mvar=0.01, index=5)
    pp.create_load(net, bus=12, p_mw=0.02, q_mvar=0.005, index=9)
    pp.create_sgen(net, bus=12, p_mw=0.01, q_mvar=0.0, sn_mva=0.012, index=3)
    return net


def assert_refused(net, *fragments: str) -> None:
    with pytest.raises(InputError) as error:
        from_pandapower(net)
    for fragment in fragments:
        assert fragment in str(error.value), str(error.value)


def test_ids_are_the_pandapower_indices():
    case = from_pandapower(small_feeder())
    assert [n["id"] for n in case["nodes"]] == [10, 11, 12, 100]
    assert [l["id"] for l in case["lines"]] == [20, 21]
    assert [t["id"] for t in case["transformers"]] == [7]
    assert case["slack"] == {"node": 100, "vm_pu": 1.02, "va_deg": 0.0}
    households = {h["id"]: h for h in case["households"]}
    assert set(households) == {5, 9}
    assert households[9]["pv"]["p_fore_kw"] == pytest.approx(10.0)
    assert households[9]["meta"]["pandapower"] == {"table": "load", "index": 9,
                                                   "pv": {"table": "sgen", "index": 3}}


def test_result_frames_are_indexed_by_pandapower_ids_and_match():
    net = small_feeder()
    run_pandapower(net)
    case = from_pandapower(net)
    result = dercoord.power_flow(case)
    assert list(result.res_line.index) == [20, 21]
    assert list(result.res_trafo.index) == [7]
    assert_matches_pandapower(result, net, case, label="small_feeder")


def test_line_parameters_follow_pandapower():
    net = small_feeder()
    net.line.loc[21, ["parallel", "df", "g_us_per_km"]] = [2, 0.8, 1.5]
    line = from_pandapower(net)["lines"][1]
    row = net.line.loc[21]
    assert line["r_ohm"] == pytest.approx(row.r_ohm_per_km * row.length_km / 2)
    assert line["x_ohm"] == pytest.approx(row.x_ohm_per_km * row.length_km / 2)
    assert line["b_us"] == pytest.approx(2 * np.pi * 50 * row.c_nf_per_km * row.length_km * 2e-3)
    assert line["g_us"] == pytest.approx(1.5 * row.length_km * 2)
    assert line["i_max_a"] == pytest.approx(row.max_i_ka * 1000 * 0.8 * 2)
    run_pandapower(net)
    case = from_pandapower(net)
    assert_matches_pandapower(dercoord.power_flow(case), net, case, label="parallel_line")


def test_closed_bus_bus_switch_fuses_buses_into_the_lowest_index():
    net = small_feeder()
    pp.create_bus(net, vn_kv=0.4, index=4, name="fused into 4")
    pp.create_switch(net, bus=12, element=4, et="b", closed=True)
    pp.create_load(net, bus=4, p_mw=0.004, index=30)
    case = from_pandapower(net)
    node_of_bus = case["meta"]["pandapower"]["node_of_bus"]
    assert node_of_bus["12"] == 4 and node_of_bus["4"] == 4
    assert [n["id"] for n in case["nodes"]] == [4, 10, 11, 100]
    assert {h["id"]: h["node"] for h in case["households"]}[9] == 4
    run_pandapower(net)
    assert_matches_pandapower(dercoord.power_flow(case), net, case, label="fused")


def test_open_line_switch_takes_the_line_out():
    net = small_feeder()
    pp.create_bus(net, vn_kv=0.4, index=13)
    pp.create_line(net, 12, 13, length_km=0.1, std_type="NAYY 4x150 SE", index=22)
    pp.create_line(net, 11, 13, length_km=0.1, std_type="NAYY 4x150 SE", index=23)
    pp.create_switch(net, bus=13, element=23, et="l", closed=False)
    case = from_pandapower(net)
    assert [l["id"] for l in case["lines"]] == [20, 21, 22]
    assert case["meta"]["pandapower"]["skipped"]["line"] == [{"index": 23,
                                                              "reason": "open switch"}]


def test_sgens_without_a_free_load_get_new_households_after_the_largest_load_index():
    net = small_feeder()
    pp.create_sgen(net, bus=12, p_mw=0.004, index=8)   # bus 12's only load already has a PV
    pp.create_sgen(net, bus=10, p_mw=0.002, index=1)   # no load at bus 10
    case = from_pandapower(net)  # sgens in table order: 3 (to load 9), 8, 1
    created = [h for h in case["households"] if h["id"] > 9]
    assert [(h["id"], h["node"], h["p_load_kw"]) for h in created] == [(10, 12, 0.0),
                                                                      (11, 10, 0.0)]
    assert created[1]["meta"]["pandapower"]["pv"] == {"table": "sgen", "index": 1}
    assert "created" in created[0]["meta"]["pandapower"]


def test_storage_power_adds_to_the_base_load_at_its_bus():
    net = small_feeder()
    pp.create_storage(net, bus=11, p_mw=-0.003, max_e_mwh=0.01, q_mvar=0.001, index=0)
    pp.create_storage(net, bus=10, p_mw=0.002, max_e_mwh=0.01, index=1)
    households = {h["id"]: h for h in from_pandapower(net)["households"]}
    assert households[5]["p_load_kw"] == pytest.approx(30.0 - 3.0)
    assert households[5]["q_load_kvar"] == pytest.approx(10.0 + 1.0)
    assert households[5]["meta"]["pandapower"]["storage"] == [0]
    assert households[10]["node"] == 10 and households[10]["p_load_kw"] == pytest.approx(2.0)
    run_pandapower(net)
    case = from_pandapower(net)
    assert_matches_pandapower(dercoord.power_flow(case), net, case, label="storage")


def test_scaling_applies_to_loads_and_sgens():
    net = small_feeder()
    net.load.loc[5, "scaling"] = 0.5
    net.sgen.loc[3, "scaling"] = 2.0
    households = {h["id"]: h for h in from_pandapower(net)["households"]}
    assert households[5]["p_load_kw"] == pytest.approx(15.0)
    assert households[9]["pv"]["p_fore_kw"] == pytest.approx(20.0)
    assert households[9]["pv"]["s_kva"] >= 20.0


@pytest.mark.parametrize("tap_side, tap_pos", [("hv", -2), ("hv", 1), ("lv", 2), ("lv", -1)])
def test_ratio_tap_changer_matches_pandapower(tap_side, tap_pos):
    net = small_feeder()
    net.trafo.loc[7, ["tap_changer_type", "tap_side", "tap_pos", "tap_neutral",
                      "tap_step_percent", "tap_step_degree"]] = ["Ratio", tap_side, tap_pos, 0,
                                                                 2.5, 0.0]
    run_pandapower(net)
    case = from_pandapower(net)
    assert_matches_pandapower(dercoord.power_flow(case), net, case,
                              label=f"tap {tap_side} {tap_pos}")


def test_tap_without_changer_type_is_ignored_like_pandapower():
    net = small_feeder()
    net.trafo.loc[7, ["tap_changer_type", "tap_pos", "tap_step_percent"]] = [None, -1, 2.5]
    run_pandapower(net)
    case = from_pandapower(net)
    assert case["transformers"][0]["tap_ratio"] == 1.0
    assert case["meta"]["pandapower"]["trafo_taps_ignored"] == [7]
    assert_matches_pandapower(dercoord.power_flow(case), net, case, label="tap ignored")


# ----------------------------------------------------------------------------- refusals


def test_refuses_gen():
    net = small_feeder()
    pp.create_gen(net, bus=12, p_mw=0.01, index=4)
    assert_refused(net, "gen 4")


def test_refuses_trafo3w():
    net = small_feeder()
    pp.create_bus(net, vn_kv=10.0, index=200)
    pp.create_bus(net, vn_kv=0.4, index=201)
    pp.create_transformer3w(net, 100, 200, 201, std_type="63/25/38 MVA 110/20/10 kV", index=2)
    assert_refused(net, "trafo3w 2")


def test_refuses_impedance():
    net = small_feeder()
    pp.create_impedance(net, 11, 12, rft_pu=0.01, xft_pu=0.01, sn_mva=1.0, index=6)
    assert_refused(net, "impedance 6")


def test_refuses_ward_and_xward():
    net = small_feeder()
    pp.create_ward(net, bus=12, ps_mw=0.0, qs_mvar=0.0, pz_mw=0.001, qz_mvar=0.0, index=3)
    assert_refused(net, "ward 3")
    net = small_feeder()
    pp.create_xward(net, bus=12, ps_mw=0.0, qs_mvar=0.0, pz_mw=0.001, qz_mvar=0.0,
                    r_ohm=0.1, x_ohm=0.1, vm_pu=1.0, index=4)
    assert_refused(net, "xward 4")


def test_refuses_dcline():
    net = small_feeder()
    pp.create_dcline(net, 11, 12, p_mw=0.001, loss_percent=0, loss_mw=0, vm_from_pu=1.0,
                     vm_to_pu=1.0, index=1)
    assert_refused(net, "dcline 1")


def test_refuses_shunt():
    net = small_feeder()
    pp.create_shunt(net, bus=12, q_mvar=0.01, index=2)
    assert_refused(net, "shunt 2")


def test_asymmetric_load_and_sgen_make_the_case_unbalanced_in_service_only():
    """Asymmetric elements are imported per phase (test_import_pandapower_3ph.py); out of
    service they leave the case balanced."""
    net = small_feeder()
    pp.create_asymmetric_load(net, bus=12, p_a_mw=0.001, index=5)
    assert from_pandapower(net)["phase_model"] == "unbalanced"
    net.asymmetric_load.loc[5, "in_service"] = False
    assert "phase_model" not in from_pandapower(net)
    pp.create_asymmetric_sgen(net, bus=12, p_a_mw=0.001, index=6)
    assert from_pandapower(net)["phase_model"] == "unbalanced"


@pytest.mark.parametrize("column", ["const_z_p_percent", "const_i_q_percent"])
def test_refuses_voltage_dependent_load(column):
    net = small_feeder()
    net.load[column] = 0.0
    net.load.loc[9, column] = 20.0
    assert_refused(net, "load 9", column)


def test_refuses_more_than_one_or_no_ext_grid():
    net = small_feeder()
    pp.create_ext_grid(net, bus=12, index=3)
    assert_refused(net, "ext_grid", "found 2: 0, 3")
    net.ext_grid["in_service"] = False
    assert_refused(net, "ext_grid", "found 0")


def test_refuses_meshed_grid_naming_the_line_that_closes_the_loop():
    net = small_feeder()
    pp.create_line(net, 10, 12, length_km=0.3, std_type="NAYY 4x150 SE", index=40)
    assert_refused(net, "line 40", "closes a loop")


def test_refuses_parallel_lines_as_a_loop():
    net = small_feeder()
    pp.create_line(net, 11, 12, length_km=0.15, std_type="NAYY 4x150 SE", index=41)
    assert_refused(net, "line 41", "closes a loop")


def test_refuses_an_open_line_switch_that_splits_the_grid_naming_the_bus():
    net = small_feeder()
    pp.create_switch(net, bus=12, element=21, et="l", closed=False)
    assert_refused(net, "bus 12", "not connected")


def test_refuses_an_island_behind_an_open_bus_bus_switch():
    net = small_feeder()
    pp.create_bus(net, vn_kv=0.4, index=50)
    pp.create_switch(net, bus=12, element=50, et="b", closed=False)
    assert_refused(net, "bus 50", "island")


def test_refuses_unsupported_tap_changer_and_trafo_df():
    net = small_feeder()
    net.trafo.loc[7, ["tap_changer_type", "tap_pos"]] = ["Ideal", 1]
    assert_refused(net, "trafo 7", "Ideal")
    net = small_feeder()
    net.trafo.loc[7, "df"] = 0.9
    assert_refused(net, "trafo 7", "df")


def test_refuses_switch_with_impedance():
    net = small_feeder()
    pp.create_bus(net, vn_kv=0.4, index=51)
    pp.create_switch(net, bus=12, element=51, et="b", closed=True, z_ohm=0.1, index=9)
    assert_refused(net, "switch 9", "z_ohm")


def test_refusals_are_dercoord_input_errors():
    assert issubclass(InputError, dercoord.Error)


def test_tables_of_a_non_converged_power_flow_raise():
    from dercoord.power_flow import PowerFlowNotConverged

    result = dercoord.power_flow(from_pandapower(small_feeder()), max_iter=1)
    assert not result.converged and result.status != "converged"
    assert len(result.vm_pu) == 4  # the raw arrays stay readable
    for table in ("res_bus", "res_line", "res_trafo"):
        with pytest.raises(PowerFlowNotConverged, match="did not converge"):
            getattr(result, table)
