"""The fleet on Dask (dercoord.fleet), the MV+LV split (dercoord.mvlv) and the MV view
(dercoord.mv_view), on a handful of feeders of SimBench's 1-MVLV-semiurb-all-0-sw.

References: every fleet KPI equals the feeder's own ``simulate`` (same study and day) exactly;
a feeder's HV-side P/Q and the MV power flow against pandapower ``runpp``; the MV+LV fixed
point against pandapower on the MV net with the feeders' LV nets attached. Small on purpose:
four feeders, 14 days of profiles, 24-step windows, one LocalCluster of 2 worker processes.
"""
from __future__ import annotations

import copy
import dataclasses
import json
import os
import signal

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("dask.distributed")

import dercoord  # noqa: E402
from dercoord import fleet as fl  # noqa: E402
from dercoord import mv_view as mvv  # noqa: E402
from dercoord.cli import main  # noqa: E402
from dercoord.importers import simbench as dsb  # noqa: E402
from dercoord.mvlv import load_mvlv, mv_lv_trafos, split_mvlv  # noqa: E402

CODE = "1-MVLV-semiurb-all-0-sw"
FEEDERS = ["LV1.201", "LV1.202", "LV4.201", "LV1.203"]
SCAN_DAYS = 14
STUDY = dercoord.Study(n_steps=24, start_hour=16.0)
#: KPI columns that are timings (they differ from run to run).
TIMING = ("time_",)


@pytest.fixture(scope="module")
def cache_dir(request):
    return str(request.config.cache.mkdir("simbench_nets"))


@pytest.fixture(scope="module")
def mvlv_net(cache_dir):
    return load_mvlv(CODE, cache_dir=cache_dir)


@pytest.fixture(scope="module")
def source(mvlv_net, cache_dir):
    feeders, mv, shapes = split_mvlv(mvlv_net, shapes_from=dsb.load_simbench(
        "1-LV-rural2--2-sw", cache_dir=cache_dir))
    shapes = type(shapes)({k: v.iloc[: 96 * SCAN_DAYS].copy() for k, v in shapes.tables.items()})
    mv.profiles = {k: v.iloc[: 96 * SCAN_DAYS].copy() for k, v in mv.profiles.items()}
    inputs = [fl.FeederInput(f.name, net=f.net, mv_bus=f.mv_bus, data_sha256=f.sha256)
              for f in feeders]
    src = fl.MvlvSource(CODE, inputs, mv, shapes, fl._feeder_geo(mvlv_net, feeders))
    return src, feeders


@pytest.fixture(scope="module")
def client():
    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=":0", memory_limit=0)
    client = Client(cluster)
    yield client
    client.close()
    cluster.close()


@pytest.fixture(scope="module")
def fleet_run(source, client, tmp_path_factory):
    src, _ = source
    out = tmp_path_factory.mktemp("fleet")
    result = fl.fleet(src, out, study=STUDY, feeders=FEEDERS[:3], client=client,
                      progress=False, figures=True)
    return result, out


def _alone(source, name: str, day: str):
    """The feeder's own simulate(): its study built by hand from the split, not by the fleet."""
    src, feeders = source
    feeder = next(f for f in feeders if f.name == name)
    params = dataclasses.replace(STUDY.params, seed=fl.feeder_seed(STUDY.params.seed, name))
    study = dataclasses.replace(STUDY, grid=name, net=feeder.net_with(src.shapes), day=day,
                                params=params)
    return dercoord.simulate(study, progress=False)


# ------------------------------------------------------------------------------- the split


def test_split_gives_one_feeder_per_mv_lv_transformer_matching_the_subnets(mvlv_net, source):
    import pandapower.topology as top

    _, feeders = source
    trafos = mv_lv_trafos(mvlv_net)
    assert len(feeders) == len(trafos) == 110
    assert sum(int(f.net.load.shape[0]) for f in feeders) == int(
        (mvlv_net.bus.loc[mvlv_net.load.bus, "vn_kv"] < 1.0).sum())
    # Independent reference: pandapower's graph islands of the LV level (switches respected,
    # transformers cut) are the bus subnet column's groups, and the feeders'.
    graph = top.create_nxgraph(mvlv_net, include_trafos=False, respect_switches=True)
    lv = set(mvlv_net.bus.index[mvlv_net.bus.vn_kv < 1.0])
    islands = [sorted(c & lv) for c in top.connected_components(graph) if c & lv]
    by_subnet = {n: sorted(g.index) for n, g in mvlv_net.bus.loc[sorted(lv)].groupby("subnet")}
    assert sorted(islands) == sorted(by_subnet.values())
    for f in feeders:
        assert sorted(set(f.net.bus.index) - {f.mv_bus}) == by_subnet[f.name]
    assert int((~mvlv_net.switch.closed.astype(bool)).sum()) == 8
    assert len({f.topology for f in feeders}) == 6   # 110 copies of 6 LV grids


def test_a_feeder_pickles_small(source):
    from dercoord.mvlv import feeder_bytes

    _, feeders = source
    assert max(feeder_bytes(f) for f in feeders) < 400_000


def test_the_scan_stage_gives_the_year_scans_hv_side_power(source):
    """Stage 1's HV-side P of every step is the year scan's power balance: its losses minus
    the sum of the node injections of its own EV draws (dercoord.scan.year_scan)."""
    from dercoord.scan import year_scan
    from dercoord.scenario import uncontrolled_injections

    src, _ = source
    feeder = src.feeders[0]
    out = fl.scan_task(feeder, src.shapes, STUDY)
    assert out["status"] == "ok", out.get("error")
    scenario = feeder.study(STUDY, src.shapes).scenario()
    scan, ev_kw = year_scan(scenario, STUDY.start_hour)
    p, _ = uncontrolled_injections(scenario, slice(None), ev_kw)
    expected = scan.steps["losses_kw"].to_numpy() - p.sum(axis=1)
    assert len(out["p_hv_kw"]) == 96 * SCAN_DAYS
    assert np.abs(out["p_hv_kw"] - expected).max() < 1e-9 * np.abs(expected).max()


# ------------------------------------------------------------------------------- the fleet


def test_fleet_kpis_equal_each_feeder_alone(fleet_run, source):
    result, _ = fleet_run
    assert result.day is not None
    assert (result.kpis["status"] == "ok").all()
    for name in FEEDERS[:3]:
        alone = fl.feeder_kpis(_alone(source, name, result.day))
        row = result.kpis.loc[name]
        for key, value in alone.items():
            if key.startswith(TIMING):
                continue
            assert row[key] == value, (name, key)
    assert result.kpis["coordinated_steps_controlled"].sum() > 0   # something was coordinated


def test_fleet_writes_parquet_csv_summary_and_figures(fleet_run):
    result, out = fleet_run
    for name in ("feeder_kpis", "mv_kpis", "mv_steps", "mv_feeders", "mv_vm_pu_controlled"):
        assert (out / f"{name}.parquet").exists() and (out / f"{name}.csv").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["feeders"] == summary["feeders_ok"] == 3
    assert summary["mv"]["fixed_point"]["controlled"]["converged"]
    for name in ("fleet_kpi_distributions", "fleet_substation_load", "fleet_mv_voltage_profile",
                 "fleet_map"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 10_000
    assert len(list((out / "feeders").glob("*.parquet"))) == 3
    kpis = pd.read_parquet(out / "feeder_kpis.parquet")
    pd.testing.assert_frame_equal(kpis[["violating_steps_controlled"]],
                                  result.kpis[["violating_steps_controlled"]])


def test_hv_side_pq_equals_pandapower_on_the_lv_net(fleet_run, source):
    import pandapower as pp

    from dercoord.scenario import household_net

    result, _ = fleet_run
    _, feeders = source
    name = FEEDERS[0]
    feeder = next(f for f in feeders if f.name == name)
    run = result.feeders[name]["controlled"]
    node_ids = result.feeders[name]["node_ids"]
    for k in (0, 12, 23):
        net = household_net(feeder.net)
        net.load["in_service"] = False
        for node, p, q in zip(node_ids, run["p_node_kw"][k], run["q_node_kvar"][k]):
            if p or q:
                pp.create_load(net, node, p_mw=-p / 1000.0, q_mvar=-q / 1000.0)
        pp.runpp(net, tolerance_mva=1e-11, calculate_voltage_angles=True, init="dc", max_iteration=50,
                 trafo_model="t", lightsim2grid=False)
        assert abs(net.res_trafo.p_hv_mw.iloc[0] * 1000.0 - run["p_hv_kw"][k]) < 1e-5
        assert abs(net.res_trafo.q_hv_mvar.iloc[0] * 1000.0 - run["q_hv_kvar"][k]) < 1e-5


def _mv_net_at(model, source_mv, row: int):
    """The MV pandapower net at profile step ``row`` (its own loads and sgens). The lines of the
    8 open ring switches are out of service, as the importer leaves them out (pandapower would
    keep their charging from the closed end: ~2e-4 pu on this grid; docs/model_choices.md)."""
    net = copy.deepcopy(source_mv.net)
    open_lines = net.switch.loc[(net.switch.et == "l") & ~net.switch.closed.astype(bool), "element"]
    net.line.loc[open_lines.astype(int), "in_service"] = False
    for table in ("load", "sgen"):
        for column in ("p_mw", "q_mvar"):
            frame = source_mv.profiles.get((table, column))
            if frame is not None and frame.shape[1]:
                net[table].loc[frame.columns, column] = frame.iloc[row].to_numpy(float)
    return net


def test_mv_power_flow_equals_pandapower(fleet_run, source):
    import pandapower as pp

    result, _ = fleet_run
    src, _ = source
    model = mvv.mv_model(src.mv)
    start = int(model.time_index.get_loc(pd.Timestamp(result.feeders[FEEDERS[0]]["time"][0])))
    for k in (0, 17):
        row = start + k
        p = {n: np.array([result.feeders[n]["controlled"]["p_hv_kw"][k]]) for n in FEEDERS[:3]}
        q = {n: np.array([result.feeders[n]["controlled"]["q_hv_kvar"][k]]) for n in FEEDERS[:3]}
        ours = mvv.mv_power_flow(model, slice(row, row + 1), p, q)
        net = _mv_net_at(model, src.mv, row)
        for n in FEEDERS[:3]:
            pp.create_load(net, src.mv.feeder_bus[n], p_mw=p[n][0] / 1000.0,
                           q_mvar=q[n][0] / 1000.0)
        pp.runpp(net, tolerance_mva=1e-11, calculate_voltage_angles=True, init="dc", max_iteration=50,
                 trafo_model="t", lightsim2grid=False)
        vm = np.asarray(ours.vm_pu)[0]
        node_of_bus = {int(b): n for b, n in
                       model.case.data["meta"]["pandapower"]["node_of_bus"].items()}
        position = {n: i for i, n in enumerate(model.case.handle.node_ids)}
        buses = [b for b in net.res_bus.index if b in node_of_bus]
        ref = net.res_bus.loc[buses, "vm_pu"].to_numpy()
        mine = vm[[position[node_of_bus[b]] for b in buses]]
        assert np.abs(mine - ref).max() < 1e-8
        assert abs(np.asarray(ours.p_from_kw)[0, model.n_lines:].sum()
                   - net.res_trafo.p_hv_mw.sum() * 1000.0) < 1e-4


def test_fixed_point_equals_pandapower_on_mv_with_the_lv_nets(fleet_run, source):
    """The converged MV+LV fixed point is the power flow of the MV grid with the feeders' LV
    nets attached at their buses: pandapower on that one net, at 1e-8 pu."""
    import pandapower as pp

    from dercoord.scenario import household_net

    result, _ = fleet_run
    src, feeders = source
    model = mvv.mv_model(src.mv)
    names = FEEDERS[:3]
    cases = mvv.lv_cases(dataclasses.replace(src, feeders=[f for f in src.feeders
                                                           if f.name in names]), names)
    start = int(model.time_index.get_loc(pd.Timestamp(result.feeders[names[0]]["time"][0])))
    k = 20
    injections = {n: (result.feeders[n]["controlled"]["p_node_kw"][k:k + 1],
                      result.feeders[n]["controlled"]["q_node_kvar"][k:k + 1]) for n in names}
    fp = mvv.fixed_point(model, slice(start + k, start + k + 1), cases, injections)
    assert fp["converged"] and 2 <= fp["rounds"] <= 10
    net = _mv_net_at(model, src.mv, start + k)
    lv_bus_vm = {}
    for n in names:
        lv = household_net(next(f for f in feeders if f.name == n).net)
        for table in ("bus", "line", "trafo", "switch"):
            extra = lv[table].drop(index=net[table].index, errors="ignore")
            net[table] = pd.concat([net[table], extra])
        for node, p, q in zip(result.feeders[n]["node_ids"], *[x[0] for x in injections[n]]):
            if p or q:
                pp.create_load(net, node, p_mw=-p / 1000.0, q_mvar=-q / 1000.0)
        lv_bus_vm[n] = list(lv.bus.index)
    pp.runpp(net, tolerance_mva=1e-11, calculate_voltage_angles=True, init="dc", max_iteration=50,
             trafo_model="t", lightsim2grid=False)
    for n in names:
        slack = fp["slack_vm_pu"][n][0]
        assert abs(slack - net.res_bus.vm_pu.loc[src.mv.feeder_bus[n]]) < 1e-8
        _, _, vm, _ = mvv.lv_at_slack(cases[n], *injections[n], fp["slack_vm_pu"][n])
        ids = list(cases[n].handle.node_ids)
        ref = net.res_bus.vm_pu.loc[ids].to_numpy()
        assert np.abs(vm[0] - ref).max() < 1e-8


# ------------------------------------------------------------------------------- faults


def test_a_rerun_skips_finished_feeders_and_an_interrupted_run_resumes(source, client,
                                                                      tmp_path):
    src, _ = source
    day = "2016-01-05"
    done = []

    def interrupt(stage, name, status):
        done.append(name)
        if len(done) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        fl.fleet(src, tmp_path, study=STUDY, day=day, feeders=FEEDERS, client=client,
                 progress=False, figures=False, on_feeder=interrupt)
    files = list((tmp_path / "feeders").iterdir())
    assert len(files) == 2 and all(not f.name.startswith(".") for f in files)
    for f in files:   # complete files only
        assert fl.read_feeder(f)["status"] == "ok"
    resumed = fl.fleet(src, tmp_path, study=STUDY, day=day, feeders=FEEDERS, client=client,
                       progress=False, figures=False)
    assert resumed.stats["loop"] == {"reused": 2, "computed": 2, "failed": 0}
    again = fl.fleet(src, tmp_path, study=STUDY, day=day, feeders=FEEDERS, client=client,
                     progress=False, figures=False)
    assert again.stats["loop"] == {"reused": 4, "computed": 0, "failed": 0}
    columns = [c for c in resumed.kpis if not c.startswith(TIMING)]
    pd.testing.assert_frame_equal(again.kpis[columns], resumed.kpis[columns])
    # Other options are other inputs: recomputed.
    seed1 = dataclasses.replace(STUDY, params=dataclasses.replace(STUDY.params, seed=1))
    other = fl.fleet(src, tmp_path, study=seed1, day=day, feeders=FEEDERS[:1], client=client,
                     progress=False, figures=False, mv_view=False)
    assert other.stats["loop"]["computed"] == 1


def test_a_feeder_with_bad_data_is_recorded_and_the_others_finish(source, client, tmp_path):
    src, _ = source
    bad = copy.deepcopy(src.feeders[1])
    bad.net = copy.deepcopy(bad.net)
    bad.net.load.loc[bad.net.load.index[0], "profile"] = "no-such-profile"
    bad.data_sha256 = "bad"
    broken = dataclasses.replace(src, feeders=[src.feeders[0], bad, src.feeders[2]])
    result = fl.fleet(broken, tmp_path, study=STUDY, day="2016-01-05", client=client,
                      progress=False, figures=False)
    status = result.kpis["status"]
    assert status[bad.name] == "failed" and "no-such-profile" in result.kpis.loc[bad.name, "error"]
    assert (status.drop(bad.name) == "ok").all()
    assert result.mv is None   # the MV view needs every feeder
    assert len(list((tmp_path / "failed").glob(f"{bad.name}-*.json"))) == 1
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert list(summary["feeders_failed"]) == [bad.name]


def test_a_killed_worker_is_replaced_and_every_feeder_finishes(source, tmp_path):
    from dask.distributed import Client, LocalCluster

    src, _ = source
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=":0", memory_limit=0)
    client = Client(cluster)
    killed = []

    def kill_one(stage, name, status):
        if not killed:
            pid = next(iter(client.run(os.getpid).values()))
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    try:
        result = fl.fleet(src, tmp_path, study=STUDY, day="2016-01-05", feeders=FEEDERS,
                          client=client, progress=False, figures=False, mv_view=False,
                          on_feeder=kill_one)
    finally:
        client.close()
        cluster.close()
    assert killed
    assert (result.kpis["status"] == "ok").all() and len(result.kpis) == len(FEEDERS)


def test_a_folder_of_study_files_runs_each_study_as_a_feeder(client, tmp_path):
    """Each study file of a folder is one feeder with its own options and data; its fleet KPIs
    equal its own simulate()."""
    import shutil

    from pathlib import Path

    example = Path(__file__).resolve().parents[2] / "examples" / "kerber_dorfnetz"
    folder = tmp_path / "feeders"
    folder.mkdir()
    for name in ("grid.json", "loads.csv", "devices.csv", "ev_sessions.csv"):
        shutil.copy(example / name, folder / name)
    text = (example / "study.toml").read_text().replace("steps = 96", "steps = 12")
    (folder / "north.toml").write_text(text)
    (folder / "south.toml").write_text(text.replace("seed = 3", "seed = 4"))
    result = fl.fleet(folder, tmp_path / "out", client=client, progress=False, figures=True)
    assert list(result.kpis.index) == ["north", "south"] and result.mv is None
    for name in ("north", "south"):
        alone = fl.feeder_kpis(dercoord.simulate(dercoord.Study.from_toml(folder / f"{name}.toml"),
                                                 progress=False))
        for key, value in alone.items():
            if not key.startswith(TIMING):
                assert result.kpis.loc[name, key] == value, (name, key)


# ------------------------------------------------------------------------------- the command


@pytest.mark.parametrize("argv, says", [
    (["1-MVLV-nowhere-all-0-sw"], "unknown SimBench MV+LV code"),
    (["{empty}"], "no study file"),
    ([CODE, "--feeders", "LV9.999"], "--feeders: unknown feeder 'LV9.999'"),
    ([CODE, "--scheduler", "tcp://127.0.0.1:9", "--feeders", "1"], "--scheduler: cannot reach"),
])
def test_bad_fleet_input_is_one_line_and_exit_2(argv, says, tmp_path, capsys, cache_dir):
    empty = tmp_path / "empty"
    empty.mkdir()
    argv = [a.replace("{empty}", str(empty)) for a in argv]
    code = main(["fleet", *argv, "--out", str(tmp_path / "out"), "--cache-dir", cache_dir,
                 "--no-figures"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and says in err[0] and "Traceback" not in err[0], err
