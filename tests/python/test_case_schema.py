"""The case format: the C++ reader (the one validator, reached from Python through
dercoord.case and _core.case_problems) and case_schema.json (the editors' contract).

Every file of tests/data/bad_input must be rejected with the JSON path and the reason substring
tests/data/bad_input/expected.json gives for it, with the same path and reason from C++ and
Python; the schema must accept every case the reader accepts.
"""
import copy
import doctest
import json
import os
from pathlib import Path

import jsonschema
import pytest

import coordination_cases
from dercoord.importers import simbench as dsb

import dercoord.case
from dercoord import _core
from dercoord.case import Case, case_problems, case_schema, parse_case_text, validate_case_dict
from dercoord.errors import Error, InputError, TopologyError

DATA = Path(__file__).resolve().parents[1] / "data"
BAD = DATA / "bad_input"
EXPECTED = json.loads((BAD / "expected.json").read_text())["files"]
GOOD = sorted((DATA / "cases").glob("*/case.json"))
BAD_TOPOLOGY = DATA / "bad_topology"
CURATED = ("winter_evening", "summer_noon", "quiet", "reactive_only", "infeasible_base_load",
           "ieee_winter_evening")


def minimal_case():
    return {"format": "dercoord-case", "version": 1,
            "nodes": [{"id": 0, "vn_kv": 0.4}, {"id": 1, "vn_kv": 0.4}],
            "slack": {"node": 0},
            "lines": [{"id": 0, "from_node": 0, "to_node": 1, "r_ohm": 0.1, "x_ohm": 0.0,
                       "i_max_a": 100.0}]}


def expected_path(want, source):
    return source if want["path"] is None else want["path"]


def test_errors_are_the_core_classes():
    assert InputError is _core.InputError
    assert TopologyError is _core.TopologyError
    assert issubclass(InputError, Error) and issubclass(TopologyError, Error)


def test_schema_is_valid_draft_2020_12():
    schema = case_schema()
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    jsonschema.Draft202012Validator.check_schema(schema)


@pytest.mark.parametrize("path", GOOD, ids=lambda p: p.parent.name)
def test_good_cases_pass_python_and_cpp(path):
    case = Case.load(path)
    assert case.data == json.loads(path.read_text())
    assert case.handle.n_nodes == len(case.data["nodes"])
    assert jsonschema.Draft202012Validator(case_schema()).is_valid(case.data)


def test_every_bad_file_has_an_expectation():
    files = {p.name for p in BAD.glob("*.json")} - {"expected.json"}
    assert files == set(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_python_rejects_bad_input(name):
    want = EXPECTED[name]
    with pytest.raises(InputError) as info:
        Case.load(BAD / name)
    assert info.value.path == expected_path(want, str(BAD / name))
    assert want["message"] in str(info.value)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_cpp_rejects_bad_input_with_the_same_path(name):
    want = EXPECTED[name]
    text = (BAD / name).read_text()
    with pytest.raises(InputError) as cpp:
        _core.CaseHandle.from_json(text)
    with pytest.raises(InputError) as py:
        parse_case_text(text)
    assert cpp.value.path == expected_path(want, "<input>")
    assert py.value.path == cpp.value.path
    assert want["message"] in str(cpp.value)


def test_non_finite_float_in_a_dict_is_rejected():
    d = minimal_case()
    d["lines"][0]["x_ohm"] = float("nan")
    with pytest.raises(InputError) as info:
        Case.from_dict(d)
    assert str(info.value) == "lines[0].x_ohm: must be a finite number"


def test_boolean_is_not_a_number():
    d = minimal_case()
    d["lines"][0]["r_ohm"] = True
    assert case_problems(d) == [("lines[0].r_ohm", "expected a number, got boolean")]


def test_integral_float_is_an_integer_in_both_readers():
    d = minimal_case()
    d["nodes"][1]["id"] = 1.0
    case = Case.from_dict(d)
    assert case.handle.node_ids[1] == 1


def test_meta_is_allowed_in_every_object():
    meta = {"pandapower": {"table": "bus", "index": 3}}
    d = minimal_case()
    d["meta"] = meta
    for obj in (d["nodes"][0], d["slack"], d["lines"][0]):
        obj["meta"] = meta
    d["households"] = [{"id": 0, "node": 1, "meta": meta, "pv": {"meta": meta},
                        "ev": {"meta": meta}, "hp": {"p_max_kw": 2.0, "meta": meta}}]
    for section in ("limits", "costs", "step", "power_flow"):
        d[section] = {"meta": meta}
    Case.from_dict(d).handle  # noqa: B018 - C++ accepts it too


def test_all_problems_are_collected():
    d = minimal_case()
    d["nodes"][0]["vn_kv"] = "0.4"
    d["lines"][0]["colour"] = "red"
    with pytest.raises(InputError) as info:
        validate_case_dict(d)
    assert sorted(info.value.problems) == [("lines[0].colour", "unknown field"),
                                           ("nodes[0].vn_kv", "expected a number, got string")]
    assert "and 1 more" in str(info.value)


def test_format_is_checked_before_anything_else():
    d = minimal_case()
    d["format"] = "pandapower"
    d["bus"] = []
    assert [p for p, _ in case_problems(d)] == ["format"]


def test_topology_is_left_to_cpp():
    d = minimal_case()
    d["nodes"].append({"id": 2, "vn_kv": 0.4})  # an island
    case = Case.from_dict(d)
    with pytest.raises(TopologyError):
        case.handle  # noqa: B018


def test_from_dict_keeps_a_copy():
    d = minimal_case()
    case = Case.from_dict(d)
    d["nodes"][0]["vn_kv"] = -1.0
    assert case.data["nodes"][0]["vn_kv"] == 0.4


def test_load_of_a_missing_file():
    path = DATA / "no_such_case.json"
    with pytest.raises(InputError) as info:
        Case.load(path)
    assert info.value.path == str(path)
    assert "cannot open file" in str(info.value)


def test_save_round_trips_atomically(tmp_path):
    case = Case.load(DATA / "cases" / "three_bus" / "case.json")
    target = tmp_path / "case.json"
    target.write_text("old")
    old_umask = os.umask(0o022)
    try:
        case.save(target)
    finally:
        os.umask(old_umask)
    assert Case.load(target).data == case.data
    assert os.listdir(tmp_path) == ["case.json"]
    assert target.stat().st_mode & 0o777 == 0o644  # as a plain open() would create it


def test_failed_save_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    case = Case.from_dict(minimal_case())
    target = tmp_path / "case.json"
    target.write_text("old")

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(dercoord.case.os, "replace", broken_replace)
    with pytest.raises(OSError):
        case.save(target)
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["case.json"]


def test_schema_defaults_match_cpp():
    # The Python cross-field checks take their defaults from the schema; C++ from its structs.
    d = minimal_case()
    handle = Case.from_dict(d).handle
    limits = handle.limits
    schema_limits = case_schema()["properties"]["limits"]["properties"]
    for key in ("v_min_pu", "v_max_pu", "loading_max_percent"):
        got = limits[key] if isinstance(limits, dict) else getattr(limits, key)
        assert got == schema_limits[key]["default"], key


def test_docstring_examples():
    result = doctest.testmod(dercoord.case)
    assert result.failed == 0 and result.attempted > 0


def test_cases_built_from_python_are_not_mutated_by_validation():
    d = minimal_case()
    before = copy.deepcopy(d)
    validate_case_dict(d)
    assert d == before


def schema_accepts_what_cpp_accepts(d):
    assert _core.case_problems(json.dumps(d)) == []
    errors = [e.message for e in jsonschema.Draft202012Validator(case_schema()).iter_errors(d)]
    assert errors == []


@pytest.mark.parametrize("name", CURATED)
def test_schema_accepts_the_curated_cases(name):
    schema_accepts_what_cpp_accepts(getattr(coordination_cases, name)())


@pytest.mark.parametrize("code", dsb.LV_GRID_CODES)
def test_schema_accepts_cases_imported_from_simbench(simbench_grid, code):
    schema_accepts_what_cpp_accepts(simbench_grid(code).case)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_python_and_cpp_give_the_same_path_and_reason(name):
    file = str(BAD / name)
    path, reason, kind = _core.case_problems((BAD / name).read_bytes(), file)[0]
    assert kind == "input"
    with pytest.raises(InputError) as py:
        Case.load(file)
    assert (py.value.path, py.value.reason) == (path, reason)
    with pytest.raises(InputError) as cpp:
        _core.CaseHandle.from_json((BAD / name).read_text())
    assert str(cpp.value) == f"{cpp.value.path}: {reason}"


def test_core_case_problems_lists_every_problem_with_its_kind():
    d = minimal_case()
    d["nodes"][1]["vn_kv"] = "0.4"
    d["lines"][0]["i_max_a"] = None
    d["households"] = [{"id": 1, "node": 9}, {"id": 2}]
    assert _core.case_problems(json.dumps(d)) == [
        ("nodes[1].vn_kv", "expected a number, got string", "input"),
        ("lines[0].i_max_a", "expected a number, got null", "input"),
        ("households[1].node", "required field missing", "input"),
    ]  # reading problems hide the value checks (the unknown node 9)
    assert _core.case_problems("[1,", "x.json")[0][0] == "x.json"


def test_core_case_problems_reports_topology_as_its_own_kind():
    for name, want in json.loads((BAD_TOPOLOGY / "expected.json").read_text())["files"].items():
        path, reason, kind = _core.case_problems((BAD_TOPOLOGY / name).read_text())[0]
        assert (kind, path) == ("topology", want["element"]), name
        assert want["message"] in reason


def test_load_lists_every_problem(tmp_path):
    d = minimal_case()
    d["nodes"][0]["vn_kv"] = -0.4
    d["lines"][0]["r_ohm"] = -1.0
    d["limits"] = {"v_min_pu": 1.2}
    d["households"] = [{"id": 1, "node": 1, "ev": {"soc": 1.5}}, {"id": 1, "node": 1}]
    target = tmp_path / "case.json"
    target.write_text(json.dumps(d))
    with pytest.raises(InputError) as info:
        Case.load(target)
    assert [p for p, _ in info.value.problems] == [
        "nodes[0].vn_kv", "lines[0].r_ohm", "households[0].ev.soc", "households[1].id",
        "limits.v_min_pu"]
    assert info.value.path == "nodes[0].vn_kv"
    assert str(info.value).startswith("nodes[0].vn_kv: must be finite and > 0 (and 4 more: "
                                      "lines[0].r_ohm: must be finite and >= 0; ")
