"""The year scan's per-phase injections: the same devices as the balanced scan, each on its
phase (reference: the balanced injections of the core, which the phases must sum to)."""
from __future__ import annotations

import copy

import numpy as np

from dercoord.scenario import build_scenario, device_phases, uncontrolled_injections, \
    uncontrolled_injections_3ph
from dercoord.scan import uncontrolled_ev_kw, window_sessions

RURAL1 = "1-LV-rural1--2-sw"


def _phased(case_dict: dict) -> dict:
    """Households' base loads round robin on a, b, c; EVs on the next phase; PV on the one
    after; heat pumps three-phase."""
    d = copy.deepcopy(case_dict)
    for k, h in enumerate(d["households"]):
        h["phase"] = "abc"[k % 3]
        for shift, kind in ((1, "ev"), (2, "pv")):
            if h.get(kind) is not None:
                h[kind]["phase"] = "abc"[(k + shift) % 3]
        if h.get("hp") is not None:
            h["hp"]["phase"] = "abc"
    d["phase_model"] = "unbalanced"
    return d


def test_per_phase_injections_sum_to_the_balanced_ones_and_sit_on_their_phases(simbench_grid):
    scenario = build_scenario(RURAL1, net=simbench_grid(RURAL1).fresh_net())
    rows = slice(0, 96 * 3)
    n = rows.stop - rows.start
    ev_kw = np.zeros((n, scenario.n_households))
    ev_kw[:] = uncontrolled_ev_kw(window_sessions(scenario, 0, n), n, scenario.params.step_h)
    phased = _phased(scenario.case.data)
    p3, q3 = uncontrolled_injections_3ph(scenario, rows, ev_kw, phased)
    p1, q1 = uncontrolled_injections(scenario, rows, ev_kw)
    assert p3.shape == p1.shape + (3,)
    # Reference: the core's balanced injections; float sums differ in the last bits only.
    np.testing.assert_allclose(p3.sum(axis=2), p1, rtol=0, atol=1e-9)
    np.testing.assert_allclose(q3.sum(axis=2), q1, rtol=0, atol=1e-9)
    # A node whose only household has its base load on a, its EV on b and its PV on c, its
    # heat pump a third on each: phase a - phase b = EV - base load, phase c - phase b =
    # PV + EV (hand reference from the scenario's series).
    phases = device_phases(phased)
    households = phased["households"]
    k = next(i for i, h in enumerate(households) if h["phase"] == "a"
             and h.get("ev") and h.get("pv")
             and sum(1 for g in households if g["node"] == h["node"]) == 1)
    assert (phases["base"][k], phases["ev"][k], phases["pv"][k], phases["hp"][k]) == \
        ("a", "b", "c", "abc")
    node = list(scenario.case.handle.node_ids).index(households[k]["node"])
    base = scenario.actual_of("base_p_kw")[rows, k]
    pv = scenario.actual_of("pv_p_fore_kw")[rows, k]
    np.testing.assert_allclose(p3[:, node, 0] - p3[:, node, 1], ev_kw[:, k] - base,
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(p3[:, node, 2] - p3[:, node, 1], pv + ev_kw[:, k],
                               rtol=0, atol=1e-9)
    assert ev_kw[:, k].max() > 1.0 and pv.max() > 0.1  # the check has something to see (January)
