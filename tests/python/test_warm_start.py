"""Warm starts through Python: dercoord.run_step(case, warm_start=<earlier result>) reaches the
optimum of the independent CVXPY + Clarabel model of the same step (1e-6 relative, as the cold
start), across a change of the model's layout, and bad points are input errors naming the field.

The pair of steps: the SimBench winter-evening snapshot, and the same grid 15 minutes later --
base load up 5 %, a few EVs done charging (their variables leave the model), the others 2 %
fuller, the heat-pump set-points shifted by 0.2 kW.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest

import dercoord
from dercoord import InputError

import coordination_cases as cases

SIMBENCH = "1-LV-rural2--2-sw"
OBJ_RTOL = 1e-6


def fifteen_minutes_later(case: dict) -> dict:
    later = copy.deepcopy(case)
    charging = [h for h in later["households"] if h.get("ev", {}).get("p_sched_kw", 0.0) > 0]
    assert len(charging) >= 6
    for k, h in enumerate(later["households"]):
        h["p_load_kw"] *= 1.05
        h["q_load_kvar"] *= 1.05
        if "hp" in h:
            h["hp"]["p_set_kw"] = min(h["hp"]["p_max_kw"], h["hp"]["p_set_kw"] + 0.2 * (k % 2))
    for h in charging[:3]:
        h["ev"]["p_sched_kw"] = 0.0  # done charging
    for h in charging[3:]:
        h["ev"]["soc"] = min(1.0, h["ev"]["soc"] + 0.02)
    later["step"]["t"] += 1
    return later


@pytest.fixture(scope="module")
def steps():
    first = cases.winter_evening(SIMBENCH)
    previous = dercoord.run_step(first)
    assert previous["status"] == "solved" and previous["solver_point"] is not None
    return first, previous, fifteen_minutes_later(first)


def test_warm_start_reaches_the_reference_optimum_in_fewer_iterations(steps):
    from reference_socp import ReferenceSocp

    pytest.importorskip("cvxpy")
    _, previous, later = steps
    cold = dercoord.run_step(later, max_recheck_rounds=0)
    warm = dercoord.run_step(later, warm_start=previous, max_recheck_rounds=0)
    assert warm["warm_start"] == "used" and warm["rounds"][0]["warm_started"]
    assert warm["status"] == cold["status"] == "solved"
    ref = ReferenceSocp(later).solve(later)
    # As in test_coordination_vs_cvxpy: Clarabel at 1e-12 calls this one "inaccurate"; its
    # objective is 3e-8 relative from ours.
    assert ref["status"] in ("optimal", "optimal_inaccurate")
    objective = warm["objective_eur_per_h"]["total"]
    assert abs(objective - ref["objective_eur_per_h"]) <= OBJ_RTOL * abs(ref["objective_eur_per_h"])
    assert abs(objective - cold["objective_eur_per_h"]["total"]) <= OBJ_RTOL * abs(objective)
    assert warm["iterations"] < cold["iterations"]
    # The layout changed (three EVs left the model): the point was carried over by element.
    assert warm["solver_point"]["layout"] != previous["solver_point"]["layout"]
    assert warm["solver_point"]["x"].size < previous["solver_point"]["x"].size


def test_a_result_or_its_solver_point_or_none(steps):
    first, previous, _ = steps
    by_point = dercoord.run_step(first, warm_start=previous["solver_point"])
    assert by_point["warm_start"] == "used"
    assert dercoord.run_step(first, warm_start=None)["warm_start"] == "none"
    quiet = dercoord.run_step(cases.quiet(SIMBENCH), warm_start=previous)
    assert not quiet["coordinated"] and quiet["solver_point"] is None
    assert quiet["warm_start"] == "not needed"
    # A result without a solver point (no solve) is a cold start, not an error.
    assert dercoord.run_step(first, warm_start=quiet)["warm_start"] == "none"


def test_a_point_of_another_grid_is_not_used(steps):
    _, previous, _ = steps
    r = dercoord.run_step(cases.reactive_only(), warm_start=previous)
    assert r["warm_start"] == "warm start not used: it belongs to another grid"
    assert r["status"] == "solved"


def bad_point(previous: dict, **changes) -> dict:
    point = {k: (v.copy() if isinstance(v, np.ndarray) else v)
             for k, v in previous["solver_point"].items()}
    point.update(changes)
    return point


@pytest.mark.parametrize("change, path", [
    ({"format": "other"}, "warm_start.format"),
    ({"layout": -1}, "warm_start.layout"),
    ({"lambda": "zeros"}, "warm_start.lambda"),
    ({"z_lo": np.zeros((2, 2))}, "warm_start.z_lo"),
    ({"var_keys": np.zeros(4)}, "warm_start.var_keys"),
])
def test_malformed_points_name_the_field(steps, change, path):
    first, previous, _ = steps
    with pytest.raises(InputError) as info:
        dercoord.run_step(first, warm_start=bad_point(previous, **change))
    assert info.value.path == path


def test_non_finite_entries_and_missing_keys_are_input_errors(steps):
    first, previous, _ = steps
    x = previous["solver_point"]["x"].copy()
    x[3] = np.nan
    with pytest.raises(InputError) as info:
        dercoord.run_step(first, warm_start=bad_point(previous, x=x))
    assert info.value.path == "warm_start.x[3]"
    point = bad_point(previous)
    del point["row_keys"]
    with pytest.raises(InputError) as info:
        dercoord.run_step(first, warm_start=point)
    assert info.value.path == "warm_start.row_keys"
    with pytest.raises(InputError) as info:
        dercoord.run_step(first, warm_start=[1.0, 2.0])
    assert info.value.path == "warm_start"
