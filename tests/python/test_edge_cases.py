"""Numerical edge cases and bad Python API input (issue 5; docs/bad_input.md).

Every case ends in a status the caller can act on or an error naming the field, never in
numbers that only look like a result.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import dercoord
from dercoord import _core
from dercoord.case import Case
from dercoord.errors import InputError, TopologyError
from dercoord.power_flow import PowerFlowNotConverged

DATA = Path(__file__).resolve().parents[1] / "data"
NOT_CONVERGED = ("diverged", "iteration_limit")


def chain(n_nodes: int, r_ohm: float, x_ohm: float, p_kw: float, q_kvar: float = 0.0,
          i_max_a: float = 1000.0) -> dict:
    """A 0.4 kV feeder 0 - 1 - ... - n-1 with the same load at every node but the slack."""
    return {
        "format": "dercoord-case", "version": 1, "name": f"chain {n_nodes}",
        "nodes": [{"id": i, "vn_kv": 0.4} for i in range(n_nodes)],
        "slack": {"node": 0},
        "lines": [{"id": i, "from_node": i, "to_node": i + 1, "r_ohm": r_ohm, "x_ohm": x_ohm,
                   "i_max_a": i_max_a} for i in range(n_nodes - 1)],
        "households": [{"id": i, "node": i, "p_load_kw": p_kw, "q_load_kvar": q_kvar}
                       for i in range(1, n_nodes)],
    }


def handle(case: dict) -> _core.CaseHandle:
    return _core.CaseHandle.from_json(json.dumps(case))


# ------------------------------------------------------------------ topology bad inputs

TOPOLOGY = json.loads((DATA / "bad_topology" / "expected.json").read_text())["files"]


@pytest.mark.parametrize("name", sorted(TOPOLOGY))
def test_topology_errors_name_the_element(name):
    want = TOPOLOGY[name]
    with pytest.raises(TopologyError) as info:
        Case.load(DATA / "bad_topology" / name).handle
    assert info.value.element == want["element"]
    assert want["message"] in str(info.value)
    assert "\n" not in str(info.value)


def test_every_topology_file_has_an_expectation():
    files = {p.name for p in (DATA / "bad_topology").glob("*.json")} - {"expected.json"}
    assert files == set(TOPOLOGY)


# ------------------------------------------------------------------ numerical edge cases

@pytest.mark.parametrize("r_ohm", [1e-9, 1e-12, 1e-300])
def test_near_zero_impedance_converges_to_the_parent_voltage(r_ohm):
    result = dercoord.power_flow(chain(3, r_ohm, 0.0, 5.0))
    assert result.converged
    np.testing.assert_allclose(result.vm_pu, 1.0, atol=1e-9)
    assert np.all(np.isfinite(result.loading_percent))
    assert result.losses_kw == pytest.approx(0.0, abs=1e-6)


def test_long_weak_feeder_reports_non_convergence_not_numbers():
    result = dercoord.power_flow(chain(200, 0.02, 0.01, 2.0))
    assert not result.converged
    assert result.status in NOT_CONVERGED
    assert result.iterations >= 1
    with pytest.raises(PowerFlowNotConverged, match="did not converge"):
        result.res_bus


def test_weak_feeder_batch_flags_only_the_failing_steps():
    case = Case.from_dict(chain(200, 0.02, 0.01, 0.0))
    n = case.handle.n_nodes
    p_kw = np.zeros((3, n))
    p_kw[1, 1:] = -2.0  # the middle step draws 2 kW per node: too much for this feeder
    batch = dercoord.power_flow_batch(case, p_kw, np.zeros((3, n)))
    assert batch.converged.tolist() == [True, False, True]
    assert batch.n_not_converged == 1
    assert batch.status[1] in NOT_CONVERGED
    assert np.isnan(batch.bus_frame("vm_pu").iloc[1]).all()
    assert np.isfinite(batch.bus_frame("vm_pu").iloc[[0, 2]]).all().all()


def test_the_step_after_a_failure_does_not_inherit_it():
    """Each batch step is warm-started from the previous one; a diverged one must not poison
    the next: its result equals a cold single solve."""
    case = Case.from_dict(chain(200, 0.02, 0.01, 0.0))
    n = case.handle.n_nodes
    p_kw = np.zeros((2, n))
    p_kw[0, 1:] = -2.0
    p_kw[1, 1:] = -0.05
    batch = dercoord.power_flow_batch(case, p_kw, np.zeros((2, n)))
    single = dercoord.power_flow(case, p_kw=p_kw[1], q_kvar=np.zeros(n))
    assert not batch.converged[0] and batch.converged[1] and single.converged
    np.testing.assert_allclose(batch.vm_pu[1], single.vm_pu, atol=1e-9)


def test_all_zero_step_is_flat_and_needs_no_coordination():
    case = chain(5, 0.1, 0.05, 0.0)
    result = dercoord.power_flow(case)
    assert result.converged
    np.testing.assert_allclose(result.vm_pu, 1.0, atol=1e-12)
    assert result.losses_kw == pytest.approx(0.0, abs=1e-12)
    step = _core.run_step(handle(case))
    assert step["coordinated"] is False and step["status"] == "not_run"
    assert step["after"]["violations"] == []


def test_ipopt_iteration_limit_is_a_status_and_keeps_the_schedules():
    text = (DATA / "cases" / "two_bus_ev_overload" / "case.json").read_text()
    case = json.loads(text)
    step = _core.run_step(_core.CaseHandle.from_json(text), max_iter=1)
    assert step["coordinated"] is True
    assert step["status"] == "max_iterations"
    assert step["iterations"] == 1
    # Nothing usable came out: every household stays at its schedule, and the grid state
    # after says the violation is still there (the caller can act on it).
    for household in case["households"]:
        assert step["households"][household["id"]]["p_ev_kw"] == household["ev"]["p_sched_kw"]
    assert step["after"]["violations"], "the unresolved overload must be reported"


def test_a_very_unbalanced_step_diverges_cleanly():
    result = dercoord.power_flow(chain(3, 0.1, 0.05, 1e9))
    assert not result.converged and result.status in NOT_CONVERGED


# ------------------------------------------------------------------ bad Python API input

@pytest.fixture(scope="module")
def three_bus() -> Case:
    return Case.load(DATA / "cases" / "three_bus" / "case.json")


@pytest.mark.parametrize("shape", [(2,), (4,), (1, 3), (3, 1), ()])
def test_power_flow_rejects_wrong_shapes(three_bus, shape):
    with pytest.raises(InputError, match="p_kw has shape"):
        dercoord.power_flow(three_bus, p_kw=np.zeros(shape), q_kvar=np.zeros(3))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("which", ["p_kw", "q_kvar"])
def test_power_flow_rejects_non_finite_injections_naming_the_node(three_bus, bad, which):
    vectors = {"p_kw": np.zeros(3), "q_kvar": np.zeros(3)}
    vectors[which][1] = bad
    core_name = "p_inj_kw" if which == "p_kw" else "q_inj_kvar"
    with pytest.raises(InputError, match=rf"{core_name}\[1\]: is not finite \(node id 2\)"):
        dercoord.power_flow(three_bus, **vectors)


def test_power_flow_needs_both_vectors(three_bus):
    with pytest.raises(InputError, match="pass both"):
        dercoord.power_flow(three_bus, p_kw=np.zeros(3))


@pytest.mark.parametrize("dtype", [np.int64, np.int32, np.float32])
def test_power_flow_converts_real_numeric_dtypes_exactly(three_bus, dtype):
    p_kw = np.array([0, -3, -2], dtype=dtype)
    ours = dercoord.power_flow(three_bus, p_kw=p_kw, q_kvar=np.zeros(3, dtype=dtype))
    ref = dercoord.power_flow(three_bus, p_kw=p_kw.astype(np.float64), q_kvar=np.zeros(3))
    np.testing.assert_array_equal(ours.vm_pu, ref.vm_pu)


def test_power_flow_rejects_text(three_bus):
    with pytest.raises(ValueError):
        dercoord.power_flow(three_bus, p_kw=np.array(["a", "b", "c"]), q_kvar=np.zeros(3))


def test_power_flow_rejects_complex_injections(three_bus):
    with pytest.raises(InputError):
        dercoord.power_flow(three_bus, p_kw=np.full(3, 1 + 1j), q_kvar=np.zeros(3))


@pytest.mark.parametrize("shape", [(3,), (2, 2), (2, 3, 1)])
def test_power_flow_batch_rejects_wrong_shapes(three_bus, shape):
    with pytest.raises(InputError, match="power_flow_batch: p_kw has shape"):
        dercoord.power_flow_batch(three_bus, np.zeros(shape), np.zeros(shape))


def test_power_flow_batch_rejects_mismatched_p_and_q(three_bus):
    with pytest.raises(InputError, match="differ in shape"):
        dercoord.power_flow_batch(three_bus, np.zeros((2, 3)), np.zeros((3, 3)))


def test_power_flow_batch_rejects_nan(three_bus):
    p_kw = np.zeros((2, 3))
    p_kw[1, 2] = np.nan
    with pytest.raises(InputError, match="NaN or inf"):
        dercoord.power_flow_batch(three_bus, p_kw, np.zeros((2, 3)))


def test_power_flow_batch_accepts_fortran_order_and_zero_steps(three_bus):
    p_kw = np.asfortranarray(np.tile([0.0, -3.0, -2.0], (4, 1)))
    batch = dercoord.power_flow_batch(three_bus, p_kw, np.zeros((4, 3)))
    assert batch.converged.all()
    assert len(dercoord.power_flow_batch(three_bus, np.zeros((0, 3)), np.zeros((0, 3)))) == 0


@pytest.mark.parametrize("options, path", [({"tol_pu": 0.0}, "power_flow.tol_pu"),
                                           ({"tol_pu": float("nan")}, "power_flow.tol_pu"),
                                           ({"max_iter": 0}, "power_flow.max_iter")])
def test_power_flow_options_are_checked(three_bus, options, path):
    with pytest.raises(InputError) as info:
        dercoord.power_flow(three_bus, **options)
    assert info.value.path == path


def test_power_flow_non_integer_max_iter_is_a_clear_error(three_bus):
    with pytest.raises((InputError, TypeError)):
        dercoord.power_flow(three_bus, max_iter=1.5)


@pytest.mark.parametrize("options, path", [
    ({"max_iter": 0}, "coordination.max_iter"),
    ({"tol": float("nan")}, "coordination.tol"),
    ({"tol": "x"}, "coordination.tol"),
    ({"bogus": 1}, "coordination.bogus"),
    ({"linear_solver": "ma57"}, "coordination.linear_solver"),
    ({"linear_solver": 1}, "coordination.linear_solver"),
    ({"max_iter": True}, "coordination.max_iter"),
    ({"warm_start_bound_push": 0.0}, "coordination.warm_start_bound_push"),
    ({"warm_start_bound_push": 0.7}, "coordination.warm_start_bound_push"),
])
def test_run_step_options_are_checked(three_bus, options, path):
    with pytest.raises(InputError) as info:
        _core.run_step(three_bus.handle, **options)
    assert info.value.path == path
