"""The closed loop on a small SimBench grid at 100 % PV / EV / heat-pump penetration.

1-LV-rural1--2-sw (13 households) is stiff: at 100 % penetration its worst winter day stays
above 1.003 pu and below 57 % loading. Its limits are tightened (v_min 1.006 pu, loading 50 %)
so that the uncontrolled day violates both, and the controlled day must then show, in the power
flow of what was implemented: no violation at any step, every EV full at departure, every tank
within its 5 degC band. The run takes ~10 s.
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from dercoord.kpis import window_kpis
from dercoord.errors import InputError
from dercoord.loop import LoopOptions, Window, run_window, step_case_dict
from dercoord.results import write_results

from conftest import RURAL1_LIMITS as LIMITS


@pytest.fixture(scope="module")
def day(rural1_day):
    scenario, scan, _, uncontrolled, controlled = rural1_day
    return scenario, scan, uncontrolled, controlled


def test_scenario_has_every_device_in_every_household(day):
    scenario = day[0]
    households = scenario.case.data["households"]
    assert len(households) == 13
    assert all({"pv", "ev", "hp"} <= set(h) for h in households)
    assert scenario.pv_p_fore_kw.max() <= 4.5
    assert (scenario.hp_p_profile_kw <= scenario.hp_p_max_kw + 1e-12).all()
    yearly_heat_kwh = scenario.hp_p_profile_kw.sum(axis=0) * 0.25 * scenario.params.hp_cop
    assert yearly_heat_kwh == pytest.approx(scenario.params.hp_annual_heat_kwh)


def test_window_is_a_winter_day_from_eight(day):
    scenario, _, _, controlled = day
    start = controlled.time_index[0]
    assert start.month in (12, 1, 2) and start.hour == 8 and len(controlled.time_index) == 96


def test_without_control_the_day_violates_the_limits(day):
    grid = window_kpis(day[2])["grid"]
    assert grid["under_voltage_steps"] > 0
    assert grid["overloading_steps"] > 0


def test_with_control_no_violation_and_users_satisfied(day):
    scenario, _, _, controlled = day
    kpis = window_kpis(controlled)
    assert len(controlled.steps) == 96  # every step recorded
    assert kpis["coordination"]["coordinated_steps"] > 0
    assert kpis["grid"]["violating_steps"] == 0
    assert kpis["grid"]["min_vm_pu"] >= LIMITS["v_min_pu"] - 1e-6
    assert kpis["grid"]["max_loading_percent"] <= LIMITS["loading_max_percent"] + 1e-4
    assert kpis["grid"]["not_converged_steps"] == 0
    assert kpis["devices"]["evs_full_at_departure"] == kpis["devices"]["ev_sessions"] == 13
    assert kpis["devices"]["tank_max_abs_dev_degc"] <= 5.0
    assert kpis["devices"]["ev_energy_delivered_kwh"] == pytest.approx(13 * 7.5, abs=1e-4)


def test_reported_state_is_the_power_flow_of_the_set_points(day):
    scenario, _, _, controlled = day
    k = int(np.flatnonzero(controlled.steps["coordinated"].to_numpy())[0])
    hh = controlled.households
    p_kw = hh["pv_p_kw"][k] - hh["p_load_kw"][k] - hh["ev_p_kw"][k] - hh["hp_p_kw"][k]
    q_kvar = hh["pv_q_kvar"][k] + hh["ev_q_kvar"][k] - hh["hp_q_kvar"][k] - hh["q_load_kvar"][k]
    pf = scenario.case.handle.power_flow(scenario.node_matrix(p_kw), scenario.node_matrix(q_kvar))
    np.testing.assert_allclose(controlled.vm_pu[k], pf.vm_pu, atol=1e-12)


def test_recorded_series_are_the_scenarios_rows_and_read_only(day):
    scenario, _, _, controlled = day
    rows = controlled.window.rows
    hh = controlled.households
    np.testing.assert_array_equal(hh["p_load_kw"], scenario.base_p_kw[rows])
    np.testing.assert_array_equal(hh["q_load_actual_kvar"], scenario.actual_of("base_q_kvar")[rows])
    np.testing.assert_array_equal(hh["hp_p_profile_kw"], scenario.hp_p_profile_kw[rows])
    before = scenario.base_p_kw[rows.start, 0]
    with pytest.raises(ValueError, match="read-only"):
        hh["p_load_kw"][0, 0] = before + 1.0
    assert scenario.base_p_kw[rows.start, 0] == before
    # What the loop computed is its own, writable array.
    assert hh["ev_p_kw"].flags.writeable and hh["ev_p_kw"].shape == hh["p_load_kw"].shape


@pytest.mark.parametrize("start, n_steps", [(-1, 10), (0, 0), (None, 1)])
def test_a_window_outside_the_scenario_is_refused_by_name(day, start, n_steps):
    scenario = day[0]
    start = scenario.n_steps if start is None else start
    with pytest.raises(InputError, match=r"^window: steps .* are not within the scenario's "
                                         rf"{scenario.n_steps} steps") as caught:
        run_window(scenario, Window(start, n_steps), LoopOptions(progress=False))
    assert caught.value.path == "window"


def test_step_case_is_valid_json_case(day):
    scenario, _, _, controlled = day
    plan = {name: controlled.households[name][50] for name in controlled.households}
    data = step_case_dict(scenario, {**plan, "t": 51, "t_max": 96})
    assert data["step"] == {"t": 51, "t_max": 96}
    assert json.loads(json.dumps(data))["households"][0]["ev"]["s_kva"] == 3.68


def test_results_folder(day, tmp_path):
    _, _, uncontrolled, controlled = day
    paths = write_results(uncontrolled, controlled, tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["controlled"]["grid"]["violating_steps"] == 0
    assert (tmp_path / "households_controlled.csv").exists() and len(paths) == 9


def test_coordinated_steps_start_from_the_previous_one(day):
    scenario, scan, _, controlled = day
    steps = controlled.steps[controlled.steps["coordinated"]]
    assert steps["warm_start"].iloc[0] == "none"
    assert (steps["warm_start"].iloc[1:] == "used").all()
    cold = run_window(scenario, controlled.window,
                      LoopOptions(control=True, progress=False, warm_start=False))
    cold_steps = cold.steps[cold.steps["coordinated"]]
    assert (cold_steps["warm_start"] == "none").all()
    assert window_kpis(cold)["grid"]["violating_steps"] == 0
    # Same decisions to the solver's tolerance (the states then drift apart by as little).
    np.testing.assert_allclose(steps["objective_eur_per_h"].to_numpy(),
                               cold_steps["objective_eur_per_h"].to_numpy(), rtol=1e-3)


def test_warm_starts_save_line_search_iterations(day):
    """With Ipopt's line search a warm start saves iterations (measured on this day: 218
    against 252). Mehrotra's cold start is already about as good (211 warm against 198 cold
    here, 4,339 against 4,600 over 14 January days of the default grid; docs/coordination.md,
    "Barrier method"), so that is not asserted for the default."""
    scenario, _, _, controlled = day
    case = scenario.case.with_changes(
        coordination=dict(scenario.case.data.get("coordination", {}), mehrotra=False))
    line_search = dataclasses.replace(scenario, case=case)
    runs = {warm: run_window(line_search, controlled.window,
                             LoopOptions(control=True, progress=False, warm_start=warm))
            for warm in (True, False)}
    iterations = {warm: r.steps.loc[r.steps["coordinated"], "iterations"].sum()
                  for warm, r in runs.items()}
    assert iterations[True] < iterations[False]
