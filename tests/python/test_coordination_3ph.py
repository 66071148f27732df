"""The real-time step on three-phase cases (``"phase_model": "unbalanced"``) against independent
references.

- The model's optimum (``max_recheck_rounds=0, linear_bias_correction=False``: round 0 of the
  model as the case states it) against the CVXPY + Clarabel implementation of the same model
  (``reference_lindist3flow.py``, from the case dict only): objectives to 1e-6 relative, set-points to 1e-3 kW / kvar where the optimum is unique. The summer case is
  not: its 153 PV systems are identical devices with equal costs (20 node-phases hold two of
  them, and any split between those two is optimal), and PV systems at different nodes that
  share the path from the slack to the binding over-voltage move that voltage alike, so which
  of them curtails is decided by the loss term alone, a nearly flat optimum. Measured: the two
  solvers split the curtailment differently by up to 0.016 kW per node and phase (0.029 kvar
  per household), while the totals per phase agree to 2e-4 kW / kvar. There the totals per
  phase are compared (PV curtailment, PV reactive power, EV power and reactive power, HP
  power), to the same 1e-3 kW.
- After the re-check rounds (default options) the after-state in the exact unbalanced power
  flow has no violation, ours and power-grid-model's (``pgm_reference.py``, built from the case
  dict with the step's set-points applied): voltages within the limits to 1e-6 pu, currents
  within the ratings to 1e-4 %, and our after-state voltages equal PGM's to 1e-6 pu. For this
  comparison the SimBench transformers' magnetising branch is zeroed in the case the step runs
  on: PGM's transformer model differs from the T model of dercoord (and pandapower) by ~3e-6
  pu in the LV voltages (test_power_flow_3ph.py), which would compare transformer models, not
  power flows.
- On the infeasible case the step reports exactly the limit the reference's soft slacks leave
  unmet: phase a of the line, and nothing on phases b and c.
- The balanced model, deciding on the same cases with the phases dropped, leaves phase
  violations in the exact unbalanced power flow (phase b over-voltage on the summer case, a
  phase's overloading on the winter case; the worst of them cross-checked with PGM) that the
  unbalanced step removes.

Tolerances are stated next to each check; none of them concerns time.
"""
from __future__ import annotations

import copy
import functools
import json
import math

import numpy as np
import pytest

cp = pytest.importorskip("cvxpy")
pytest.importorskip("clarabel")
pytest.importorskip("power_grid_model")

import dercoord  # noqa: E402

import coordination_cases as cc  # noqa: E402
from pgm_reference import build_pgm  # noqa: E402
from reference_lindist3flow import (ReferenceLinDist3Flow, unmet_limits,  # noqa: E402
                                    with_setpoints_for_power_flow)

OBJ_RTOL = 1e-6
SETPOINT_ATOL_KW = 1e-3
VM_ATOL_PU = 1e-6
LOADING_ATOL_PERCENT = 1e-4
#: the reference's soft slacks above this are unmet limits (its slacks are ~1e-10 otherwise)
REF_UNMET_TOL = 1e-7
PHASES = ("a", "b", "c")
SETPOINT_KEYS = ("p_ev_kw", "q_ev_kvar", "p_pv_kw", "q_pv_kvar", "p_hp_kw")

#: The rural3 cases take most of this module's time (129 nodes, three phases).
slow = pytest.mark.slow

CASES = {
    "winter_one_phase": cc.winter_one_phase,
    "summer_one_phase_pv": cc.summer_one_phase_pv,
    "reactive_only_3ph": cc.reactive_only_3ph,
    "infeasible_one_phase": cc.infeasible_one_phase,
}
#: the cases on the SimBench grid (the others are two-bus cases)
RURAL3 = {"winter_one_phase", "summer_one_phase_pv"}
FEASIBLE = ["winter_one_phase", "summer_one_phase_pv", "reactive_only_3ph"]


def _param(name: str):
    return pytest.param(name, id=name, marks=[slow] if name in RURAL3 else [])


@functools.lru_cache(maxsize=None)
def _case_json(name: str, no_magnetising: bool) -> str:
    case = CASES[name]()
    if no_magnetising:
        for t in case.get("transformers", []):
            t["pfe_kw"] = 0.0
            t["i0_percent"] = 0.0
    return json.dumps(case)


def make_case(name: str, no_magnetising: bool = False) -> dict:
    return json.loads(_case_json(name, no_magnetising))


@functools.lru_cache(maxsize=None)
def _step(name: str, no_magnetising: bool, options: tuple) -> dict:
    return dercoord.run_step(make_case(name, no_magnetising), **dict(options))


def step(name: str, no_magnetising: bool = False, **options) -> dict:
    """run_step on the named case, cached for the module (the tests only read the result).
    The rural3 cases run with MUMPS, so that the reference checks Ipopt's MUMPS here and
    dercoord's LDL' on the other cases (the LDL' solves rural3 in 120-200 ms, MUMPS in ~0.6 s,
    with the same iterations and optimum: docs/coordination.md, "Three-phase model")."""
    if name in RURAL3:
        options = {"linear_solver": "mumps", **options}
    return _step(name, no_magnetising, tuple(sorted(options.items())))


@functools.lru_cache(maxsize=None)
def reference(name: str) -> dict:
    res = ReferenceLinDist3Flow(make_case(name)).solve()
    assert res["status"] == "optimal", res["status"]
    return res


def limits(case: dict) -> dict:
    return {"v_min_pu": 0.9, "v_max_pu": 1.1, "loading_max_percent": 100.0,
            **case.get("limits", {})}


def limit_key(entry: dict) -> tuple:
    return entry["kind"], entry["element"], entry["id"], entry["phase"]


# ---------------------------------------------------------------- PGM, the independent power flow
def pgm_state(case: dict, households: dict) -> dict:
    """power-grid-model's asymmetric power flow of `case` at the set-points `households`: vm
    (nodes, 3, pu, case node order), the VUF |V2| / |V1| per node (%) and the loading (%) per
    phase of every line (by id; the larger end current over i_max_a) and transformer (by id;
    the larger of the HV current over the rated HV current and the LV current over the rated
    LV current)."""
    from power_grid_model import ComponentType, PowerGridModel

    at = with_setpoints_for_power_flow(case, households)
    data, line_ids, trafo_ids = build_pgm(at)
    model = PowerGridModel(data, system_frequency=float(at.get("f_hz", 50.0)))
    out = model.calculate_power_flow(symmetric=False, error_tolerance=1e-12, max_iterations=100)
    vm = np.asarray(out[ComponentType.node]["u_pu"])
    v = vm * np.exp(1j * np.asarray(out[ComponentType.node]["u_angle"]))
    a = np.exp(2j * np.pi / 3)
    v1 = (v[:, 0] + a * v[:, 1] + a * a * v[:, 2]) / 3
    v2 = (v[:, 0] + a * a * v[:, 1] + a * v[:, 2]) / 3
    loading = {}
    lines = {row["id"]: k for k, row in enumerate(out[ComponentType.line])}
    for ln in at.get("lines", []):
        k = lines[line_ids[ln["id"]]]
        i = np.maximum(out[ComponentType.line]["i_from"][k], out[ComponentType.line]["i_to"][k])
        loading[("line", ln["id"])] = 100 * i / ln["i_max_a"]
    trafos = ({row["id"]: k for k, row in enumerate(out[ComponentType.transformer])}
              if ComponentType.transformer in out else {})
    for t in at.get("transformers", []):
        k = trafos[trafo_ids[t["id"]]]
        res = out[ComponentType.transformer]
        i_hv = t["sn_kva"] * 1e3 / (math.sqrt(3) * t["vn_hv_kv"] * 1e3 * t.get("tap_ratio", 1.0))
        i_lv = t["sn_kva"] * 1e3 / (math.sqrt(3) * t["vn_lv_kv"] * 1e3)
        loading[("transformer", t["id"])] = 100 * np.maximum(res["i_from"][k] / i_hv,
                                                             res["i_to"][k] / i_lv)
    return {"vm_pu": vm, "loading_percent": loading, "vuf_percent": 100 * np.abs(v2) / np.abs(v1)}


def violations_beyond(case: dict, vm: np.ndarray, loading: dict) -> list[tuple]:
    """(kind, element, id, phase, value) of every limit exceeded by more than the tolerances;
    the slack node has no voltage limit."""
    lim = limits(case)
    slack = case["slack"]["node"]
    out = []
    for j, node in enumerate(case["nodes"]):
        if node["id"] == slack:
            continue
        for p in range(3):
            if vm[j, p] < lim["v_min_pu"] - VM_ATOL_PU:
                out.append(("under_voltage", "node", node["id"], PHASES[p], vm[j, p]))
            if vm[j, p] > lim["v_max_pu"] + VM_ATOL_PU:
                out.append(("over_voltage", "node", node["id"], PHASES[p], vm[j, p]))
    for (element, bid), values in loading.items():
        for p in range(3):
            if values[p] > lim["loading_max_percent"] + LOADING_ATOL_PERCENT:
                out.append(("overloading", element, bid, PHASES[p], values[p]))
    return out


def ours_state(case: dict, households: dict) -> dict:
    """Our exact unbalanced power flow at the set-points, in pgm_state's form."""
    at = with_setpoints_for_power_flow(case, households)
    pf = dercoord.power_flow(at)
    assert pf.converged
    loading = {("line", ln["id"]): pf.line_loading_percent[k]
               for k, ln in enumerate(at.get("lines", []))}
    loading.update({("transformer", t["id"]): pf.trafo_loading_percent[k]
                    for k, t in enumerate(at.get("transformers", []))})
    return {"vm_pu": np.asarray(pf.vm_pu), "loading_percent": loading, "violations": pf.violations}


# ---------------------------------------------------------------- a. the model's optimum
def phase_totals(case: dict, households: dict) -> dict[str, np.ndarray]:
    """Per phase, summed over the nodes (see node_phase_sums)."""
    out = {p: np.zeros(5) for p in PHASES}
    for (_, p), values in node_phase_sums(case, households).items():
        out[p] += values
    return out


def node_phase_sums(case: dict, households: dict) -> dict[tuple, np.ndarray]:
    """Per (node, phase): curtailed PV power, PV reactive power, EV power, EV reactive power and
    HP power of the devices there (kW / kvar; a three-phase device a third on each phase)."""
    out: dict[tuple, np.ndarray] = {}
    for h in case["households"]:
        s = households[h["id"]]
        for kind, values in (
                ("pv", (h.get("pv", {}).get("p_fore_kw", 0.0) - s.get("p_pv_kw", 0.0),
                        s.get("q_pv_kvar", 0.0), 0, 0, 0)),
                ("ev", (0, 0, s.get("p_ev_kw", 0.0), s.get("q_ev_kvar", 0.0), 0)),
                ("hp", (0, 0, 0, 0, s.get("p_hp_kw", 0.0)))):
            if kind not in h:
                continue
            phase = h[kind].get("phase", h.get("phase", "abc"))
            share = [(p, 1 / 3) for p in PHASES] if phase == "abc" else [(phase, 1.0)]
            for p, w in share:
                key = (h["node"], p)
                out[key] = out.get(key, np.zeros(5)) + w * np.asarray(values, float)
    return out


@pytest.mark.parametrize("name", [_param(n) for n in CASES])
def test_model_optimum_matches_the_reference(name):
    """Objective to 1e-6 relative; set-points to 1e-3 kW / kvar, per household where unique,
    per phase on the summer case (see the module docstring). Round 0 without the bias
    correction (``linear_bias_correction=False``), which moves the bounds the schedules violate
    by the linear model's error before round 0: the reference solves the model as the case
    states it."""
    case = make_case(name)
    ours = step(name, max_recheck_rounds=0, linear_bias_correction=False)
    ref = reference(name)
    assert ours["phase_model"] == "unbalanced"
    assert ours["status"] == "solved"
    o_ours, o_ref = ours["objective_eur_per_h"]["total"], ref["objective_eur_per_h"]
    assert abs(o_ours - o_ref) <= OBJ_RTOL * abs(o_ref), (o_ours, o_ref)
    if name == "summer_one_phase_pv":
        mine = phase_totals(case, ours["households"])
        theirs = phase_totals(case, ref["households"])
        worst = max(np.abs(mine[k] - theirs[k]).max() for k in mine)
    else:
        worst = max(abs(ours["households"][h][key] - value)
                    for h, sets in ref["households"].items() for key, value in sets.items())
    assert worst <= SETPOINT_ATOL_KW, worst


def test_the_three_phase_model_solves_with_the_line_search():
    """`mehrotra` is the balanced model's option: the three-phase step solves with Ipopt's
    line search either way (Mehrotra took 171 iterations against 87 on rural2 winter;
    docs/coordination.md, "Barrier method"), so both settings give the same solve."""
    on = step("winter_one_phase", mehrotra=True)
    off = step("winter_one_phase", mehrotra=False)
    assert on["status"] == off["status"] == "solved"
    assert [r["iterations"] for r in on["rounds"]] == [r["iterations"] for r in off["rounds"]]
    assert on["objective_eur_per_h"]["total"] == off["objective_eur_per_h"]["total"]


# ---------------------------------------------------------------- b. the after-state
@pytest.mark.parametrize("name", [_param(n) for n in FEASIBLE])
def test_after_state_has_no_violation_ours_and_pgm(name):
    case = make_case(name, no_magnetising=True)
    result = step(name, no_magnetising=True)
    assert result["phase_model"] == "unbalanced"
    assert result["feasible"] is True
    assert result["after_unmet"] == [] and result["after"]["violations"] == []
    # ours, recomputed from the set-points alone
    mine = ours_state(case, result["households"])
    assert violations_beyond(case, mine["vm_pu"], mine["loading_percent"]) == []
    # power-grid-model
    pgm = pgm_state(case, result["households"])
    assert violations_beyond(case, pgm["vm_pu"], pgm["loading_percent"]) == []
    after = np.asarray(result["vm_pu_after"])
    assert after.shape == (len(case["nodes"]), 3)
    assert np.abs(after - pgm["vm_pu"]).max() <= VM_ATOL_PU
    assert result["after"]["vuf_max_percent"] == pytest.approx(pgm["vuf_percent"].max(),
                                                               abs=1e-4)
    # the step's own after-state is the power flow at its set-points
    assert np.abs(after - mine["vm_pu"]).max() <= 1e-9
    # and the case did violate before (so the step had work to do)
    assert result["before"]["violations"] != []


@slow
def test_after_state_loadings_match_pgm():
    """Our per-phase loadings (the numbers the limits are checked on) are PGM's, 1e-4 %, on
    the winter case after coordination (the one with every branch kind loaded)."""
    case = make_case("winter_one_phase", no_magnetising=True)
    result = step("winter_one_phase", no_magnetising=True)
    mine = ours_state(case, result["households"])
    pgm = pgm_state(case, result["households"])
    worst = max(np.abs(mine["loading_percent"][k] - pgm["loading_percent"][k]).max()
                for k in pgm["loading_percent"])
    assert worst <= LOADING_ATOL_PERCENT, worst


# ---------------------------------------------------------------- c. the infeasible case
def test_infeasible_case_names_exactly_the_unmet_limit_per_phase():
    case = make_case("infeasible_one_phase")
    result = step("infeasible_one_phase")
    ref = reference("infeasible_one_phase")
    expected = unmet_limits(ref, REF_UNMET_TOL)
    assert expected == {("overloading", "line", 10, "a")}
    assert result["feasible"] is False
    assert {limit_key(e) for e in result["unmet_limits"]} == expected
    assert {limit_key(e) for e in result["after_unmet"]} == expected
    assert all(e["cause"] == "soft_limit_slack" for e in result["after_unmet"])
    # the after-state's phase-a loading is PGM's at the set-points, and the only one above 100 %
    pgm = pgm_state(case, result["households"])
    (entry,) = result["after_unmet"]
    assert entry["value"] == pytest.approx(pgm["loading_percent"][("line", 10)][0],
                                           abs=LOADING_ATOL_PERCENT)
    assert [v[:4] for v in violations_beyond(case, pgm["vm_pu"], pgm["loading_percent"])] == \
        [("overloading", "line", 10, "a")]
    # every flexible kW on phase a is given up before the penalty is paid (the reference: to
    # 1e-2 kW at the penalty's scale, test_reference_lindist3flow.py)
    assert result["households"][1]["p_ev_kw"] == pytest.approx(0.0, abs=1e-2)
    assert result["households"][1]["p_hp_kw"] == pytest.approx(0.0, abs=1e-2)


def test_infeasible_case_violation_entries_carry_the_phase():
    result = step("infeasible_one_phase")
    entries = (result["before"]["violations"] + result["after"]["violations"]
               + result["unmet_limits"] + result["after_unmet"])
    assert entries and all(e["phase"] in PHASES for e in entries)
    assert {e["phase"] for e in result["before"]["violations"]} == {"a"}


# ---------------------------------------------------------------- d. balanced vs unbalanced
BALANCED_LEAVES = [
    # (case, the violation kind the balanced model's set-points leave, on which phase)
    pytest.param("summer_one_phase_pv", "over_voltage", "b", id="summer_one_phase_pv", marks=slow),
    pytest.param("winter_one_phase", "overloading", None, id="winter_one_phase", marks=slow),
]


@pytest.mark.parametrize("name, kind, phase", BALANCED_LEAVES)
def test_balanced_coordination_leaves_a_phase_violation_the_unbalanced_removes(name, kind, phase):
    case = make_case(name, no_magnetising=True)
    balanced = copy.deepcopy(case)
    balanced["phase_model"] = "balanced"
    decided = dercoord.run_step(balanced)
    # solved in its own model (Ipopt ends at its acceptable level on the summer case)
    assert decided["status"] in ("solved", "solved_acceptable") and decided["feasible"] is True
    mine = ours_state(case, decided["households"])
    left = violations_beyond(case, mine["vm_pu"], mine["loading_percent"])
    assert any(v[0] == kind and (phase is None or v[3] == phase) for v in left), left
    # the worst voltage (or loading) it leaves, cross-checked with PGM
    pgm = pgm_state(case, decided["households"])
    worst = max((v for v in left if v[0] == kind), key=lambda v: v[4])
    if kind == "overloading":
        k = PHASES.index(worst[3])
        assert pgm["loading_percent"][(worst[1], worst[2])][k] == pytest.approx(
            worst[4], abs=LOADING_ATOL_PERCENT)
        assert pgm["loading_percent"][(worst[1], worst[2])][k] > limits(case)["loading_max_percent"]
    else:
        j = next(i for i, n in enumerate(case["nodes"]) if n["id"] == worst[2])
        k = PHASES.index(worst[3])
        assert pgm["vm_pu"][j, k] == pytest.approx(worst[4], abs=VM_ATOL_PU)
        assert pgm["vm_pu"][j, k] > limits(case)["v_max_pu"]
    # the unbalanced step on the same case leaves none
    unbalanced = step(name, no_magnetising=True)
    assert unbalanced["feasible"] is True
    after = ours_state(case, unbalanced["households"])
    assert violations_beyond(case, after["vm_pu"], after["loading_percent"]) == []


# ---------------------------------------------------------------- the benchmark's DPP reference
def test_parametric_reference_resolves_with_new_values():
    """bench/coordination_3ph.py times ParametricLinDist3Flow's re-solve: it is DPP, and after
    new parameter values (another step of the same structure: loads, schedules, costs and a
    tightened per-phase voltage bound changed) its optimum is the plain reference's of that
    step, objective to 1e-8 relative and set-points to 1e-6 kW."""
    from reference_lindist3flow import ParametricLinDist3Flow

    first = make_case("reactive_only_3ph")
    model = ParametricLinDist3Flow(first)
    assert model.problem.is_dpp()
    second = copy.deepcopy(first)
    for h in second["households"]:
        h["p_load_kw"] *= 1.1
        if "ev" in h:
            h["ev"]["p_sched_kw"] = 2.5
            h["ev"]["soc"] = 0.4
    second["step"] = {"t": 30, "t_max": 96}
    second["limits"] = {"v_min_pu": 0.955}
    for case in (first, second):
        ours = model.solve(case)
        plain = ReferenceLinDist3Flow(case).solve()
        assert ours["objective_eur_per_h"] == pytest.approx(plain["objective_eur_per_h"], rel=1e-8)
        worst = max(abs(ours["households"][h][k] - v)
                    for h, sets in plain["households"].items() for k, v in sets.items())
        assert worst <= 1e-6
    # per-phase bounds (what a re-check round tightens): v_min 0.955 on phases a and c of
    # node 1, 0.9 on b, is the plain model with v_min 0.955 everywhere, phase b being far
    # above it at that optimum
    v_min = np.full((2, 3), 0.9)
    v_min[1, [0, 2]] = 0.955
    model.set_step(first, v_min_pu=v_min)
    res = model.solve()
    everywhere = copy.deepcopy(first)
    everywhere["limits"] = {"v_min_pu": 0.955}
    plain = ReferenceLinDist3Flow(everywhere).solve()
    assert plain["vm_pu"][1][1] > 0.955 + 1e-3
    assert res["objective_eur_per_h"] == pytest.approx(plain["objective_eur_per_h"], rel=1e-8)
    assert res["objective_eur_per_h"] > model.solve(first)["objective_eur_per_h"] * (1 + 1e-4)
