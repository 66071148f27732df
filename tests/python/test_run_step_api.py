"""dercoord.run_step: the public step call on a Case, a dict or a file, keyed by the case's ids."""
from __future__ import annotations

import json
import math

import pytest

import dercoord
from dercoord import InputError


def two_bus_ev_case() -> dict:
    """0.4 kV, 0.1 ohm, 18 A rating; a 10 kW load and an 11 kW EV at household id 7."""
    return {"format": "dercoord-case", "version": 1, "name": "two-bus EV overload",
            "nodes": [{"id": 0, "vn_kv": 0.4}, {"id": 1, "vn_kv": 0.4}], "slack": {"node": 0},
            "lines": [{"id": 3, "from_node": 0, "to_node": 1, "r_ohm": 0.1, "x_ohm": 0.0,
                       "i_max_a": 18.0}],
            "households": [{"id": 7, "node": 1, "p_load_kw": 10.0,
                            "ev": {"s_kva": 11.0, "p_sched_kw": 11.0, "soc": 0.2, "pf_min": 1.0}}]}


def hand_computed_ev_kw() -> float:
    """The EV power that puts the line exactly at its rating: I at 18 A, V = 1 - r I (pf 1,
    x = 0, z = 0.1 / 0.16 pu), p = V I, minus the 10 kW load."""
    i_pu = 18.0 / (1000.0 / (math.sqrt(3.0) * 0.4))
    v_pu = 1.0 - 0.625 * i_pu
    return 1000.0 * v_pu * i_pu - 10.0


@pytest.mark.parametrize("form", ["dict", "Case", "path"])
def test_run_step_accepts_a_case_dict_or_file(form, tmp_path):
    data = two_bus_ev_case()
    if form == "Case":
        case = dercoord.Case.from_dict(data)
    elif form == "path":
        case = tmp_path / "case.json"
        case.write_text(json.dumps(data))
    else:
        case = data
    r = dercoord.run_step(case)
    assert r["coordinated"] and r["status"] == "solved"
    assert list(r["households"]) == [7]  # the case's own id
    assert r["households"][7]["p_ev_kw"] == pytest.approx(hand_computed_ev_kw(), abs=1e-3)
    assert r["after"]["violations"] == []


def test_run_step_options_are_checked_and_applied():
    case = dercoord.Case.from_dict(two_bus_ev_case())
    r = dercoord.run_step(case, linear_solver="mumps", max_recheck_rounds=0)
    assert [x["linear_solver"] for x in r["rounds"]] == ["mumps"]
    with pytest.raises(InputError) as info:
        dercoord.run_step(case, linear_solver="pardiso")
    assert info.value.path == "coordination.linear_solver"
    with pytest.raises(TypeError):
        dercoord.run_step(42)
