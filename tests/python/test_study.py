"""Studies on the user's own grid and data: the study file's errors with their paths, EV session
tables, per-EV departure in the cost, forecast error, the examples run from the command line."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import dercoord
from dercoord import _core
from dercoord.forecast import ForecastModel
from dercoord.devices import EvFleet
from dercoord.sessions import check_session_table, sessions_from_table
from dercoord.study_file import read_study

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"

VALID = """
[grid]
simbench = "1-LV-rural1--2-sw"
"""


def study_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "study.toml"
    path.write_text(textwrap.dedent(text))
    return path


@pytest.mark.parametrize("text, path, reason", [
    ("colour = 1\n" + VALID, "colour", "unknown key"),
    (VALID + "colour = 1\n", "grid.colour", "unknown key"),
    (VALID + "[gird]\nx = 1\n", "gird", "unknown section"),
    (VALID + "[devices.ev]\ncharger_kwh = 11.0\n", "devices.ev.charger_kwh", "unknown key"),
    (VALID + "[devices.car]\nkw = 11.0\n", "devices.car", "unknown section"),
    ("[grid]\n", "grid", "exactly one of"),
    (VALID + 'pandapower = "net.json"\n', "grid", "exactly one of"),
    ('[grid]\npandapower = "net.json"\n', "profiles.load_p", "required with grid.pandapower"),
    (VALID + "[devices.pv]\npenetration = 1.5\n", "devices.pv.penetration", "must be <= 1"),
    (VALID + "[devices.ev]\ncharger_kw = 0\n", "devices.ev.charger_kw", "must be > 0"),
    (VALID + '[devices.ev]\ncharger_kw = "fast"\n', "devices.ev.charger_kw", "must be a number"),
    (VALID + "[devices.hp]\ncop = nan\n", "devices.hp.cop", "must be finite"),
    (VALID + "[time]\nsteps = 0\n", "time.steps", "must be >= 1"),
    (VALID + "[time]\nsteps = 1.5\n", "time.steps", "must be an integer"),
    (VALID + '[time]\nday = "2016-13-01"\n', "time.day", "not a date"),
    (VALID + "[time]\nstep_minutes = 5\n", "time.step_minutes", "must be >= 15"),
    (VALID + "[time]\nstart_hour = 24\n", "time.start_hour", "must be <= 23.75"),
    (VALID + "[limits]\nv_min_pu = 1.2\n", "limits.v_min_pu", "must be below limits.v_max_pu"),
    (VALID + "[costs]\nc_pv = -1\n", "costs.c_pv", "must be >= 0"),
    (VALID + '[forecast]\nmethod = "magic"\n', "forecast.method", "must be one of"),
    (VALID + "[forecast]\nerror = -0.1\n", "forecast.error", "must be >= 0"),
    (VALID + '[coordination]\nlinear_solver = "pardiso"\n', "coordination.linear_solver",
     "must be one of"),
    (VALID + '[coordination]\nwarm_start = "yes"\n', "coordination.warm_start", "true or false"),
    (VALID + "[margin]\nvm_pu = -0.01\n", "margin.vm_pu", "must be >= 0"),
    (VALID + "[output]\nfigures = 1\n", "output.figures", "true or false"),
    ("seed = -1\n" + VALID, "seed", "must be >= 0"),
    ("devices = 3\n" + VALID, "devices", "must be a table"),
    (VALID + '[ev_sessions]\ntable = "missing.csv"\n', None, "no such file"),
    (VALID + "[grid\n", None, "not a valid TOML file"),
])
def test_study_file_errors_name_the_key(tmp_path, text, path, reason):
    with pytest.raises(dercoord.InputError) as info:
        read_study(study_file(tmp_path, text))
    if path is not None:
        assert info.value.path == path
    assert reason in str(info.value)


def test_study_file_defaults_are_the_case_study(tmp_path):
    study = read_study(study_file(tmp_path, VALID))
    assert study.grid == "1-LV-rural1--2-sw" and study.n_steps == 96
    assert study.params == dercoord.ScenarioParameters(seed=0)
    assert study.forecast.is_perfect and study.source["sha256"]


def test_profile_files_are_checked(tmp_path):
    net = ROOT / "examples" / "kerber_dorfnetz" / "grid.json"
    bad = tmp_path / "loads.csv"
    bad.write_text("time,zero,1\n2016-01-01 00:00,1,2\n2016-01-01 00:15,1,2\n")
    text = f'[grid]\npandapower = "{net}"\n[profiles]\nload_p = "{bad}"\n'
    with pytest.raises(dercoord.InputError, match="pandapower load indices"):
        read_study(study_file(tmp_path, text))
    bad.write_text("time,0,1\n2016-01-01 00:00,1,2\n2016-01-01 00:20,1,2\n")
    with pytest.raises(dercoord.InputError, match="15-minute"):
        read_study(study_file(tmp_path, text))


# ------------------------------------------------------------------------------ EV sessions


def session_table(rows) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=["household", "arrival", "departure", "energy_kwh"])


def test_sessions_several_per_ev_and_overnight():
    start = pd.Timestamp("2016-01-20 08:00")
    table = check_session_table(session_table([
        (7, "2016-01-20 09:00", "2016-01-20 10:00", 1.0),      # morning
        (7, "2016-01-20 18:00", "2016-01-21 07:00", 5.0),      # overnight
        (9, "2016-01-20 12:00", "2016-01-20 13:00", 0.5),
    ]))
    sessions = sessions_from_table(table, [7, 9], start, 96, 0.25, 3.68, 0.9)
    assert sessions.n_sessions == 3
    np.testing.assert_array_equal(sessions.arrival_step[:, 0], [4, 40])
    np.testing.assert_array_equal(sessions.departure_step[:, 0], [8, 92])
    assert not sessions.exists[1, 1]  # household 9 has one session only
    fleet = EvFleet(sessions, 0.25)
    plugged = np.array([fleet.plugged_in(k) for k in range(96)])
    assert plugged[:, 0].sum() == 4 + 52 and plugged[:, 1].sum() == 4
    # Each session's own departure goes to the cost term while it is plugged in.
    assert fleet.departure_step_at(5)[0] == 8 and fleet.departure_step_at(50)[0] == 92
    assert fleet.departure_step_at(20)[0] == 0  # between sessions
    for k in range(96):
        fleet.apply(k, fleet.schedule_kw(k))
    assert fleet.full_at_departure().all()
    np.testing.assert_allclose(fleet.delivered_kwh[fleet.sessions.exists], [1.0, 0.5, 5.0])


@pytest.mark.parametrize("rows, path", [
    ([(1, "2016-01-20 10:00", "2016-01-20 09:00", 1.0)], "ev_sessions[0].departure"),
    ([(1, "2016-01-20 10:00", "2016-01-20 12:00", -1.0)], "ev_sessions[0].energy_kwh"),
    ([(1, "2016-01-20 10:00", "2016-01-20 12:00", 1.0),
      (1, "2016-01-20 11:00", "2016-01-20 13:00", 1.0)], "ev_sessions[1].arrival"),
])
def test_bad_sessions_are_refused_naming_the_row(rows, path):
    with pytest.raises(dercoord.InputError) as info:
        check_session_table(session_table(rows))
    assert info.value.path == path


def test_unknown_household_in_sessions_is_refused():
    table = check_session_table(session_table([(99, "2016-01-20 09:00", "2016-01-20 10:00", 1.0)]))
    with pytest.raises(dercoord.InputError, match="unknown household id 99"):
        sessions_from_table(table, [1, 2], pd.Timestamp("2016-01-20"), 96, 0.25, 3.68, 0.9)


# ---------------------------------------------------------------------- per-EV departure


def two_ev_case(departures):
    """Two identical EVs behind a 100 A line that overloads with both: which one is curtailed
    depends only on their departures (c_ev = c0 (1 - SoC) / (T_dep - t + 1))."""
    households = []
    for hid, departure in zip((1, 2), departures):
        ev = {"s_kva": 11.0, "p_sched_kw": 11.0, "soc": 0.2, "pf_min": 1.0}
        if departure:
            ev["departure_step"] = departure
        households.append({"id": hid, "node": 1, "p_load_kw": 27.0, "ev": ev})
    return {"format": "dercoord-case", "version": 1,
            "nodes": [{"id": 0, "vn_kv": 0.4}, {"id": 1, "vn_kv": 0.4}],
            "lines": [{"id": 10, "from_node": 0, "to_node": 1, "r_ohm": 0.1, "x_ohm": 0.05,
                       "i_max_a": 100.0}],
            "slack": {"node": 0}, "households": households, "step": {"t": 10, "t_max": 96}}


def test_the_ev_leaving_later_is_curtailed_first():
    soon_first = dercoord.run_step(two_ev_case([12, 40]))
    assert soon_first["coordinated"]
    curtailed = {i: h["p_ev_dn_kw"] for i, h in soon_first["households"].items()}
    assert curtailed[2] > 1.0 and curtailed[1] < 1e-6
    swapped = dercoord.run_step(two_ev_case([40, 12]))
    curtailed = {i: h["p_ev_dn_kw"] for i, h in swapped["households"].items()}
    assert curtailed[1] > 1.0 and curtailed[2] < 1e-6


def test_departure_weights_follow_the_formula():
    # Household 2 leaves at 40: c_ev = 1440 x 0.8 / (40 - 10 + 1); its EV part of the
    # objective is that weight times its curtailment (EUR/MWh x MW = EUR/h).
    step = dercoord.run_step(two_ev_case([12, 40]))
    weight = 1440.0 * 0.8 / 31.0
    assert weight == pytest.approx(_core.cost_ev(0.2, 10, 40))
    expected = weight * step["households"][2]["p_ev_dn_kw"] / 1000.0
    assert step["objective_eur_per_h"]["ev"] == pytest.approx(expected, rel=1e-6)


# ---------------------------------------------------------------------- forecast error


@pytest.fixture(scope="module")
def rural1_study(simbench_grid):
    from conftest import RURAL1, RURAL1_LIMITS

    return dercoord.Study.from_simbench(RURAL1, net=simbench_grid(RURAL1).fresh_net(),
                                        limits=RURAL1_LIMITS)


def test_zero_forecast_error_equals_the_forecast_only_run_exactly(rural1_study):
    import dataclasses

    perfect = dercoord.simulate(rural1_study, progress=False)
    noisy0 = dercoord.simulate(dataclasses.replace(
        rural1_study, forecast=ForecastModel("noisy", 0.0, seed=5)), progress=False)
    assert noisy0.scenario.actual is not None  # the noisy path ran, with forecasts = actuals
    for name in perfect.controlled.households:
        np.testing.assert_array_equal(noisy0.controlled.households[name],
                                      perfect.controlled.households[name], err_msg=name)
    np.testing.assert_array_equal(noisy0.controlled.vm_pu, perfect.controlled.vm_pu)
    from dercoord.kpis import window_kpis

    for run in ("uncontrolled", "controlled"):  # the same KPIs, value for value (not timings)
        a, b = window_kpis(noisy0.run(run)), window_kpis(perfect.run(run))
        assert a["grid"] == b["grid"] and a["devices"] == b["devices"]


def test_forecast_error_shows_in_the_implemented_state(rural1_study):
    import dataclasses

    run = dercoord.simulate(dataclasses.replace(
        rural1_study, forecast=ForecastModel("noisy", 0.2, seed=1)), progress=False)
    hh = run.controlled.households
    assert not np.array_equal(hh["p_load_kw"], hh["p_load_actual_kw"])
    # The implemented grid state is the actual one: recompute it from the actual loads.
    k = int(np.flatnonzero(run.controlled.steps["coordinated"].to_numpy(bool))[0])
    p = hh["pv_p_kw"][k] - hh["p_load_actual_kw"][k] - hh["ev_p_kw"][k] - hh["hp_p_kw"][k]
    q = hh["pv_q_kvar"][k] + hh["ev_q_kvar"][k] - hh["hp_q_kvar"][k] - hh["q_load_actual_kvar"][k]
    scenario = run.scenario
    pf = scenario.case.handle.power_flow(scenario.node_matrix(p), scenario.node_matrix(q))
    np.testing.assert_allclose(run.controlled.vm_pu[k], pf.vm_pu, atol=1e-12)
    summary = run.summary()
    assert summary["forecast"] == {"method": "noisy", "error": 0.2, "seed": 1}
    assert "violating_steps_from_forecast_error" in summary["controlled"]["grid"]


def test_python_api_frames_carry_ids_names_and_load_indices(rural1_study, tmp_path):
    result = dercoord.simulate(rural1_study, progress=False)
    frame = result.households("controlled")
    assert {"household_id", "name", "node", "pandapower_load"} <= set(frame.columns)
    assert (frame["household_id"] == frame["pandapower_load"]).all()
    # Set-points within 1e-6 kW of 0 or of their schedule are reported as exactly that.
    ev = frame["ev_p_kw"].to_numpy()
    sched = frame["ev_p_sched_kw"].to_numpy()
    assert not ((np.abs(ev) > 0) & (np.abs(ev) <= 1e-6)).any()
    assert not ((np.abs(ev - sched) > 0) & (np.abs(ev - sched) <= 1e-6)).any()
    paths = dercoord.write(result, tmp_path / "out", figures=False)
    assert any(p.suffix == ".parquet" for p in paths)
    back = pd.read_parquet(tmp_path / "out" / "households_controlled.parquet")
    assert len(back) == len(frame)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["dercoord_version"] == dercoord.__version__
    assert summary["started_at"] <= summary["finished_at"]


def test_write_replaces_an_existing_folder_whole(rural1_study, tmp_path):
    result = dercoord.simulate(rural1_study, progress=False)
    out = tmp_path / "out"
    out.mkdir()
    (out / "stale.csv").write_text("from an older run\n")
    dercoord.write(result, out, figures=False, parquet=False)
    assert not (out / "stale.csv").exists() and (out / "summary.json").exists()
    assert not list(tmp_path.glob(".out.*"))  # no temporary folder left


def test_an_interrupted_write_leaves_the_folder_as_it_was(tmp_path):
    from dercoord.results import write_folder

    out = tmp_path / "out"
    write_folder(out, lambda folder: [(folder / "summary.json").write_text("old") and
                                      folder / "summary.json"])

    def interrupted(folder):
        (folder / "summary.json").write_text("new, half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_folder(out, interrupted)
    assert (out / "summary.json").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # nothing half-written beside


# ------------------------------------------------------------------------- the examples


def run_cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "dercoord.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize("example", ["kerber_dorfnetz", "simbench_rural2"])
def test_examples_run_from_the_command_line_and_repeat(example, tmp_path):
    kpis = []
    for attempt in range(2):
        out = tmp_path / f"run{attempt}"
        done = run_cli("-q", "simulate", "--study", str(EXAMPLES / example / "study.toml"),
                       "--out", str(out), "--no-figures")
        assert done.returncode == 0, done.stderr
        summary = json.loads((out / "summary.json").read_text())
        kpis.append({run: {k: v for k, v in summary[run]["grid"].items()}
                     for run in ("uncontrolled", "controlled")})
        devices = summary["controlled"]["devices"]
        kpis[-1]["devices"] = {k: v for k, v in devices.items()}
    assert kpis[0] == kpis[1]  # same seed, same numbers
    assert kpis[0]["uncontrolled"]["violating_steps"] > 0
    assert kpis[0]["controlled"]["violating_steps"] == 0
    assert kpis[0]["devices"]["evs_full_at_departure"] == kpis[0]["devices"]["ev_sessions"]


@pytest.mark.parametrize("args, message", [
    (["simulate", "--grid", "no-such-grid"], "unknown SimBench code"),
    (["simulate", "--day", "2017-03-01"], "outside the SimBench profile year"),
    (["simulate", "--day", "tomorrow"], "not a date"),
    (["simulate", "--steps", "0"], "must be >= 1"),
    (["simulate", "--v-min", "1.2"], "must be below --v-max"),
    (["simulate", "--study", "/no/such/study.toml"], "no such study file"),
    (["simulate", "--study", str(EXAMPLES / "kerber_dorfnetz" / "study.toml"), "--grid",
      "1-LV-rural1--2-sw"], "cannot be combined with --study"),
])
def test_command_line_mistakes_are_one_line_and_exit_2(args, message):
    done = run_cli(*args)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert message in lines[-1] and "Traceback" not in done.stderr
    assert lines[-1].startswith("dercoord") and "error" in lines[-1]


def test_out_that_is_a_file_is_refused_before_any_work(tmp_path):
    target = tmp_path / "a-file"
    target.write_text("x")
    done = run_cli("simulate", "--out", str(target))
    assert done.returncode == 2 and "is not a folder" in done.stderr
    assert target.read_text() == "x"


def test_version():
    done = run_cli("--version")
    assert done.returncode == 0 and done.stdout.strip() == f"dercoord {dercoord.__version__}"
