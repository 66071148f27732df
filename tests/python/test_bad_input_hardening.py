"""Hardening of the Python side (docs/bad_input.md): the case document is read-only in fact,
argument types are checked naming the argument, batches refuse masks, text and booleans, the
readers agree on BOMs and lone surrogates, and a step never looks clean while its after-state
is violated."""
from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

import dercoord
from dercoord import _core
from dercoord.case import Case, parse_case_text
from dercoord.errors import InputError

import coordination_cases as cases

DATA = Path(__file__).resolve().parents[1] / "data"


@pytest.fixture(scope="module")
def three_bus() -> Case:
    return Case.load(DATA / "cases" / "three_bus" / "case.json")


# ------------------------------------------------------------------ Case.data is read-only


def test_case_data_cannot_be_changed_behind_the_handle(three_bus):
    three_bus.handle  # built: a change now would give answers of the old network
    with pytest.raises(TypeError, match="read-only"):
        three_bus.data["lines"][0]["r_ohm"] = 5.0
    with pytest.raises(TypeError, match="with_changes"):
        three_bus.data["limits"] = {"v_max_pu": 1.0}
    for mutate in (lambda d: d["nodes"].append({}), lambda d: d["nodes"].pop(),
                   lambda d: d.update(name="x"), lambda d: d["slack"].setdefault("va_deg", 1.0),
                   lambda d: d["nodes"].__setitem__(0, {}), lambda d: d.pop("name")):
        with pytest.raises(TypeError):
            mutate(three_bus.data)
    assert three_bus.data["lines"][0]["r_ohm"] == json.loads(
        (DATA / "cases" / "three_bus" / "case.json").read_text())["lines"][0]["r_ohm"]


def test_reading_and_copying_case_data_keeps_working(three_bus):
    top = dict(three_bus.data)  # loop.py's idiom: a plain top level to replace keys in
    top["limits"] = {"v_max_pu": 1.08}
    assert json.loads(json.dumps(three_bus.data)) == three_bus.data
    mutable = copy.deepcopy(three_bus.data)
    mutable["lines"][0]["r_ohm"] *= 2
    assert type(mutable) is dict and type(mutable["lines"]) is list
    assert Case.from_dict(mutable).data["lines"][0]["r_ohm"] == 2 * three_bus.data["lines"][0]["r_ohm"]


def test_with_changes_makes_a_new_validated_case(three_bus):
    stricter = three_bus.with_changes(limits={"v_min_pu": 0.99, "v_max_pu": 1.0})
    assert stricter.handle.limits["v_max_pu"] == 1.0
    assert three_bus.handle.limits["v_max_pu"] != 1.0
    with pytest.raises(InputError) as info:
        three_bus.with_changes(limits={"v_min_pu": 1.2, "v_max_pu": 1.1})
    assert info.value.path == "limits.v_min_pu"


# ------------------------------------------------------------------ argument types


@pytest.mark.parametrize("options, path", [
    ({"tol_pu": "1e-3"}, "power_flow.tol_pu"), ({"tol_pu": True}, "power_flow.tol_pu"),
    ({"method": 1}, "power_flow.method"), ({"method": "newtn"}, "power_flow.method"),
    ({"verify": "no"}, "power_flow.verify"), ({"verify": 1}, "power_flow.verify"),
    ({"max_iter": 2 ** 40}, "power_flow.max_iter"), ({"max_iter": True}, "power_flow.max_iter"),
    ({"max_iter": 1.5}, "power_flow.max_iter"),
])
def test_power_flow_argument_types_name_the_argument(three_bus, options, path):
    for call in (lambda: three_bus.handle.power_flow(**options),
                 lambda: dercoord.power_flow(three_bus, **options)):
        with pytest.raises(InputError) as info:
            call()
        assert info.value.path == path


def test_power_flow_batch_refuses_masks_booleans_text_and_complex(three_bus):
    q = np.zeros((2, 3))
    masked = np.ma.masked_array(np.zeros((2, 3)), mask=[[0, 0, 1], [0, 0, 0]])
    with pytest.raises(InputError, match="masked"):
        dercoord.power_flow_batch(three_bus, masked, q)
    unmasked = np.ma.masked_array(np.zeros((2, 3)), mask=False)
    assert dercoord.power_flow_batch(three_bus, unmasked, q).converged.all()
    with pytest.raises(ValueError, match="p_kw holds text"):
        dercoord.power_flow_batch(three_bus, np.array([["0", "-1.5", "0"]] * 2), q)
    with pytest.raises(ValueError, match="p_kw holds text"):
        dercoord.power_flow_batch(three_bus, [["0", "-1.5", "0"]] * 2, q)
    with pytest.raises(InputError, match="boolean"):
        dercoord.power_flow_batch(three_bus, [[True, 0.0, 0.0]] * 2, q)
    with pytest.raises(InputError, match="boolean"):
        dercoord.power_flow_batch(three_bus, np.zeros((2, 3), dtype=bool), q)
    with pytest.raises(InputError, match="complex"):
        dercoord.power_flow_batch(three_bus, np.zeros((2, 3)) + 1j, q)
    with pytest.raises(InputError, match="boolean"):
        dercoord.power_flow(three_bus, p_kw=[0.0, True, 0.0], q_kvar=np.zeros(3))


# ------------------------------------------------------------------ one rule for both readers


def test_a_byte_order_mark_is_refused_by_both_readers(tmp_path):
    text = (DATA / "cases" / "three_bus" / "case.json").read_text()
    path = tmp_path / "bom.json"
    path.write_bytes(b"\xef\xbb\xbf" + text.encode())
    with pytest.raises(InputError, match="byte order mark") as info:
        Case.load(path)
    assert info.value.path == str(path)
    with pytest.raises(InputError, match="byte order mark"):
        parse_case_text("\ufeff" + text)
    with pytest.raises(InputError, match="byte order mark"):
        _core.CaseHandle.from_json("\ufeff" + text)


def test_a_lone_surrogate_is_refused_naming_the_field():
    d = json.loads((DATA / "cases" / "three_bus" / "case.json").read_text())
    d["nodes"][1]["name"] = "LV \ud800 busbar"
    with pytest.raises(InputError, match="lone surrogate") as info:
        Case.from_dict(d)
    assert info.value.path == "nodes[1].name"
    with pytest.raises(InputError) as text_info:
        parse_case_text(json.dumps(d))
    assert (text_info.value.path, text_info.value.reason) == (info.value.path, info.value.reason)


# ------------------------------------------------------------------ feasibility of a step


def test_run_step_lists_every_after_violation_with_its_cause():
    r = dercoord.run_step(cases.infeasible_base_load())
    assert r["after"]["violations"], "the fixture cannot meet its loading limit"
    assert r["feasible"] is False
    assert len(r["after_unmet"]) == len(r["after"]["violations"])
    assert {(u["kind"], u["element"], u["id"], u["cause"]) for u in r["after_unmet"]} == {
        ("overloading", "line", 10, "soft_limit_slack")}
    quiet = dercoord.run_step(cases.reactive_only())
    assert quiet["feasible"] is (quiet["after"]["violations"] == [])


def test_the_typed_step_result_says_whether_the_step_is_feasible():
    d = cases.infeasible_base_load()
    d["households"][0]["pv"] = {"s_kva": 3.0, "p_fore_kw": 0.0}
    session = _core.StepSession(Case.from_dict(d).handle)
    one = np.ones(1)
    r = session.step(p_load_kw=80.0 * one, q_load_kvar=0 * one, pv_p_fore_kw=0 * one,
                     ev_p_sched_kw=3.68 * one, ev_soc=0 * one, hp_p_set_kw=2.0 * one,
                     hp_temp_dev_degc=0 * one, t=1, t_max=96)
    assert r.after.violations and r.feasible is False
    assert [(u["element"], u["id"], u["cause"]) for u in r.after_unmet] == [
        ("line", 10, "soft_limit_slack")]


def test_warm_start_dicts_with_unknown_or_duplicate_keys_are_refused():
    case = Case.from_dict(cases.infeasible_base_load())
    point = dercoord.run_step(case)["solver_point"]
    assert point is not None
    with pytest.raises(InputError) as info:
        _core.run_step(case.handle, warm_start={**point, "bogus": 1})
    assert info.value.path == "warm_start.bogus"
    keys = np.array(point["var_keys"], dtype=np.uint64)
    keys[1] = keys[0]
    with pytest.raises(InputError, match="duplicate key") as info:
        _core.run_step(case.handle, warm_start={**point, "var_keys": keys})
    assert info.value.path == "warm_start.var_keys[1]"


def test_case_load_stops_at_the_size_cap_and_at_endless_input(tmp_path, monkeypatch):
    with pytest.raises(InputError, match="not a JSON document") as info:
        Case.load("/dev/zero")
    assert info.value.path == "/dev/zero"
    text = (DATA / "cases" / "three_bus" / "case.json").read_text()
    big = tmp_path / "big.json"
    big.write_text(text[:-2] + " " * (2 << 20) + text[-2:])
    assert Case.load(big).data == json.loads(text)
    monkeypatch.setenv("DERCOORD_MAX_INPUT_MIB", "1")
    with pytest.raises(InputError, match="larger than the input size cap of 1 MiB") as info:
        Case.load(big)
    assert info.value.path == str(big)
