"""Many LV feeders on Dask: a year scan and a closed-loop window of each, written as they finish.

:func:`fleet` takes a SimBench MV+LV code (split by :mod:`dercoord.mvlv`), a folder of study
files / pandapower grid files (one feeder each), or an already split :class:`MvlvSource`, and
runs every feeder as Dask tasks (``dask.distributed``; a ``LocalCluster`` of worker processes,
or an existing scheduler):

1. **scan** (only when no day is given and there is an MV grid): the feeder's study scenario and
   its uncontrolled year scan (:func:`dercoord.scan.year_scan`), returning the feeder's HV-side
   P/Q of every profile step; the MV view (:mod:`dercoord.mv_view`) picks the common window
   from them (the MV grid's worst winter day);
2. **loop**: :func:`dercoord.study.simulate` of the feeder's study on that day (its own year
   scan, the window without and with coordination), returning its KPIs, its HV-side P/Q and
   its implemented node injections per step (for the MV fixed point).

A task ships compact data: the feeder's own small net (~85 kB pickled for a SimBench LV grid;
the profile shapes are scattered once to every worker), or the path of its file. Each
feeder's result is written (``feeders/<name>-<hash>.parquet``, atomically) as soon as it
arrives; the hash covers everything the feeder's result depends on, so a re-run skips
finished feeders and recomputes changed ones. A feeder that fails for its own reasons is
recorded (``failed/<name>-<hash>.json``, and in the KPI table) and the others go on; a worker
that dies is replaced by its nanny and its task rerun by the scheduler (``allowed-failures``),
other task errors are retried ``retries`` times.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import pickle
import sys
import time
import traceback
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from dercoord.errors import Error, InputError

log = logging.getLogger("dercoord")

__all__ = ["FeederInput", "FleetResult", "MvlvSource", "fleet", "feeder_kpis", "source_of"]

#: Format tag of the per-feeder files (part of every hash: a new format recomputes).
FORMAT = "dercoord-fleet-feeder-1"
#: Study fields that are not the feeder's inputs (or are replaced per feeder).
_NOT_INPUTS = ("grid", "net", "source", "cache_dir", "day")


# ------------------------------------------------------------------------------ the inputs


@dataclass
class FeederInput:
    """One feeder as a task sees it: its name and either its small net (shapes shared) or the
    file it comes from."""

    name: str
    net: object = None          # pandapower net without profiles (MV+LV split)
    path: str | None = None     # a study file (.toml) or a pandapower file (.json / .p)
    mv_bus: int | None = None   # where it hangs in the MV grid
    data_sha256: str = ""       # hash of the feeder's own data

    def study(self, template, shapes) -> "object":
        """The feeder's study: the template's options on the feeder's grid."""
        from dercoord.study import Study

        if self.path is not None and self.path.endswith(".toml"):
            return Study.from_toml(self.path)   # a study file holds all its own options
        net = _read_net(self.path) if self.path is not None else _with_shapes(self.net, shapes)
        params = dataclasses.replace(template.params,
                                     seed=feeder_seed(template.params.seed, self.name))
        return dataclasses.replace(template, grid=self.name, net=net, params=params, source={})


def feeder_seed(seed: int, name: str) -> int:
    """The seed of feeder ``name``'s draws (devices' shapes, EV arrivals) from the study's seed:
    SimBench's MV+LV feeders are copies of a few LV grids with the same loads, and one seed for
    all would give every copy the same draws. Running a feeder alone with this seed gives its
    fleet result."""
    digest = hashlib.sha256(f"{int(seed)}:{name}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def _with_shapes(net, shapes):
    import copy

    net = copy.copy(net)
    net["profiles"] = shapes.tables
    return net


def _read_net(path: str):
    import pandapower as pp

    net = pp.from_pickle(path) if path.endswith(".p") else pp.from_json(path)
    if not isinstance(net.get("profiles"), dict) or "load" not in net.profiles:
        raise InputError(f"{path}: a pandapower grid file of the fleet needs SimBench-style "
                         "profiles (net.profiles['load'], ['renewables']); use a study file "
                         "(.toml) for your own profile tables")
    return net


@dataclass
class MvlvSource:
    """A split MV+LV dataset (or a folder of feeders: no MV grid, no shapes)."""

    name: str
    feeders: list               # [FeederInput]
    mv: object = None           # dercoord.mvlv.MvGrid
    shapes: object = None       # dercoord.mvlv.ProfileShapes
    geo: dict = field(default_factory=dict)   # feeder name -> (x, y) of its LV buses' mean


def source_of(source, *, cache_dir=None, scan_days: int | None = None) -> MvlvSource:
    """An :class:`MvlvSource` from a SimBench MV+LV code or a folder of feeder files.
    ``scan_days``: keep only the first so many days of SimBench's profiles (a shorter scan)."""
    if isinstance(source, MvlvSource):
        return source
    text = str(source)
    from dercoord.mvlv import is_mvlv_code, load_mvlv, split_mvlv

    if is_mvlv_code(text):
        net = load_mvlv(text, cache_dir=cache_dir)
        feeders, mv, shapes = split_mvlv(net)
        if scan_days is not None:
            shapes = type(shapes)({k: v.iloc[: 96 * scan_days].copy()
                                   for k, v in shapes.tables.items()})
            mv.profiles = {k: v.iloc[: 96 * scan_days].copy() for k, v in mv.profiles.items()}
        inputs = [FeederInput(f.name, net=f.net, mv_bus=f.mv_bus, data_sha256=f.sha256)
                  for f in feeders]
        return MvlvSource(text, inputs, mv, shapes, _feeder_geo(net, feeders))
    path = Path(text)
    if path.is_dir():
        # Study files, if any, are the feeders (their grid and data files sit beside them);
        # else every pandapower grid file is one.
        files = sorted(p for p in path.iterdir() if p.suffix == ".toml") or sorted(
            p for p in path.iterdir() if p.suffix in (".json", ".p"))
        if not files:
            raise InputError(f"{path}: no study file (.toml) or pandapower grid file "
                             "(.json, .p) in the folder")
        names = [p.stem for p in files]
        if len(set(names)) != len(names):
            raise InputError(f"{path}: two feeder files share the name of {names}")
        # A study file's hash covers the folder's other files too (the data it reads).
        shared = hashlib.sha256()
        if files[0].suffix == ".toml":
            for other in sorted(p for p in path.iterdir() if p.is_file() and p.suffix != ".toml"):
                shared.update(other.name.encode() + other.read_bytes())
        inputs = [FeederInput(p.stem, path=str(p.resolve()), data_sha256=hashlib.sha256(
                      p.read_bytes() + shared.digest()).hexdigest())
                  for p in files]
        return MvlvSource(path.name, inputs)
    raise InputError(f"{text!r} is neither a SimBench MV+LV code (e.g. 1-MVLV-semiurb-all-0-sw) "
                     "nor a folder of feeder files")


def _feeder_geo(net, feeders) -> dict:
    if "geo" not in net.bus:
        return {}
    out = {}
    for f in feeders:
        coords = [json.loads(g)["coordinates"] for g in net.bus.loc[f.net.bus.index, "geo"]
                  if isinstance(g, str)]
        if coords:
            out[f.name] = tuple(np.mean(np.asarray(coords, float), axis=0))
    return out


def select_feeders(source: MvlvSource, feeders) -> MvlvSource:
    """A subset: the first ``n`` feeders (an int) or the named ones (a list / comma text)."""
    if feeders is None:
        return source
    if isinstance(feeders, str):
        feeders = int(feeders) if feeders.strip().isdigit() else [
            name.strip() for name in feeders.split(",") if name.strip()]
    if isinstance(feeders, (int, np.integer)):
        if feeders < 1:
            raise InputError(f"--feeders: must be >= 1, got {feeders}")
        chosen = source.feeders[: int(feeders)]
    else:
        known = {f.name: f for f in source.feeders}
        unknown = [name for name in feeders if name not in known]
        if unknown:
            raise InputError(f"--feeders: unknown feeder {unknown[0]!r} (e.g. "
                             f"{', '.join(list(known)[:3])})")
        chosen = [known[name] for name in dict.fromkeys(feeders)]
    return dataclasses.replace(source, feeders=chosen)


def _template_fields(template) -> list[str]:
    return [f.name for f in dataclasses.fields(template) if f.name not in _NOT_INPUTS]


def input_hash(feeder: FeederInput, template, shapes_sha256: str, stage: str,
               day: str | None = None) -> str:
    """sha256 of everything a feeder's stage result depends on: its data, the shared shapes,
    the study options, the day, the dercoord version and the file format."""
    from dercoord import __version__

    options = {k: getattr(template, k) for k in _template_fields(template)}
    text = json.dumps({"format": FORMAT, "version": __version__, "stage": stage, "day": day,
                       "feeder": feeder.name, "data": feeder.data_sha256, "shapes": shapes_sha256,
                       "options": _stable(options)}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _stable(value):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _stable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _stable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_stable(v) for v in value]
    if isinstance(value, (pd.DataFrame, pd.Series)):
        return hashlib.sha256(pd.util.hash_pandas_object(value, index=True).to_numpy()
                              .tobytes()).hexdigest()
    return value


# ------------------------------------------------------------------------------- the tasks


def feeder_kpis(result) -> dict:
    """One flat row of a feeder's KPIs (``<kpi>_uncontrolled`` / ``<kpi>_controlled``) from a
    :class:`dercoord.study.StudyResult`; the ``time_`` columns are timings (seconds)."""
    from dercoord.kpis import window_kpis

    row = {"households": int(result.scenario.n_households),
           "window_start": str(result.controlled.time_index[0]),
           "window_steps": int(result.window.n_steps)}
    for which in ("uncontrolled", "controlled"):
        k = window_kpis(result.run(which))
        for group in ("grid", "devices"):
            for name, value in k[group].items():
                row[f"{name}_{which}"] = value
        c = k["coordination"]
        row[f"coordinated_steps_{which}"] = c["coordinated_steps"]
        row[f"time_per_step_s_mean_{which}"] = c["time_per_step_s_mean"]
        row[f"time_loop_s_{which}"] = c["time_loop_s"]
        if which == "controlled":
            row["time_solve_s_mean_controlled"] = c.get("time_solve_s_mean", 0.0)
            row["steps_with_unmet_limits_controlled"] = c.get("steps_with_unmet_limits", 0)
    row["curtailed_kwh_controlled"] = (row["pv_curtailed_kwh_controlled"]
                                       + row["ev_curtailed_kwh_controlled"]
                                       + row["hp_down_regulated_kwh_controlled"])
    scan = result.scan.steps
    row["scan_violating_steps"] = int((scan["n_violations"] > 0).sum())
    row["scan_min_vm_pu"] = float(scan["min_vm_pu"].min())
    row["scan_max_loading_percent"] = float(scan["max_loading_percent"].max())
    for name, seconds in result.timings_s.items():
        row[f"time_{name}"] = float(seconds)
    return row


def implemented_injections(run) -> tuple[np.ndarray, np.ndarray]:
    """(steps x nodes) node injections of what a run implemented, generation positive (kW,
    kvar): PV + EV q - load - EV p - heat pump (the core's household sum,
    ``household.cpp``); their power flow is the run's ``vm_pu``."""
    hh, sc = run.households, run.scenario
    p = sc.node_matrix(hh["pv_p_kw"] - hh["p_load_actual_kw"] - hh["ev_p_kw"] - hh["hp_p_kw"])
    q = sc.node_matrix(hh["pv_q_kvar"] + hh["ev_q_kvar"] - hh["hp_q_kvar"]
                       - hh["q_load_actual_kvar"])
    return np.ascontiguousarray(p), np.ascontiguousarray(q)


def hv_side(handle, p_kw: np.ndarray, q_kvar: np.ndarray) -> tuple[np.ndarray, np.ndarray, object]:
    """A feeder's net P/Q at its transformer's HV side (kW / kvar, consumption positive) for
    node injections (steps x nodes): the slack's power (the slack is the HV bus; the
    transformer is its only branch)."""
    batch = handle.power_flow_batch(p_kw, q_kvar)
    trafo = handle.n_lines   # branches: lines first, then the feeder's one transformer
    p_hv = np.asarray(batch.p_from_kw)[:, trafo].copy()
    q_hv = np.asarray(batch.q_from_kvar)[:, trafo].copy()
    return (*lossless_where_not_converged(p_hv, q_hv, p_kw, q_kvar), batch)


def lossless_where_not_converged(p_hv, q_hv, p_kw, q_kvar):
    """A step whose LV power flow does not converge (a voltage collapse of an uncontrolled
    feeder) has no HV-side power: the feeder's demand without losses stands in for it, so that
    the MV power flow can still be solved (the steps are counted: ``not_converged_steps``)."""
    failed = ~np.isfinite(p_hv) | ~np.isfinite(q_hv)
    p_hv[failed] = -np.asarray(p_kw).sum(axis=1)[failed]
    q_hv[failed] = -np.asarray(q_kvar).sum(axis=1)[failed]
    return p_hv, q_hv


def _guarded(function):
    """A task that returns its feeder's own failure as data instead of raising (a bad feeder
    must not stop the others, nor be retried)."""
    def task(feeder, *args):
        started = time.perf_counter()
        if isinstance(feeder, bytes):
            feeder = pickle.loads(feeder)
        try:
            out = function(feeder, *args)
            out["status"] = "ok"
        except Exception as exc:  # noqa: BLE001 -- recorded with the feeder, see fleet()
            out = {"status": "failed", "error": f"{type(exc).__name__}: {exc}",
                   "trace": traceback.format_exc(limit=6)}
        out.update(name=feeder.name, seconds=time.perf_counter() - started, pid=os.getpid())
        return out

    task.__name__ = function.__name__
    task.__qualname__ = function.__qualname__
    return task


def _quiet():
    import warnings

    logging.getLogger("dercoord").setLevel(logging.WARNING)
    warnings.filterwarnings("ignore")
    for name in ("simbench", "pandapower"):
        logging.getLogger(name).setLevel(logging.ERROR)


def _scan(feeder: FeederInput, shapes, template) -> dict:
    """The feeder's scenario, uncontrolled over the whole profile year: its HV-side P/Q of
    every step. The EVs charge uncontrolled in day-windows from the study's start hour, drawn
    as :func:`dercoord.scan.year_scan` draws them (``window_sessions`` from the start hour's
    step, ``uncontrolled_ev_kw``); one batched power flow (the feeder's own year scan, with
    its ranking of days, is part of the closed-loop stage's ``simulate``)."""
    from dercoord.scenario import uncontrolled_ev_kw, uncontrolled_injections
    from dercoord.sessions import window_sessions

    _quiet()
    study = feeder.study(template, shapes)
    scenario = study.scenario()
    step_h = scenario.params.step_h
    first = int(round(study.start_hour / step_h))
    ev_kw = np.zeros_like(scenario.base_p_kw)
    sessions = window_sessions(scenario, first, scenario.n_steps - first)
    ev_kw[first:] = uncontrolled_ev_kw(sessions, scenario.n_steps - first, step_h)
    p, q = uncontrolled_injections(scenario, slice(None), ev_kw)
    p_hv, q_hv, batch = hv_side(scenario.case.handle, np.ascontiguousarray(p),
                                np.ascontiguousarray(q))
    return {"p_hv_kw": p_hv, "q_hv_kvar": q_hv, "start": str(scenario.time_index[0]),
            "not_converged_steps": int(batch.n_not_converged)}


def _loop(feeder: FeederInput, shapes, template, day) -> dict:
    """simulate() of the feeder's study on ``day``: KPIs, HV-side P/Q and node injections."""
    from dercoord.study import simulate

    _quiet()
    study = feeder.study(template, shapes)
    if day is not None:   # the common window; else the study's own day or worst winter day
        study = dataclasses.replace(study, day=day)
    result = simulate(study, progress=False)
    handle = result.scenario.case.handle
    out = {"kpis": feeder_kpis(result), "node_ids": list(map(int, handle.node_ids)),
           "time": result.controlled.time_index, "n_lines": int(handle.n_lines)}
    for which in ("uncontrolled", "controlled"):
        p, q = implemented_injections(result.run(which))
        p_hv, q_hv, _ = hv_side(handle, p, q)
        out[which] = {"p_node_kw": p, "q_node_kvar": q, "p_hv_kw": p_hv, "q_hv_kvar": q_hv}
    return out


def _packed(feeder: FeederInput) -> bytes:
    """A feeder as one pickle: Dask ships bytes as they are (~4 ms per task measured), whereas
    it walks a pandapower net's tables when given the object (~50 ms per task)."""
    return pickle.dumps(feeder, protocol=pickle.HIGHEST_PROTOCOL)


scan_task = _guarded(_scan)
loop_task = _guarded(_loop)


# ------------------------------------------------------------------------------ the files


def _atomic_parquet(table, path: Path) -> None:
    import pyarrow.parquet as pq

    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        pq.write_table(table, temporary)
        os.replace(temporary, path)
    except BaseException:   # an interrupt mid-write leaves no partial file
        temporary.unlink(missing_ok=True)
        raise


def _atomic_text(text: str, path: Path) -> None:
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        temporary.write_text(text)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def _file(folder: Path, kind: str, name: str, digest: str, suffix: str = ".parquet") -> Path:
    return folder / kind / f"{name}-{digest[:16]}{suffix}"


def write_scan(folder: Path, digest: str, out: dict) -> None:
    import pyarrow as pa

    table = pa.table({"p_hv_kw": out["p_hv_kw"], "q_hv_kvar": out["q_hv_kvar"]})
    meta = {"format": FORMAT, "feeder": out["name"], "inputs_sha256": digest,
            "start": out["start"], "seconds": out["seconds"],
            "not_converged_steps": out["not_converged_steps"]}
    table = table.replace_schema_metadata({"dercoord": json.dumps(meta)})
    _atomic_parquet(table, _file(folder, "scans", out["name"], digest))


def read_scan(path: Path) -> dict:
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    meta = json.loads(table.schema.metadata[b"dercoord"])
    return {**meta, "name": meta["feeder"], "status": "ok",
            "p_hv_kw": table.column("p_hv_kw").to_numpy(),
            "q_hv_kvar": table.column("q_hv_kvar").to_numpy()}


def write_feeder(folder: Path, digest: str, out: dict) -> None:
    """One file per feeder: per step and run its HV-side P/Q and node injections, the KPIs and
    node ids in the file's metadata."""
    import pyarrow as pa

    columns = {"run": [], "step": [], "time": [], "p_hv_kw": [], "q_hv_kvar": [],
               "p_node_kw": [], "q_node_kvar": []}
    for which in ("uncontrolled", "controlled"):
        run = out[which]
        n = len(run["p_hv_kw"])
        columns["run"] += [which] * n
        columns["step"] += list(range(n))
        columns["time"] += list(pd.DatetimeIndex(out["time"]))
        columns["p_hv_kw"] += list(run["p_hv_kw"])
        columns["q_hv_kvar"] += list(run["q_hv_kvar"])
        columns["p_node_kw"] += list(run["p_node_kw"])
        columns["q_node_kvar"] += list(run["q_node_kvar"])
    table = pa.table({k: (pa.array([np.asarray(v) for v in values], pa.list_(pa.float64()))
                          if k.endswith("node_kw") or k.endswith("node_kvar") else values)
                      for k, values in columns.items()})
    meta = {"format": FORMAT, "feeder": out["name"], "inputs_sha256": digest,
            "kpis": out["kpis"], "node_ids": out["node_ids"], "n_lines": out["n_lines"],
            "seconds": out["seconds"]}
    table = table.replace_schema_metadata({"dercoord": json.dumps(meta, default=_json_default)})
    _atomic_parquet(table, _file(folder, "feeders", out["name"], digest))


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


def read_feeder(path: Path) -> dict:
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    meta = json.loads(table.schema.metadata[b"dercoord"])
    frame = table.to_pandas()
    out = {**meta, "name": meta["feeder"], "status": "ok"}
    for which, rows in frame.groupby("run", sort=False):
        rows = rows.sort_values("step")
        out["time"] = pd.DatetimeIndex(rows["time"])
        out[which] = {"p_hv_kw": rows["p_hv_kw"].to_numpy(float),
                      "q_hv_kvar": rows["q_hv_kvar"].to_numpy(float),
                      "p_node_kw": np.vstack(rows["p_node_kw"].to_numpy()),
                      "q_node_kvar": np.vstack(rows["q_node_kvar"].to_numpy())}
    return out


def write_failure(folder: Path, digest: str, out: dict) -> None:
    path = _file(folder, "failed", out["name"], digest, ".json")
    _atomic_text(json.dumps({k: out[k] for k in ("name", "status", "error", "trace", "seconds")},
                            indent=1), path)


# ------------------------------------------------------------------------------ the run


@dataclass
class FleetResult:
    """What :func:`fleet` produced: per-feeder KPIs, the MV view, where it was written."""

    source: MvlvSource
    kpis: pd.DataFrame            # one row per feeder (index: name), status / error columns
    day: str | None
    mv: object                    # dercoord.mv_view.MvView or None
    timings_s: dict
    stats: dict                   # computed / reused / failed per stage, workers
    out_dir: Path
    feeders: dict = field(default_factory=dict)   # name -> loop output (HV P/Q, injections)


class _Progress:
    """Feeders done, feeder-steps per second and the ETA, on stderr."""

    def __init__(self, total: int, stage: str, steps_per_feeder: int, enabled: bool):
        from tqdm import tqdm

        self.bar = tqdm(total=total, desc=f"fleet {stage}", unit="feeder", file=sys.stderr,
                        disable=not enabled, dynamic_ncols=True)
        self.steps = steps_per_feeder
        self.started = time.perf_counter()
        self.done = 0

    def update(self, computed: bool = True):
        self.done += 1
        self.bar.update(1)
        rate = self.done * self.steps / max(time.perf_counter() - self.started, 1e-9)
        self.bar.set_postfix_str(f"{rate:,.0f} feeder-steps/s", refresh=False)

    def close(self):
        self.bar.close()


def _client(scheduler: str | None, workers: int | None):
    """(client, cluster or None): a LocalCluster of worker processes (one thread each) or the
    scheduler at ``scheduler``."""
    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            return Client(scheduler, timeout="5s"), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"--scheduler: cannot reach {scheduler} ({type(exc).__name__})") \
                from None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.CRITICAL,
                           memory_limit=0)
    return Client(cluster), cluster


def _run_stage(client, stage: str, todo: list, submit, on_result, progress: _Progress,
               on_feeder=None) -> None:
    from dask.distributed import as_completed

    futures = [submit(item) for item in todo]
    try:
        for future in as_completed(futures):
            out = future.result()
            on_result(out)
            progress.update()
            if on_feeder is not None:
                on_feeder(stage, out["name"], out["status"])
    finally:   # on an interrupt: drop what is still queued or running (one call)
        pending = [f for f in futures if not f.done()]
        if pending:
            client.cancel(pending)


def fleet(source, out_dir, *, study=None, day: str | None = None, feeders=None,
          workers: int | None = None, scheduler: str | None = None, client=None,
          retries: int = 2, scan_days: int | None = None, mv_view: bool = True,
          figures: bool = True, progress: bool = True, cache_dir=None,
          on_feeder=None) -> FleetResult:
    """Run every feeder of ``source`` (a SimBench MV+LV code, a folder of feeder files, or a
    :class:`MvlvSource`) and write the results into ``out_dir`` (kept across runs: finished
    feeders with the same inputs are reused).

    ``study``: the :class:`dercoord.study.Study` whose options every feeder gets (its grid is
    replaced; default: the 100 % scenario); ``day``: the common window's day (default: the MV
    grid's worst winter day of the uncontrolled MV+LV year scan; without an MV grid, each
    feeder's own worst winter day); ``feeders``: a count or names; ``workers``: processes of
    the LocalCluster (default: one per core); ``scheduler``: an existing cluster's address;
    ``client``: an existing ``dask.distributed.Client``; ``scan_days``: only the first days of
    the SimBench profiles; ``on_feeder(stage, name, status)``: called as each feeder finishes.
    """
    from dercoord.study import Study

    started = time.perf_counter()
    timings: dict = {}
    template = study or Study()
    src = select_feeders(source_of(source, cache_dir=cache_dir, scan_days=scan_days), feeders)
    timings["split_s"] = time.perf_counter() - started
    out = Path(out_dir)
    for kind in ("scans", "feeders", "failed"):
        (out / kind).mkdir(parents=True, exist_ok=True)
        for stale in (out / kind).glob(".*.tmp"):   # a killed earlier run's partial write
            stale.unlink(missing_ok=True)
    shapes_sha = src.shapes.sha256 if src.shapes is not None else ""
    stats = {}
    own_client = client is None
    cluster = None
    if own_client:
        client, cluster = _client(scheduler, workers)
    try:
        stats["workers"] = len(client.scheduler_info()["workers"])
        shapes_future = (client.scatter(src.shapes, broadcast=True, hash=False)
                         if src.shapes is not None else None)
        scans = {}
        if day is None and src.mv is not None and mv_view:
            stage_started = time.perf_counter()
            scans, stats["scan"] = _stage_scan(client, src, template, shapes_future, shapes_sha,
                                               out, retries, progress, on_feeder)
            timings["scan_s"] = time.perf_counter() - stage_started
            from dercoord.mv_view import choose_mv_day

            stage_started = time.perf_counter()
            failed = [n for n, s in scans.items() if s["status"] != "ok"]
            if failed:
                raise Error(f"the year scan of feeder {failed[0]} failed ({scans[failed[0]]['error']})"
                            "; give --day to run the others")
            day = choose_mv_day(src.mv, scans, template)
            stats["scan"]["lv_steps_not_converged"] = int(sum(
                s.get("not_converged_steps", 0) for s in scans.values()))
            timings["mv_scan_s"] = time.perf_counter() - stage_started
            log.info("common window: %s (the MV grid's worst winter day)", day)
        stage_started = time.perf_counter()
        results, stats["loop"] = _stage_loop(client, src, template, shapes_future, shapes_sha,
                                             day, out, retries, progress, on_feeder)
        timings["loop_s"] = time.perf_counter() - stage_started
    finally:
        if own_client:
            client.close()
            if cluster is not None:
                cluster.close()
    kpis = _kpi_frame(src, results)
    view = None
    stage_started = time.perf_counter()
    if src.mv is not None and mv_view and all(r["status"] == "ok" for r in results.values()):
        from dercoord.mv_view import mv_view as make_view

        view = make_view(src, results, template)
    timings["mv_view_s"] = time.perf_counter() - stage_started
    timings["total_s"] = time.perf_counter() - started
    result = FleetResult(src, kpis, day, view, timings, stats, out,
                         {n: r for n, r in results.items() if r["status"] == "ok"})
    write_outputs(result, figures=figures)
    return result


def _stage_scan(client, src, template, shapes_future, shapes_sha, out, retries, progress,
                on_feeder):
    scans, todo, digests = {}, [], {}
    for f in src.feeders:
        digest = digests[f.name] = input_hash(f, template, shapes_sha, "scan")
        path = _file(out, "scans", f.name, digest)
        if path.exists():
            scans[f.name] = read_scan(path)
        else:
            todo.append(f)
    stats = {"reused": len(scans), "computed": len(todo), "failed": 0}
    run_id = uuid.uuid4().hex[:8]   # a new key per run: a cancelled task never answers for it
    bar = _Progress(len(todo), "year scans", 35136 if scan_days_of(src) is None
                    else scan_days_of(src) * 96, progress)

    def submit(f):
        return client.submit(scan_task, _packed(f), shapes_future, template, retries=retries,
                             key=f"scan-{f.name}-{digests[f.name][:16]}-{run_id}", pure=False)

    def on_result(result):
        scans[result["name"]] = result
        if result["status"] == "ok":
            write_scan(out, digests[result["name"]], result)
        else:
            stats["failed"] += 1
            write_failure(out, digests[result["name"]], result)

    try:
        _run_stage(client, "scan", todo, submit, on_result, bar, on_feeder)
    finally:
        bar.close()
    return scans, stats


def scan_days_of(src: MvlvSource) -> int | None:
    if src.shapes is None:
        return None
    n = len(src.shapes.tables["load"])
    return None if n >= 35136 else n // 96


def _stage_loop(client, src, template, shapes_future, shapes_sha, day, out, retries, progress,
                on_feeder):
    results, todo, digests = {}, [], {}
    for f in src.feeders:
        digest = digests[f.name] = input_hash(f, template, shapes_sha, "loop", day)
        path = _file(out, "feeders", f.name, digest)
        if path.exists():
            results[f.name] = read_feeder(path)
        else:
            todo.append(f)
    stats = {"reused": len(results), "computed": len(todo), "failed": 0}
    run_id = uuid.uuid4().hex[:8]
    bar = _Progress(len(todo), "closed loops", 2 * template.n_steps, progress)

    def submit(f):
        return client.submit(loop_task, _packed(f), shapes_future, template, day,
                             retries=retries,
                             key=f"loop-{f.name}-{digests[f.name][:16]}-{run_id}", pure=False)

    def on_result(result):
        results[result["name"]] = result
        if result["status"] == "ok":
            write_feeder(out, digests[result["name"]], result)
            stale = _file(out, "failed", result["name"], digests[result["name"]], ".json")
            stale.unlink(missing_ok=True)
        else:
            stats["failed"] += 1
            write_failure(out, digests[result["name"]], result)

    try:
        _run_stage(client, "loop", todo, submit, on_result, bar, on_feeder)
    finally:
        bar.close()
    return results, stats


def _kpi_frame(src: MvlvSource, results: dict) -> pd.DataFrame:
    rows = []
    for f in src.feeders:
        r = results[f.name]
        row = {"feeder": f.name, "status": r["status"], "error": r.get("error", "")}
        if r["status"] == "ok":
            row.update(r["kpis"])
        rows.append(row)
    return pd.DataFrame(rows).set_index("feeder")


# ------------------------------------------------------------------------------ outputs


#: The per-feeder KPI table's columns in the order of the report (timings after).
KPI_COLUMNS = [
    "status", "households", "violating_steps_uncontrolled", "violating_steps_controlled",
    "min_vm_pu_uncontrolled", "min_vm_pu_controlled", "max_vm_pu_uncontrolled",
    "max_vm_pu_controlled", "max_loading_percent_uncontrolled", "max_loading_percent_controlled",
    "evs_full_at_departure_controlled", "ev_sessions_controlled", "tanks_within_band_controlled",
    "tanks_controlled", "curtailed_kwh_controlled", "pv_curtailed_kwh_controlled",
    "coordinated_steps_controlled", "time_solve_s_mean_controlled", "time_total_s", "error"]


def write_outputs(result: FleetResult, figures: bool = True) -> list[Path]:
    """feeder_kpis.{parquet,csv}, mv_*.{parquet,csv}, summary.json, figures/ (each written
    atomically; the per-feeder files are already there)."""
    out = result.out_dir
    written = []
    kpis = result.kpis
    ordered = [c for c in KPI_COLUMNS if c in kpis] + [c for c in kpis if c not in KPI_COLUMNS]
    kpis = kpis[ordered]
    for suffix in (".parquet", ".csv"):
        path = out / f"feeder_kpis{suffix}"
        temporary = path.with_name(f".{path.name}.tmp")
        kpis.to_parquet(temporary) if suffix == ".parquet" else kpis.to_csv(temporary)
        os.replace(temporary, path)
        written.append(path)
    if result.mv is not None:
        written += result.mv.write(out)
    summary = summary_dict(result)
    _atomic_text(json.dumps(summary, indent=1, default=_json_default), out / "summary.json")
    written.append(out / "summary.json")
    if figures:
        from dercoord import plots

        written += plots.write_fleet_figures(result, out / "figures")
    return written


def summary_dict(result: FleetResult) -> dict:
    from dercoord import __version__

    k = result.kpis
    ok = k[k["status"] == "ok"]
    summary = {
        "format": "dercoord-fleet-summary", "dercoord_version": __version__,
        "source": result.source.name, "feeders": len(k), "feeders_ok": len(ok),
        "feeders_failed": {n: e for n, e in k.loc[k["status"] != "ok", "error"].items()},
        "day": result.day, "workers": result.stats.get("workers"),
        "stages": {s: v for s, v in result.stats.items() if s != "workers"},
        "timings_s": result.timings_s,
        "households": int(ok["households"].sum()) if len(ok) else 0,
    }
    if len(ok):
        summary["lv"] = {
            "feeders_violating_uncontrolled": int((ok["violating_steps_uncontrolled"] > 0).sum()),
            "feeders_violating_controlled": int((ok["violating_steps_controlled"] > 0).sum()),
            "violating_feeder_steps_uncontrolled": int(ok["violating_steps_uncontrolled"].sum()),
            "violating_feeder_steps_controlled": int(ok["violating_steps_controlled"].sum()),
            "min_vm_pu_uncontrolled": float(ok["min_vm_pu_uncontrolled"].min()),
            "min_vm_pu_controlled": float(ok["min_vm_pu_controlled"].min()),
            "max_loading_percent_uncontrolled": float(ok["max_loading_percent_uncontrolled"].max()),
            "max_loading_percent_controlled": float(ok["max_loading_percent_controlled"].max()),
            "coordinated_steps": int(ok["coordinated_steps_controlled"].sum()),
            "curtailed_kwh": float(ok["curtailed_kwh_controlled"].sum()),
            "compute_s_per_feeder_mean": float(ok["time_total_s"].mean()),
        }
    if result.mv is not None:
        summary["mv"] = result.mv.kpis
    return summary
