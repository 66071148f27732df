"""dercoord.phasing.assign_phases: determinism, balance, and the phased SimBench grid solved by
power-grid-model against a hand check.

The hand check: with a stiff slack on the MV side of a Dyn transformer, lines whose zero-sequence
impedance equals the positive-sequence one (the format's default when r0/x0 are absent, as for
SimBench) have no mutual coupling between phases (Z_m = (Z0 - Z1)/3 = 0) and the delta winding
fed from a stiff source gives every LV phase its own Thevenin source. Each phase is then an
independent single-phase circuit: phase k's voltages are those of the *balanced* power flow with
three times phase k's injections (dercoord's balanced engine, tested against pandapower
elsewhere). This holds exactly without the magnetising branch (power-grid-model places it
differently from pandapower's T model: 3.5e-6 pu on 1-LV-rural1 with SimBench's i0/pfe), so the
check sets pfe_kw = i0_percent = 0; agreement 1e-9 pu measured 1.2e-10.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest

import dercoord
from dercoord.errors import InputError
from dercoord.phasing import assign_phases, phase_counts

GRID = "1-LV-rural1--0-sw"


def _case_with_devices(n: int = 40) -> dict:
    households = []
    for i in range(n):
        h = {"id": i, "node": 1, "p_load_kw": 1.0}
        if i % 2 == 0:
            h["ev"] = {"s_kva": 3.7, "p_sched_kw": 3.7}
        if i % 3 == 0:
            h["pv"] = {"s_kva": 5.0, "p_fore_kw": 2.0}
        if i % 5 == 0:
            h["hp"] = {"p_max_kw": 3.0, "p_set_kw": 1.0}
        households.append(h)
    return {"format": "dercoord-case", "version": 1,
            "nodes": [{"id": 0, "vn_kv": 0.4}, {"id": 1, "vn_kv": 0.4}], "slack": {"node": 0},
            "lines": [{"id": 0, "from_node": 0, "to_node": 1, "r_ohm": 0.1, "x_ohm": 0.05,
                       "i_max_a": 200}],
            "households": households}


def test_round_robin_counts_and_defaults():
    case = _case_with_devices(40)
    out = assign_phases(case)
    assert case["households"][0].get("phase") is None  # input untouched
    assert out["phase_model"] == "unbalanced"
    assert [h["phase"] for h in out["households"][:7]] == list("abcabca")
    counts = phase_counts(out)
    assert counts["load"] == {"a": 14, "b": 13, "c": 13, "abc": 0}
    assert counts["hp"] == {"a": 0, "b": 0, "c": 0, "abc": 8}  # three-phase by default
    for h in out["households"]:  # single-phase devices on the household's phase
        for kind in ("pv", "ev"):
            if kind in h:
                assert h[kind]["phase"] == h["phase"]
    assert out["meta"]["phasing"]["counts"] == counts


def test_independent_devices_and_three_phase_options():
    out = assign_phases(_case_with_devices(40), devices="independent", start="b", ev="abc",
                        hp="single")
    counts = phase_counts(out)
    assert counts["load"] == {"a": 13, "b": 14, "c": 13, "abc": 0}
    assert counts["ev"] == {"a": 0, "b": 0, "c": 0, "abc": 20}
    assert counts["pv"] == {"a": 4, "b": 5, "c": 5, "abc": 0}  # 14 PV, own round robin from b
    assert counts["hp"] == {"a": 2, "b": 3, "c": 3, "abc": 0}


def test_random_is_deterministic_per_seed():
    case = _case_with_devices(60)
    one = assign_phases(case, method="random", seed=7, devices="independent")
    two = assign_phases(case, method="random", seed=7, devices="independent")
    other = assign_phases(case, method="random", seed=8, devices="independent")
    phases = lambda d: [(h["phase"], h.get("ev", {}).get("phase")) for h in d["households"]]
    assert phases(one) == phases(two)
    assert phases(one) != phases(other)
    # The draws are numpy's default_rng(seed).integers(0, 3): the first household's phase.
    assert one["households"][0]["phase"] == "abc"[int(np.random.default_rng(7).integers(0, 3))]
    counts = phase_counts(one)["load"]
    assert sum(counts.values()) == 60 and min(counts[p] for p in "abc") > 10


def test_bad_options_are_named():
    with pytest.raises(InputError, match="method must be one of"):
        assign_phases(_case_with_devices(3), method="greedy")
    with pytest.raises(InputError, match="ev must be one of"):
        assign_phases(_case_with_devices(3), ev="ab")
    with pytest.raises(InputError, match="seed must be an integer"):
        assign_phases(_case_with_devices(3), method="random", seed=None)


@pytest.mark.parametrize("method", ["round_robin", "random"])
def test_phased_simbench_grid_pgm_vs_hand_check(simbench_grid, method):
    from pgm_reference import phase_injections, solve_pgm

    case = copy.deepcopy(simbench_grid(GRID).case)
    for trafo in case["transformers"]:
        trafo["pfe_kw"] = trafo["i0_percent"] = 0.0
    for i, h in enumerate(case["households"]):
        h["p_load_kw"], h["q_load_kvar"] = 2.0 + 0.3 * i, 0.4
        if i % 2 == 0:
            h["ev"] = {"s_kva": 3.7, "p_sched_kw": 3.7}
        if i % 3 == 0:
            h["pv"] = {"s_kva": 5.0, "p_fore_kw": 3.0}
        if i % 4 == 0:
            h["hp"] = {"p_max_kw": 3.0, "p_set_kw": 2.5, "pf": 0.95}
    phased = assign_phases(case, method=method, seed=11)
    p, q = phase_injections(phased)
    # Hand sum of one household: everything on its phase except the three-phase heat pump.
    h0 = phased["households"][0]
    row = [n["id"] for n in phased["nodes"]].index(h0["node"])
    k = "abc".index(h0["phase"])
    at_node = [h for h in phased["households"] if h["node"] == h0["node"]]
    assert len(at_node) == 1  # SimBench rural1: one household per node
    expected = -(2.0 + 3.7 + 2.5 / 3) + 3.0  # load, EV, a third of the HP; PV
    assert p[row, k] == pytest.approx(expected, abs=1e-12)
    vm, _ = solve_pgm(phased)
    balanced = dercoord.Case.from_dict(case)
    worst = 0.0
    for k in range(3):
        ref = dercoord.power_flow(balanced, p_kw=3 * p[:, k], q_kvar=3 * q[:, k])
        worst = max(worst, float(np.abs(ref.vm_pu - vm[:, k]).max()))
    assert worst < 1e-9
    # The phases differ: the assignment matters (more than 1e-3 pu between phases somewhere).
    assert np.ptp(vm, axis=1).max() > 1e-3
