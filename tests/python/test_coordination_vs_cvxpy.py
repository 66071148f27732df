"""run_step (Ipopt, exact derivatives) against an independent CVXPY + Clarabel model of the
same SOCP, and the re-checked set-points against pandapower's runpp.

Tolerances: objectives agree to 1e-6 relative (the issue's requirement), with Ipopt at its
default tol 1e-10 and Clarabel at gap / feasibility tolerances 1e-12 (at its defaults Clarabel's
objective is up to ~5e-6 relative off on the summer case). Measured worst: 2.3e-7 (winter).
Node injections to 1e-3 kW / kvar where the relaxation is exact (with an inexact relaxation the
optimum is not unique in the flows).
"""
from __future__ import annotations

import json

import numpy as np
import pytest

cp = pytest.importorskip("cvxpy")
pytest.importorskip("clarabel")

from dercoord import _core  # noqa: E402

import coordination_cases as cases  # noqa: E402
from reference_socp import ReferenceSocp  # noqa: E402

if not hasattr(_core, "run_step"):
    pytest.skip("dercoord._core built without step bindings", allow_module_level=True)

OBJ_RTOL = 1e-6
INJECTION_ATOL_KW = 1e-3
# In the SimBench snapshot most heat pumps share c_hp_dn = c_min = 10 EUR/MWh: which of them
# regulates is decided by loss differences alone, a nearly flat optimum (measured: 2.4 W).
INJECTION_ATOL_FLAT_KW = 5e-3
SIMBENCH = "1-LV-rural3--2-sw"


def run(case: dict, **options) -> dict:
    return _core.run_step(_core.CaseHandle.from_json(json.dumps(case)), **options)


def node_injections(case: dict, households: dict) -> dict[int, np.ndarray]:
    """Net injection (kW, kvar) per node of the devices at the given set-points."""
    out: dict[int, np.ndarray] = {}
    for h in case["households"]:
        sp = households[h["id"]]
        p = sp.get("p_pv_kw", 0.0) - sp.get("p_ev_kw", 0.0) - sp.get("p_hp_kw", 0.0)
        q = sp.get("q_pv_kvar", 0.0) + sp.get("q_ev_kvar", 0.0)
        out.setdefault(h["node"], np.zeros(2))
        out[h["node"]] += (p, q)
    return out


def compare_with_reference(case: dict, *, compare_setpoints: bool,
                           atol_kw: float = INJECTION_ATOL_KW) -> tuple[dict, dict]:
    ours = run(case, max_recheck_rounds=0)
    ref = ReferenceSocp(case).solve(case)
    assert ref["status"] in ("optimal", "optimal_inaccurate")
    assert ours["status"] == "solved"
    o_ours, o_ref = ours["objective_eur_per_h"]["total"], ref["objective_eur_per_h"]
    assert abs(o_ours - o_ref) <= OBJ_RTOL * abs(o_ref)
    if compare_setpoints:
        mine, theirs = node_injections(case, ours["households"]), node_injections(case, ref["households"])
        worst = max(np.abs(mine[n] - theirs[n]).max() for n in mine)
        assert worst <= atol_kw
    return ours, ref


def assert_no_violation_in_pandapower(case: dict, households: dict) -> None:
    import pandapower as pp
    net = cases.apply_setpoints_to_pandapower(SIMBENCH, case, households)
    pp.runpp(net, tolerance_mva=1e-10)
    lim = {"v_min_pu": 0.9, "v_max_pu": 1.1, "loading_max_percent": 100.0, **case.get("limits", {})}
    lv = net.bus.index[net.bus.vn_kv < 1.0]
    vm = net.res_bus.vm_pu.loc[lv]
    assert vm.min() >= lim["v_min_pu"] - 1e-5
    assert vm.max() <= lim["v_max_pu"] + 1e-5
    assert net.res_line.loading_percent.max() <= lim["loading_max_percent"] + 1e-3
    assert net.res_trafo.loading_percent.max() <= lim["loading_max_percent"] + 1e-3


@pytest.mark.parametrize("make_case", [cases.winter_evening], ids=["winter_evening"])
def test_winter_overload_matches_reference_and_rechecks_clean(make_case):
    case = make_case()
    ours, _ = compare_with_reference(case, compare_setpoints=True, atol_kw=INJECTION_ATOL_FLAT_KW)
    assert ours["before"]["violations"], "the snapshot must be stressed"
    final = run(case)
    assert final["after"]["violations"] == []
    assert final["unmet_limits"] == []
    assert_no_violation_in_pandapower(case, final["households"])


def test_summer_pv_over_voltage_matches_reference_and_rechecks_clean():
    case = cases.summer_noon()
    ours, _ = compare_with_reference(case, compare_setpoints=False)
    assert ours["before"]["violations"]
    final = run(case)
    assert final["after"]["violations"] == []
    assert_no_violation_in_pandapower(case, final["households"])


def test_reactive_power_alone_matches_reference():
    case = cases.reactive_only()
    ours, _ = compare_with_reference(case, compare_setpoints=True)
    for sp in ours["households"].values():
        assert sp["p_ev_dn_kw"] == pytest.approx(0.0, abs=1e-5)
    assert ours["after"]["violations"] == []


def test_infeasible_case_reports_exactly_the_unmet_limit():
    case = cases.infeasible_base_load()
    ours, ref = compare_with_reference(case, compare_setpoints=True)
    unmet = [(u["kind"], u["element"], u["id"]) for u in ours["unmet_limits"]]
    assert unmet == [("overloading", "line", 10)]
    # The reference needs a slack on the same limit, and only there.
    assert ref["s_l"][("line", 10)] > 1e-6
    assert sum(ref["s_lo"].values()) + sum(ref["s_hi"].values()) < 1e-9
    assert ours["unmet_limits"][0]["socp_value"] == pytest.approx(
        ref["loading_percent"][("line", 10)], abs=1e-3)


def test_no_violation_changes_nothing_and_solves_nothing():
    case = cases.quiet()
    r = run(case)
    assert r["before"]["violations"] == []
    assert r["coordinated"] is False
    assert r["status"] == "not_run"
    assert r["iterations"] == 0 and r["rounds"] == []
    for h in case["households"]:
        sp = r["households"][h["id"]]
        assert sp["p_ev_kw"] == h["ev"]["p_sched_kw"]
        assert sp["p_pv_kw"] == h["pv"]["p_fore_kw"]
        assert sp["p_hp_kw"] == h["hp"]["p_set_kw"]


@pytest.mark.parametrize("code", ["1-LV-rural2--2-sw", "1-LV-semiurb4--2-sw"])
def test_ldl_linear_solver_reaches_the_reference_optimum(code):
    """The opt-in LDL' solver behind Ipopt's MA27 hook against the CVXPY reference: same
    optimum to 1e-6 relative and a clean re-check. (Not the default: on rural3 it takes 3x the
    iterations, docs/coordination.md.)"""
    case = cases.winter_evening(code)
    ours = run(case, max_recheck_rounds=0, linear_solver="ldl")
    assert ours["status"] == "solved"
    assert all(r["linear_solver"] == "ldl" for r in ours["rounds"])  # no MUMPS fallback
    ref = ReferenceSocp(case).solve(case)
    o_ours, o_ref = ours["objective_eur_per_h"]["total"], ref["objective_eur_per_h"]
    assert abs(o_ours - o_ref) <= OBJ_RTOL * abs(o_ref)
    assert ours["after"]["violations"] == []


def test_ieee_feeder_solves_to_the_reference_optimum():
    """The 907-node IEEE European LV feeder: once Ipopt raised MA27's pivot threshold late on the
    barrier path, the LDL' reported the matrix singular and Ipopt stopped at an "acceptable"
    point 3.4e-6 relative above the optimum. Now fully solved by the LDL', within 1e-6."""
    ours, _ = compare_with_reference(cases.ieee_winter_evening(), compare_setpoints=False)
    assert [r["linear_solver"] for r in ours["rounds"]] == ["ldl"]


@pytest.mark.parametrize("mehrotra", [True, False], ids=["mehrotra", "line_search"])
@pytest.mark.parametrize("code", ["1-LV-rural2--0-sw", "1-LV-semiurb5--2-sw", "1-LV-urban6--2-sw"])
def test_ldl_and_mumps_take_the_same_path(code, mehrotra):
    """The default LDL' solver against MUMPS on winter snapshots of other SimBench grids: same
    objective to 1e-9 relative; with the line search the same iterations (measured on all 15
    coordinated SimBench LV winter / summer snapshots: identical iteration counts, objectives
    within 5.3e-14), with Mehrotra (whose LDL' pivot threshold is Ipopt's 1e-8, not 1e-12)
    within one (measured: 29 against 28 on rural2-0, equal on five other grids)."""
    case = dict(cases.winter_evening(code), coordination={"mehrotra": mehrotra})
    handle = _core.CaseHandle.from_json(json.dumps(case))
    ldl = _core.run_step(handle, linear_solver="ldl")
    mumps = _core.run_step(handle, linear_solver="mumps")
    assert ldl["status"] == mumps["status"] == "solved"
    assert [r["linear_solver"] for r in ldl["rounds"]] == ["ldl"] * len(ldl["rounds"])
    assert abs(ldl["iterations"] - mumps["iterations"]) <= (1 if mehrotra else 0)
    o_ldl, o_mumps = ldl["objective_eur_per_h"]["total"], mumps["objective_eur_per_h"]["total"]
    assert abs(o_ldl - o_mumps) <= 1e-9 * abs(o_mumps)
    assert ldl["after"]["violations"] == []


def stressed_chain_feeder(pv_kw: float = 8.0, v_max_pu: float = 1.05) -> dict:
    """Chain reduction's stress feeder: a 0.4 kV trunk of 40 injection-free sections with a
    branch point (a household) at node 20 and a side chain of 20 sections, three PV systems
    at the trunk's far end (reverse flow) and two 11 kW EVs with heat pumps at the side chain's
    end (under-voltage); one inner trunk section has a lower rating."""
    nodes = [{"id": i, "vn_kv": 0.4} for i in range(61)]
    lines = [{"id": 1000 + i, "from_node": i, "to_node": i + 1, "r_ohm": 0.009, "x_ohm": 0.004,
              "i_max_a": 120.0 if i == 9 else 200.0} for i in range(40)]
    lines.append({"id": 1040, "from_node": 20, "to_node": 41, "r_ohm": 0.009, "x_ohm": 0.004,
                  "i_max_a": 200.0})
    lines += [{"id": 1000 + i, "from_node": i, "to_node": i + 1, "r_ohm": 0.009, "x_ohm": 0.004,
               "i_max_a": 200.0} for i in range(41, 60)]
    households = [{"id": 1, "node": 20, "p_load_kw": 1.5, "q_load_kvar": 0.3,
                   "ev": {"s_kva": 3.68, "p_sched_kw": 3.68, "soc": 0.3, "pf_min": 0.9}}]
    households += [{"id": 10 + k, "node": 40, "p_load_kw": 0.3, "q_load_kvar": 0.05,
                    "pv": {"s_kva": pv_kw + 1.0, "p_fore_kw": pv_kw, "pf_min": 0.9}} for k in range(3)]
    households += [{"id": 20 + k, "node": 60, "p_load_kw": 1.0, "q_load_kvar": 0.2,
                    "ev": {"s_kva": 11.0, "p_sched_kw": 11.0, "soc": 0.2 + 0.3 * k, "pf_min": 0.9},
                    "hp": {"p_set_kw": 2.0, "p_max_kw": 4.0, "temp_dev_degc": 0.5, "pf": 0.95}}
                   for k in range(2)]
    return {"format": "dercoord-case", "version": 1, "name": "stressed chain",
            "nodes": nodes, "slack": {"node": 0, "vm_pu": 1.0}, "lines": lines,
            "households": households,
            "limits": {"v_min_pu": 0.96, "v_max_pu": v_max_pu, "loading_max_percent": 100.0}}


def assert_same_optimum(full: dict, reduced: dict) -> None:
    assert full["status"] == reduced["status"] == "solved"
    o_full, o_red = full["objective_eur_per_h"]["total"], reduced["objective_eur_per_h"]["total"]
    assert abs(o_red - o_full) <= OBJ_RTOL * abs(o_full)
    for hid, sp in full["households"].items():
        for key, value in sp.items():
            assert abs(reduced["households"][hid][key] - value) <= 1e-4, (hid, key)
    # The re-check runs on the full network: its state is reported for every node.
    assert reduced["after"]["violations"] == full["after"]["violations"]
    assert reduced["socp"]["vm_pu"].keys() == full["socp"]["vm_pu"].keys()


@pytest.mark.parametrize("make_case", [cases.ieee_winter_evening, stressed_chain_feeder],
                         ids=["ieee_eu_lv", "stressed_chain"])
def test_chain_reduction_reaches_the_unreduced_optimum(make_case):
    """The chain-reduced model (default) and the full one: same objective to 1e-6 relative,
    same set-points to 1e-4 kW, and both at the CVXPY reference's optimum."""
    case = make_case()
    # A boolean option goes in the case's coordination object (keyword options are numbers or
    # strings).
    reduced = run(dict(case, coordination={"reduce_chains": True}))
    full = run(dict(case, coordination={"reduce_chains": False}))
    assert_same_optimum(full, reduced)
    # Not a trivial step: something is curtailed.
    assert full["objective_eur_per_h"]["ev"] + full["objective_eur_per_h"]["pv"] > 1e-3
    ours, _ = compare_with_reference(case, compare_setpoints=True, atol_kw=INJECTION_ATOL_KW)
    # Inner nodes' voltages interpolated along the chains: the full model's own, to 1e-4 pu.
    for node, vm in full["socp"]["vm_pu"].items():
        assert abs(reduced["socp"]["vm_pu"][node] - vm) <= 1e-4, node


def test_chain_reduction_after_an_inexact_first_round():
    """PV over-voltage at the far end of a chain: the first round's relaxation is inexact (the
    classic fictitious losses), and there the reduced model's relaxation is another one than the
    full model's (one current per chain leaves fewer sections to put fictitious losses on: its
    first-round objective is higher). The re-check rounds (loss-weight rule, then tightening)
    end both at the same optimum, which is what a step returns."""
    case = stressed_chain_feeder(pv_kw=16.0, v_max_pu=1.03)
    reduced = run(dict(case, coordination={"reduce_chains": True}))
    full = run(dict(case, coordination={"reduce_chains": False}))
    assert full["rounds"][0]["relaxation_gap_max_pu"] > 1e-3  # the case is what it says
    assert len(full["rounds"]) > 1 and len(reduced["rounds"]) > 1
    assert_same_optimum(full, reduced)
    assert reduced["after"]["violations"] == []


@pytest.mark.parametrize("make_case", [cases.ieee_winter_evening, stressed_chain_feeder],
                         ids=["ieee_eu_lv", "stressed_chain"])
def test_both_cone_forms_reach_the_same_optimum(make_case):
    """The convex cone row and the product row (default) describe the same set for v > 0:
    same objective to 1e-6 relative, same set-points to 1e-4 kW."""
    assert _core.defaults()["coordination"]["cone_form"] == "product"
    case = make_case()
    convex = run(dict(case, coordination={"cone_form": "convex"}))
    product = run(dict(case, coordination={"cone_form": "product"}))
    assert_same_optimum(product, convex)


def test_an_unknown_cone_form_is_named():
    case = dict(cases.ieee_winter_evening(), coordination={"cone_form": "socp"})
    with pytest.raises(_core.InputError, match=r'coordination\.cone_form: must be one of "product", '
                                         r'"convex", got "socp"'):
        run(case)
