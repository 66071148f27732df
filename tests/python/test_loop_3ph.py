"""The closed loop judged on the three-phase grid (LoopOptions.phased_case).

Grid: 1-LV-rural1--2-sw (13 households, 100 % PV / EV / heat pumps) with the tightened limits
of the loop tests, phases dealt round robin (base loads, PV and EV chargers single-phase on
their household's phase, heat pumps three-phase). References, none of them the loop's own
arithmetic:

- uncontrolled: the unbalanced year scan (``year_scan(phased_case=...)``, one batched power
  flow of the core's per-phase injections) on the same day;
- every recorded three-phase state: the loop's set-points written into the phased case dict
  (base loads, PV / EV / heat-pump powers and reactive powers as the devices' schedules) and
  solved by ``dercoord.power_flow``, which places each device on its phase from the case dict;
- the KPI counts: recounted from that power flow's own violation list.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest

import dercoord
from dercoord.kpis import grid_kpis, kpi_rows
from dercoord.loop import LoopOptions, run_window
from dercoord.phasing import assign_phases
from dercoord.scan import Window, non_slack, worst_winter_window, year_scan
from dercoord.scenario import build_scenario

from conftest import RURAL1, RURAL1_LIMITS

#: Re-check tolerances of the step (a violation is beyond the limit by more than these).
TOL_VM_PU, TOL_LOADING_PERCENT = 1e-6, 1e-4
SHORT_STEPS = 6


@pytest.fixture(scope="module")
def grid(simbench_grid):
    """(scenario, phased case, unbalanced year scan, its worst winter window)."""
    scenario = build_scenario(RURAL1, net=simbench_grid(RURAL1).fresh_net(), limits=RURAL1_LIMITS)
    phased = assign_phases(scenario.case, method="round_robin")
    scan, _ = year_scan(scenario, phased_case=phased)
    return scenario, phased, scan, worst_winter_window(scan, scenario)


@pytest.fixture(scope="module")
def uncontrolled_day(grid):
    scenario, phased, _, window = grid
    return run_window(scenario, window, LoopOptions(control=False, progress=False,
                                                    phased_case=phased))


@pytest.fixture(scope="module")
def short_window(grid, uncontrolled_day):
    """SHORT_STEPS steps from the first step of the day that violates in three phases."""
    _, _, _, window = grid
    first = int(np.flatnonzero(uncontrolled_day.steps["implemented_n_violations"] > 0)[0])
    return Window(window.start_step + first, SHORT_STEPS)


@pytest.fixture(scope="module")
def balanced_decision(grid, short_window):
    scenario, phased, _, _ = grid
    return run_window(scenario, short_window, LoopOptions(
        control=True, progress=False, phased_case=phased, decision="balanced"))


def _reference(phased: dict, run, k: int):
    """dercoord.power_flow of step k's base loads and set-points."""
    hh = run.households
    return _reference_of(phased, hh["p_load_actual_kw"][k], hh["q_load_actual_kvar"][k],
                         {name: hh[name][k] for name in ("pv_p_kw", "pv_q_kvar", "ev_p_kw",
                                                         "ev_q_kvar", "hp_p_kw")})


def _reference_of(phased: dict, p_load_kw, q_load_kvar, setpoints: dict):
    """dercoord.power_flow of base loads and set-points (per household) written into the
    phased case dict as the households' loads and the devices' schedules."""
    data = copy.deepcopy(phased)
    for j, household in enumerate(data["households"]):
        household["p_load_kw"] = float(p_load_kw[j])
        household["q_load_kvar"] = float(q_load_kvar[j])
        pv, ev, hp = household["pv"], household["ev"], household["hp"]
        pv["p_fore_kw"] = float(np.clip(setpoints["pv_p_kw"][j], 0.0, pv["s_kva"]))
        pv["q_sched_kvar"] = float(setpoints["pv_q_kvar"][j])
        ev["p_sched_kw"] = float(np.clip(setpoints["ev_p_kw"][j], 0.0, ev["s_kva"]))
        ev["q_sched_kvar"] = float(setpoints["ev_q_kvar"][j])
        hp["p_set_kw"] = float(np.clip(setpoints["hp_p_kw"][j], 0.0, hp["p_max_kw"]))
    return dercoord.power_flow(data)


def _violating_steps(phased: dict, run) -> dict:
    """Steps with a violation beyond the re-check tolerances, and those per phase, counted on
    the reference power flow's own violation list."""
    per_phase = {p: 0 for p in "abc"}
    total = 0
    for k in range(run.window.n_steps):
        frame = _reference(phased, run, k).violations_frame
        excess = (frame["value"] - frame["limit"]).abs()
        tol = np.where(frame["kind"] == "overloading", TOL_LOADING_PERCENT, TOL_VM_PU)
        frame = frame[excess.to_numpy() > tol]
        total += int(len(frame) > 0)
        for p in "abc":
            per_phase[p] += int((frame["phase"] == p).any())
    return {"violating_steps": total, **{f"violating_steps_phase_{p}": n
                                         for p, n in per_phase.items()}}


def test_uncontrolled_three_phase_day_equals_the_unbalanced_year_scan(grid, uncontrolled_day):
    _, _, scan, window = grid
    loop, ref = uncontrolled_day.steps, scan.steps.iloc[window.rows]
    assert uncontrolled_day.vm_pu.shape[1:] == (uncontrolled_day.scenario.case.handle.n_nodes, 3)
    for ours, theirs, tol in (("min_vm_pu", "min_vm_pu", 1e-9), ("max_vm_pu", "max_vm_pu", 1e-9),
                              ("max_vuf_percent", "max_vuf_percent", 1e-7),
                              ("max_loading_percent", "max_loading_percent", 1e-6),
                              ("losses_kw", "losses_kw", 1e-6)):
        np.testing.assert_allclose(loop[f"implemented_{ours}"].to_numpy(),
                                   ref[theirs].to_numpy(), rtol=0, atol=tol, err_msg=ours)
    # The scan counts without tolerance; no value of this day lies within it of a limit.
    np.testing.assert_array_equal(loop["implemented_n_violations"].to_numpy(),
                                  ref["n_violations"].to_numpy())
    kpis = grid_kpis(uncontrolled_day)
    assert kpis["violating_steps"] == int((ref["n_violations"] > 0).sum()) > 0
    assert kpis["max_vuf_percent"] == pytest.approx(ref["max_vuf_percent"].max(), abs=1e-7)


def test_balanced_decision_is_judged_in_the_unbalanced_power_flow(grid, balanced_decision):
    _, phased, _, _ = grid
    run = balanced_decision
    assert run.three_phase and run.decision == "balanced"
    assert run.steps["coordinated"].sum() > 0      # the check has coordinated set-points to see
    checked = non_slack(run.scenario.case)
    worst = 0.0
    for k in range(run.window.n_steps):
        ref = _reference(phased, run, k)
        worst = max(worst, float(np.abs(run.vm_pu[k] - np.asarray(ref.vm_pu)).max()))
        loading = np.concatenate([np.asarray(ref.line_loading_percent),
                                  np.asarray(ref.trafo_loading_percent)])
        np.testing.assert_allclose(run.loading_percent[k], loading, rtol=0, atol=1e-6)
        np.testing.assert_allclose(run.steps["implemented_max_vuf_percent"].iloc[k],
                                   np.asarray(ref.vuf_percent)[checked].max(), rtol=0,
                                   atol=1e-7)
    assert worst <= 1e-9


def test_violation_kpis_recount_from_the_reference_power_flow(grid, balanced_decision,
                                                              uncontrolled_day):
    _, phased, _, _ = grid
    for run in (balanced_decision,):
        expected = _violating_steps(phased, run)
        kpis = grid_kpis(run)
        assert {key: kpis[key] for key in expected} == expected
    # The balanced decision on this grid leaves violations on phase a (the balanced model sees
    # the sum of the phases): a three-phase judge is needed to see them.
    assert grid_kpis(balanced_decision)["violating_steps_phase_a"] > 0


def test_kpi_table_has_the_phase_rows(balanced_decision, uncontrolled_day):
    rows = {name.strip(): values for name, *values in kpi_rows(uncontrolled_day,
                                                               balanced_decision)}
    kpis = grid_kpis(balanced_decision)
    assert rows["with a violation on phase b"][1] == kpis["violating_steps_phase_b"]
    assert rows["highest voltage unbalance (VUF, %)"][1] == round(kpis["max_vuf_percent"], 3)
    checked = non_slack(balanced_decision.scenario.case)
    assert rows["lowest voltage on phase a (pu)"][1] == round(
        float(balanced_decision.vm_pu[:, checked, 0].min()), 4)


def test_decision_needs_a_phased_case(grid):
    scenario, _, _, window = grid
    with pytest.raises(dercoord.Error, match="decision 'unbalanced' needs a phased_case"):
        run_window(scenario, Window(window.start_step, 1),
                   LoopOptions(progress=False, decision="unbalanced"))
    with pytest.raises(dercoord.Error, match="decision must be 'balanced' or 'unbalanced'"):
        run_window(scenario, Window(window.start_step, 1),
                   LoopOptions(progress=False, phased_case=grid[1], decision="3ph"))


# ------------------------------------------------------------------ study file and command line

VALID = '[grid]\nsimbench = "1-LV-rural1--2-sw"\n'


@pytest.mark.parametrize("text, path, reason", [
    (VALID + '[three_phase]\nphasing = "alternate"\n', "three_phase.phasing", "must be one of"),
    (VALID + '[three_phase]\nphasing = "random"\ndecision = "mixed"\n', "three_phase.decision",
     "must be one of"),
    (VALID + '[three_phase]\nphasing = "random"\nseed = -2\n', "three_phase.seed", "must be >= 0"),
    (VALID + '[three_phase]\nphasing = "random"\nev_three_phase = "yes"\n',
     "three_phase.ev_three_phase", "true or false"),
    (VALID + '[three_phase]\ndecision = "balanced"\n', "three_phase.decision",
     "needs three_phase.phasing"),
    (VALID + '[three_phase]\nphasing = "random"\nphases = 3\n', "three_phase.phases",
     "unknown key"),
])
def test_three_phase_study_file_errors_name_the_key(tmp_path, text, path, reason):
    from dercoord.study_file import read_study

    study = tmp_path / "study.toml"
    study.write_text(text)
    with pytest.raises(dercoord.InputError) as info:
        read_study(study)
    assert info.value.path == path and reason in str(info.value)


def test_three_phase_study_file_section_gives_the_phasing(tmp_path):
    from dercoord.study_file import read_study

    study = tmp_path / "study.toml"
    study.write_text(VALID + '[three_phase]\nphasing = "random"\nseed = 4\ndecision = "balanced"\n'
                     'ev_three_phase = true\n')
    options = read_study(study).three_phase
    assert (options.phasing, options.seed, options.decision, options.ev, options.pv,
            options.hp) == ("random", 4, "balanced", "abc", "single", "abc")
    study.write_text(VALID)
    assert read_study(study).three_phase is None


def test_three_phase_study_checks_its_options():
    bad = dercoord.Study(three_phase=dercoord.ThreePhase(phasing="zigzag"))
    with pytest.raises(dercoord.InputError) as info:
        dercoord.simulate(bad, progress=False)
    assert info.value.path == "three_phase.phasing"
    with pytest.raises(dercoord.InputError) as info:
        dercoord.simulate(dercoord.Study(three_phase=dercoord.ThreePhase()), validate=True,
                          progress=False)
    assert info.value.path == "validate"


def test_three_phase_study_runs_both_loops_on_the_phased_grid(grid, simbench_grid):
    """simulate() with ThreePhase: the phasing of assign_phases, the unbalanced scan's worst
    winter day, both runs judged in three phases (the uncontrolled one equal to the loop's
    own uncontrolled run on that phasing)."""
    scenario, phased, _, window = grid
    study = dercoord.Study.from_simbench(
        RURAL1, net=simbench_grid(RURAL1).fresh_net(), limits=RURAL1_LIMITS, n_steps=4,
        three_phase=dercoord.ThreePhase(decision="balanced"))
    result = dercoord.simulate(study, progress=False)
    assert result.window.start_step == window.start_step
    assert result.controlled.three_phase and result.uncontrolled.three_phase
    assert result.summary()["three_phase"]["phasing"]["counts"] == phased["meta"]["phasing"]["counts"]
    reference = run_window(scenario, Window(window.start_step, 4),
                           LoopOptions(control=False, progress=False, phased_case=phased))
    np.testing.assert_allclose(result.uncontrolled.vm_pu, reference.vm_pu, rtol=0, atol=1e-12)
    assert list(result.voltages().columns[:3]) == [f"{result.scenario.case.handle.node_ids[0]} {p}"
                                                   for p in "abc"]


def _cli(*args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "dercoord.cli", *args], capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize("args, message", [
    (["simulate", "--three-phase", "zigzag"], "invalid choice: 'zigzag'"),
    (["simulate", "--decision", "balanced"], "--decision needs --three-phase"),
    (["simulate", "--three-phase", "random", "--validate"], "cannot be combined with --three-phase"),
    (["simulate", "--three-phase", "random", "--decision", "sum"], "invalid choice: 'sum'"),
])
def test_three_phase_command_line_mistakes_exit_2(args, message):
    done = _cli(*args)
    assert done.returncode == 2
    assert message in done.stderr.strip().splitlines()[-1] and "Traceback" not in done.stderr


def test_three_phase_options_are_in_the_help():
    done = _cli("simulate", "--help")
    assert done.returncode == 0
    text = " ".join(done.stdout.split())
    assert "--three-phase {round_robin,random}" in text and "--decision {unbalanced,balanced}" in text


# ------------------------------------------------------------- deciding on the unbalanced grid


@pytest.fixture(scope="module")
def unbalanced_decision(grid, short_window):
    scenario, phased, _, _ = grid
    return run_window(scenario, short_window, LoopOptions(control=True, progress=False,
                                                          phased_case=phased))


def test_unbalanced_decision_state_is_the_power_flow_of_its_set_points(grid,
                                                                       unbalanced_decision):
    _, phased, _, _ = grid
    run = unbalanced_decision
    assert run.three_phase and run.decision == "unbalanced"
    assert run.steps["coordinated"].sum() > 0
    worst = max(float(np.abs(run.vm_pu[k] - np.asarray(_reference(phased, run, k).vm_pu)).max())
                for k in range(run.window.n_steps))
    assert worst <= 1e-9


def test_unbalanced_decision_violates_only_where_no_set_points_can_help(grid,
                                                                        unbalanced_decision):
    """The KPI counts recount from the reference power flow; every step still violating is
    one where the model reports unmet limits and whose lowest phase voltage is at least that
    of every device off (the base loads alone violate the tightened limit there)."""
    _, phased, _, _ = grid
    run = unbalanced_decision
    expected = _violating_steps(phased, run)
    kpis = grid_kpis(run)
    assert {key: kpis[key] for key in expected} == expected
    steps = run.steps
    violating = np.flatnonzero(steps["implemented_n_violations"].to_numpy() > 0)
    assert expected["violating_steps"] == len(violating) < run.window.n_steps
    hh = run.households
    off = {name: np.zeros(run.scenario.n_households) for name in
           ("pv_p_kw", "pv_q_kvar", "ev_p_kw", "ev_q_kvar", "hp_p_kw")}
    checked = non_slack(run.scenario.case)
    for k in violating:
        assert steps["unmet_limits"].iloc[k] > 0
        base_only = _reference_of(phased, hh["p_load_kw"][k], hh["q_load_kvar"][k], off)
        assert steps["implemented_min_vm_pu"].iloc[k] >= \
            float(np.asarray(base_only.vm_pu)[checked].min()) - 1e-9
    # The uncontrolled steps of this window violate; the coordination clears the others.
    assert (steps["schedule_n_violations"] > 0).all()


def test_the_unbalanced_sessions_states_equal_the_judges(grid, short_window, balanced_decision):
    """The unbalanced session's before-state (control=False) and its implemented_power_flow of
    a balanced session's set-points against the reference power flow of the phased case."""
    from dercoord import _core

    scenario, phased, _, _ = grid
    session = _core.StepSession(dercoord.Case.from_dict(phased).handle)
    run = balanced_decision
    k = int(np.flatnonzero(run.steps["coordinated"].to_numpy())[0])
    hh = run.households
    inputs = dict(p_load_kw=hh["p_load_kw"][k], q_load_kvar=hh["q_load_kvar"][k],
                  pv_p_fore_kw=hh["pv_p_fore_kw"][k], ev_p_sched_kw=hh["ev_p_sched_kw"][k],
                  ev_soc=hh["ev_soc"][k], hp_p_set_kw=hh["hp_p_sched_kw"][k],
                  hp_temp_dev_degc=hh["hp_temp_dev_degc"][k], t=k + 1, t_max=SHORT_STEPS)
    before = session.step(**inputs, control=False)
    np.testing.assert_allclose(np.asarray(before.vm_pu_before), run.vm_pu_schedule[k], rtol=0,
                               atol=1e-9)
    balanced = _core.StepSession(scenario.case.handle).step(**inputs)
    assert balanced.coordinated
    implemented = session.implemented_power_flow(hh["p_load_kw"][k], hh["q_load_kvar"][k],
                                                 balanced)
    ref = _reference_of(phased, hh["p_load_kw"][k], hh["q_load_kvar"][k], {
        "pv_p_kw": balanced.p_pv_kw, "pv_q_kvar": balanced.q_pv_kvar, "ev_p_kw": balanced.p_ev_kw,
        "ev_q_kvar": balanced.q_ev_kvar, "hp_p_kw": balanced.p_hp_kw})
    np.testing.assert_allclose(np.asarray(implemented.vm_pu), np.asarray(ref.vm_pu), rtol=0,
                               atol=1e-9)
    checked = non_slack(scenario.case)
    assert implemented.state.vuf_max_percent == pytest.approx(
        float(np.asarray(ref.vuf_percent)[checked].max()), abs=1e-7)
