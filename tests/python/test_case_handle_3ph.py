"""The unbalanced power flow through CaseHandle (the binding contract the pandas frames use):
shapes and types of every attribute, the scheduled phase injections, the balanced answer on a
balanced case, sweep = newton, the batch against single solves, errors naming the argument, and
the real-time step refusing an unbalanced case."""
import json
from pathlib import Path

import numpy as np
import pytest

import dercoord
from dercoord import _core
from dercoord.case import Case
from dercoord.errors import InputError

CASES = Path(__file__).resolve().parents[1] / "data" / "cases"


@pytest.fixture(scope="module")
def unbalanced():
    return Case.load(CASES / "three_bus_unbalanced" / "case.json")


def test_single_solve_has_the_contracted_attributes(unbalanced):
    h = unbalanced.handle
    assert h.phase_model == "unbalanced"
    r = h.power_flow_3ph()
    assert r.status == "converged" and r.converged is True
    assert isinstance(r.iterations, int) and r.iterations > 0
    assert r.method == "sweep" and "radial" in r.method_reason
    n, nl, nt = h.n_nodes, h.n_lines, h.n_transformers
    for name in ("vm_pu", "va_deg"):
        assert getattr(r, name).shape == (n, 3)
    assert r.vuf_percent.shape == (n,)
    for prefix, rows in (("line_", nl), ("trafo_", nt)):
        for name in ("i_from_a", "i_to_a", "p_from_kw", "q_from_kvar", "p_to_kw", "q_to_kvar",
                     "loading_percent"):
            a = getattr(r, prefix + name)
            assert a.shape == (rows, 3) and a.dtype == np.float64 and not a.flags.writeable
    assert all(isinstance(getattr(r, k), float) for k in ("losses_kw", "p_slack_kw", "q_slack_kvar"))
    p, q = h.scheduled_injections_3ph()
    assert p.shape == q.shape == (n, 3)
    # The source supplies the loads and the losses.
    assert r.p_slack_kw == pytest.approx(-p[1:].sum() + r.losses_kw, abs=1e-8)
    assert r.vuf_percent[1:].max() > 0.05  # single-phase loads unbalance the feeder


def test_scheduled_phase_injections_put_each_device_on_its_phase(unbalanced):
    p, _ = unbalanced.handle.scheduled_injections_3ph()
    # Node 3 (position 2): 2.5 kW load on a, 3.2 kW PV over abc, 7.4 kW EV on b.
    np.testing.assert_allclose(p[2], [-2.5 + 3.2 / 3, 3.2 / 3 - 7.4, 3.2 / 3], atol=1e-12)
    # Node 4: 1.8 kW load and a 2.5 kW heat pump on c, 3 kW balanced.
    np.testing.assert_allclose(p[3], [-1.0, -1.0, -1.0 - 1.8 - 2.5], atol=1e-12)
    pb, _ = unbalanced.handle.scheduled_injections()
    np.testing.assert_allclose(p.sum(axis=1), pb, atol=1e-12)


def test_sweep_equals_newton_and_violations_carry_a_phase(unbalanced):
    data = json.loads(json.dumps(unbalanced.data))
    data["limits"]["vuf_max_percent"] = 0.1
    data["limits"]["v_min_pu"] = 1.01
    h = Case.from_dict(data).handle
    s = h.power_flow_3ph(method="sweep")
    n = h.power_flow_3ph(method="newton", tol_pu=1e-12)
    assert n.method == "newton"
    np.testing.assert_allclose(s.vm_pu, n.vm_pu, atol=1e-9)
    np.testing.assert_allclose(s.line_i_to_a, n.line_i_to_a, atol=1e-6)
    kinds = {(v["kind"], v["phase"]) for v in s.violations}
    assert ("unbalance", None) in kinds
    assert any(k == "under_voltage" and ph in ("a", "b", "c") for k, ph in kinds)
    assert set(s.violations[0]) == {"kind", "element", "id", "phase", "value", "limit"}


def test_a_balanced_case_gives_the_balanced_answer():
    h = Case.load(CASES / "three_bus" / "case.json").handle
    assert h.phase_model == "balanced"
    b = h.power_flow()
    r = h.power_flow_3ph()
    np.testing.assert_allclose(r.vm_pu, np.repeat(b.vm_pu[:, None], 3, axis=1), atol=1e-9)
    np.testing.assert_allclose(r.va_deg[:, 0], b.va_deg, atol=1e-7)
    np.testing.assert_allclose(r.line_loading_percent[:, 0], b.loading_percent[:h.n_lines], atol=1e-6)
    assert r.losses_kw == pytest.approx(b.losses_kw, abs=1e-7)


def test_batch_equals_single_solves(unbalanced):
    h = unbalanced.handle
    p, q = h.scheduled_injections_3ph()
    scales = np.array([0.5, 1.0, 2.0])
    batch = h.power_flow_3ph_batch(p[None] * scales[:, None, None], q[None] * scales[:, None, None])
    assert batch.status == ["converged"] * 3 and batch.n_not_converged == 0
    assert batch.vm_pu.shape == (3, h.n_nodes, 3)
    assert batch.vuf_percent.shape == (3, h.n_nodes)
    assert batch.line_loading_percent.shape == (3, h.n_lines, 3)
    assert batch.trafo_loading_percent.shape == (3, h.n_transformers, 3)
    assert batch.losses_kw.shape == (3,)
    for t, k in enumerate(scales):
        r = h.power_flow_3ph(p * k, q * k)
        np.testing.assert_allclose(batch.vm_pu[t], r.vm_pu, atol=1e-9)
        np.testing.assert_allclose(batch.trafo_loading_percent[t], r.trafo_loading_percent, atol=1e-6)


def test_bad_arguments_name_the_argument(unbalanced):
    h = unbalanced.handle
    with pytest.raises(InputError) as e:
        h.power_flow_3ph(np.zeros(h.n_nodes))
    assert e.value.path == "p_kw" and "(nodes, 3)" in str(e.value)
    with pytest.raises(InputError) as e:
        h.power_flow_3ph_batch(np.zeros((2, h.n_nodes, 3)), np.zeros((3, h.n_nodes, 3)))
    assert e.value.path == "q_kvar"
    with pytest.raises(InputError) as e:
        h.power_flow_3ph(method="gauss")
    assert e.value.path == "power_flow.method"


def test_the_real_time_step_judges_an_unbalanced_case_per_phase(unbalanced):
    """The step's before-state is the unbalanced power flow at the schedules
    (dercoord.power_flow, the same engine through another entry point; 1e-12 pu), its
    extremes over every phase, its VUF the largest node's."""
    step = dercoord.run_step(unbalanced)
    pf = dercoord.power_flow(unbalanced)
    assert step["phase_model"] == "unbalanced" and not step["coordinated"]
    vm = pf.vm_pu
    assert step["vm_pu_before"].shape == vm.shape == (4, 3)
    assert np.abs(step["vm_pu_before"] - vm).max() < 1e-12
    assert abs(step["before"]["vm_min_pu"] - vm[1:].min()) < 1e-12  # node 1 is the slack
    assert abs(step["before"]["vuf_max_percent"] - pf.vuf_percent[1:].max()) < 1e-12


def test_the_unbalance_limit_is_in_the_limits_only_when_set(unbalanced):
    assert unbalanced.handle.limits["vuf_max_percent"] == 2.0
    assert "vuf_max_percent" not in Case.load(CASES / "three_bus" / "case.json").handle.limits


@pytest.mark.parametrize("name", ["three_bus", "three_bus_unbalanced"])
def test_power_flow_uses_the_cases_own_options_unless_given(name):
    """dercoord.power_flow / power_flow_batch without tol_pu / max_iter take the case's
    power_flow options (here one iteration: not converged), keywords override them."""
    data = json.loads((CASES / name / "case.json").read_text())
    data["power_flow"] = {"max_iter": 1}
    case = Case.from_dict(data)
    capped = dercoord.power_flow(case)
    assert not capped.converged and capped.iterations == 1
    assert dercoord.power_flow(case, max_iter=100).converged
    p, q = (case.handle.scheduled_injections_3ph() if name.endswith("unbalanced")
            else case.handle.scheduled_injections())
    batch = dercoord.power_flow_batch(case, np.stack([p, p]), np.stack([q, q]))
    assert batch.n_not_converged >= 1
    assert dercoord.power_flow_batch(case, np.stack([p, p]), np.stack([q, q]),
                                     max_iter=100).n_not_converged == 0
