"""The closed loop on StepSession: the work per step (power flows, model-structure builds)
counted by the core, and a session step equal to the one-off run_step on the same case."""
from __future__ import annotations

import numpy as np
import pytest

import dercoord
from dercoord import _core
from dercoord.loop import step_case_dict

@pytest.fixture(scope="module")
def controlled(rural1_day):
    scenario, _, _, _, controlled_run = rural1_day
    return scenario, controlled_run


def test_an_uncoordinated_step_solves_one_power_flow_and_builds_nothing(controlled):
    steps = controlled[1].steps
    quiet = steps[~steps["coordinated"].astype(bool)]
    assert len(quiet) > 0
    assert (quiet["power_flow_solves"] == 1).all()
    assert (quiet["structure_builds"] == 0).all()


def test_a_coordinated_step_solves_r_plus_one_power_flows(controlled):
    steps = controlled[1].steps
    coordinated = steps[steps["coordinated"].astype(bool)]
    assert len(coordinated) > 0
    # One at the schedules, one re-check after each of the R solves.
    np.testing.assert_array_equal(coordinated["power_flow_solves"], coordinated["rounds"] + 1)


def test_one_structure_build_per_device_layout(controlled):
    scenario, run = controlled
    steps = run.steps[run.steps["coordinated"].astype(bool)]
    hh = run.households
    layouts = set()
    for k in steps["step"]:
        # The model's device layout: which EVs charge and which PVs produce (>= 1 mW).
        layouts.add((tuple(hh["ev_p_sched_kw"][k] > 1e-6), tuple(hh["pv_p_fore_kw"][k] > 1e-6)))
    builds = int(steps["structure_builds"].sum())
    assert 1 <= builds <= len(layouts)
    assert builds < len(steps)  # kept between steps, not rebuilt every time


def test_a_session_step_equals_the_one_off_step_of_the_same_case(controlled):
    scenario, run = controlled
    k = int(np.flatnonzero(run.steps["coordinated"].to_numpy(bool))[0])
    plan = {name: run.households[name][k] for name in run.households}
    t, t_max = int(run.steps["t"].iloc[k]), 96
    plan.update(t=t, t_max=t_max)
    one_off = dercoord.run_step(step_case_dict(scenario, plan))
    session = _core.StepSession(scenario.case.handle)
    stepped = session.step(p_load_kw=plan["p_load_kw"], q_load_kvar=plan["q_load_kvar"],
                           pv_p_fore_kw=plan["pv_p_fore_kw"], ev_p_sched_kw=plan["ev_p_sched_kw"],
                           ev_soc=plan["ev_soc"], hp_p_set_kw=plan["hp_p_sched_kw"],
                           hp_temp_dev_degc=plan["hp_temp_dev_degc"], t=t, t_max=t_max)
    assert stepped.coordinated and one_off["coordinated"]
    assert stepped.status == _core.SolveStatus.solved
    assert stepped.objective.total_eur_per_h == pytest.approx(
        one_off["objective_eur_per_h"]["total"], rel=1e-12, abs=1e-12)
    ids = scenario.household_ids
    for mine, theirs in (("p_ev_kw", "p_ev_kw"), ("p_hp_kw", "p_hp_kw"), ("q_pv_kvar", "q_pv_kvar")):
        expected = np.array([one_off["households"][int(i)][theirs] for i in ids])
        np.testing.assert_allclose(getattr(stepped, mine), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(stepped.vm_pu_after, one_off["vm_pu_after"], rtol=0, atol=1e-12)


def test_session_inputs_of_the_wrong_length_name_the_array(controlled):
    scenario, _ = controlled
    session = _core.StepSession(scenario.case.handle)
    n = session.n_households
    arrays = {name: np.zeros(n) for name in ("p_load_kw", "q_load_kvar", "pv_p_fore_kw",
                                             "ev_p_sched_kw", "ev_soc", "hp_p_set_kw",
                                             "hp_temp_dev_degc")}
    arrays["ev_soc"] = np.zeros(n + 1)
    with pytest.raises(dercoord.InputError) as info:
        session.step(**arrays, t=1, t_max=96)
    assert info.value.path == "step_inputs.ev_soc"


def test_tolerances_and_cost_defaults_come_from_the_core():
    from dercoord import cost_terms, kpis
    assert kpis.VOLTAGE_TOL_PU == _core.defaults()["coordination"]["recheck_tol_vm_pu"] == 1e-6
    assert cost_terms.C_LOSS_EUR_PER_MWH == _core.defaults()["costs"]["c_loss"] == 32.0
