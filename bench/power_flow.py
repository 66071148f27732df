"""Power-flow timing: dercoord's sweep against pandapower, lightsim2grid and power-grid-model.

Run from the repository root (after ``pip install .``)::

    python bench/power_flow.py                 # SimBench LV scenario 2 grids + IEEE European LV
    python bench/power_flow.py --all           # all 18 SimBench LV grids
    python bench/power_flow.py --grids 1-LV-rural1--2-sw ieee --repeat 50 --steps 35136

What each column times (median over ``--repeat`` calls; batch columns: total / steps):

- ``ours handle``: ``Case.handle.power_flow(p_kw, q_kvar)`` with numpy inputs (C++ sweep +
  result arrays); ``ours wrapper``: ``dercoord.power_flow(case, p_kw=..., q_kvar=...)``;
  ``ours batch``: ``handle.power_flow_batch`` over ``--steps`` profile steps (a year: 35,136).
- ``newton handle`` / ``newton batch``: the same calls with ``method="newton"`` (Newton-Raphson
  on the bus admittance matrix, KLU; a single call does its own symbolic analysis, a batch one
  for all steps, each step warm-started from the previous one).
- ``pp nr`` / ``pp bfsw``: ``pandapower.runpp`` (``lightsim2grid=False``, ``numba=False``,
  tolerance 1e-8 MVA), everything included (pandapower's model build, solve, results).
- ``ls2g ac_pf``: ``lightsim2grid`` ``GridModel.ac_pf`` (model built once with
  ``lightsim2grid.network.init_from_pandapower``; started flat with the transformer shifts, as a
  plain flat start diverges on Dyn5);
  ``ls2g TS``: its C++ ``TimeSeriesCPP.compute`` over ``--peer-steps`` steps.
- ``pgm ic`` / ``pgm nr``: ``power_grid_model`` batch power flow (``iterative_current``,
  ``newton_raphson``, ``threading=1``, node ``u_pu`` output only) over ``--peer-steps`` steps,
  the input converted by ``power_grid_model_io``'s ``PandaPowerConverter``.

All tools solve the same grid: SimBench storages become loads of the same power (positive =
charging), SimBench's empty ``vector_group`` is filled with ``Dyn5`` (PGM needs one), and the
transformer tap is set to neutral where ``tap_changer_type`` is None (pandapower ignores such taps,
lightsim2grid would apply them). The IEEE European LV feeder
(``pandapower.networks.ieee_european_lv_asymmetric``) is used as its balanced equivalent: each
asymmetric load becomes a balanced load of the same total p and q
(``dercoord.importers.pandapower.balanced_equivalent``); its steps scale the loads by a random
factor in [0.2, 1.5] (seeded). A peer that fails on a grid prints ``failed: <reason>``.
"""
from __future__ import annotations

import argparse
import copy
import datetime as dt
import os
import platform
import re
import statistics
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

import dercoord
from dercoord.case import Case
from dercoord.importers import simbench as dsb
from dercoord.importers.pandapower import balanced_equivalent, from_pandapower

IEEE = "ieee_european_lv"
YEAR_STEPS = 35_136
CACHE_DIR = Path(__file__).resolve().parent.parent / ".pytest_cache" / "d" / "simbench_nets"


# ----------------------------------------------------------------------------- grids


class BenchGrid:
    """One grid: the original net, the peers' net, our case and per-step injections."""

    def __init__(self, name: str, net, load_p_mw, load_q_mvar, sgen_p_mw, p_kw, q_kvar):
        self.name = name
        self.net = net                      # as loaded (for our importer)
        self.peer_net = peer_net(net)       # storage -> loads, taps neutral, vector group
        self.case = Case.from_dict(from_pandapower(net, name=name))
        self.load_p_mw, self.load_q_mvar, self.sgen_p_mw = load_p_mw, load_q_mvar, sgen_p_mw
        self.p_kw, self.q_kvar = p_kw, q_kvar  # steps x nodes, our injections

    @property
    def n_buses(self) -> int:
        return len(self.case.data["nodes"])


def simbench_grid(code: str) -> BenchGrid:
    net = dsb.load_simbench(code, cache_dir=CACHE_DIR)
    profiles = dsb.absolute_profiles(net)
    case = from_pandapower(net, name=code)
    p_kw, q_kvar = dsb.profile_injections(case, net, profiles)
    load_p, load_q, sgen_p = peer_series(net, profiles)
    return BenchGrid(code, net, load_p, load_q, sgen_p, p_kw, q_kvar)


def ieee_grid(steps: int) -> BenchGrid:
    import pandapower.networks as pn

    net = balanced_equivalent(pn.ieee_european_lv_asymmetric())
    factors = np.random.default_rng(2016).uniform(0.2, 1.5, size=(steps, 1))
    load_p = factors * net.load.p_mw.to_numpy()[None, :]
    load_q = factors * net.load.q_mvar.to_numpy()[None, :]
    case = from_pandapower(net, name=IEEE)
    p0, q0 = Case.from_dict(case).handle.scheduled_injections()
    p_kw = np.ascontiguousarray(factors * np.asarray(p0)[None, :])
    q_kvar = np.ascontiguousarray(factors * np.asarray(q0)[None, :])
    return BenchGrid(IEEE, net, load_p, load_q, np.zeros((steps, 0)), p_kw, q_kvar)


def peer_net(net):
    """The net the peers solve: storages as loads, neutral ignored taps, Dyn5, numeric limits."""
    import pandapower as pp

    peer = copy.deepcopy(net)
    for _, storage in peer.storage[peer.storage.in_service.astype(bool)].iterrows():
        pp.create_load(peer, bus=int(storage.bus), p_mw=float(storage.p_mw),
                       q_mvar=float(storage.q_mvar), scaling=float(storage.scaling))
    peer.storage = peer.storage.iloc[0:0]
    no_changer = peer.trafo.tap_changer_type.isna() | (peer.trafo.tap_changer_type == "None")
    peer.trafo.loc[no_changer, "tap_pos"] = peer.trafo.loc[no_changer, "tap_neutral"].fillna(0.0)
    empty_group = peer.trafo.vector_group.isna() | (peer.trafo.vector_group.astype(str) == "None")
    peer.trafo.loc[empty_group, "vector_group"] = "Dyn5"
    for table in ("load", "sgen", "gen", "storage"):
        for column in ("min_p_mw", "max_p_mw", "min_q_mvar", "max_q_mvar"):
            if column in peer[table]:
                peer[table][column] = pd.to_numeric(peer[table][column], errors="coerce")
    return peer


def peer_series(net, profiles):
    """steps x elements MW of the peer net's loads (loads then storages), their q, sgen p."""
    load_p = _series(net.load, profiles.get(("load", "p_mw")), "p_mw")
    load_q = _series(net.load, profiles.get(("load", "q_mvar")), "q_mvar")
    active = net.storage[net.storage.in_service.astype(bool)]
    storage_p = _series(active, profiles.get(("storage", "p_mw")), "p_mw")
    storage_q = _series(active, None, "q_mvar", n_steps=len(load_p))
    sgen_p = _series(net.sgen, profiles.get(("sgen", "p_mw")), "p_mw", n_steps=len(load_p))
    return (np.ascontiguousarray(np.hstack([load_p, storage_p])),
            np.ascontiguousarray(np.hstack([load_q, storage_q])), np.ascontiguousarray(sgen_p))


def _series(frame, profile, column, n_steps=None):
    n_steps = len(profile) if profile is not None else n_steps
    values = np.tile(frame[column].fillna(0.0).to_numpy(float), (n_steps, 1))
    if profile is not None and profile.shape[1] and len(frame):
        positions = frame.index.get_indexer(profile.columns)
        known = positions >= 0
        values[:, positions[known]] = profile.to_numpy(float)[:, known]
    return values


# ----------------------------------------------------------------------------- timers


def median_ms(call, repeat: int) -> float:
    """Median wall time of ``call()`` in ms (after one warm-up call)."""
    call()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def time_ours(grid: BenchGrid, repeat: int, steps: int) -> dict[str, float]:
    handle = grid.case.handle
    p_kw, q_kvar = grid.p_kw[0].copy(), grid.q_kvar[0].copy()
    batch_p, batch_q = grid.p_kw[:steps], grid.q_kvar[:steps]
    single = median_ms(lambda: handle.power_flow(p_kw, q_kvar), max(repeat, 200))
    wrapper = median_ms(lambda: dercoord.power_flow(grid.case, p_kw=p_kw, q_kvar=q_kvar),
                        max(repeat, 200))
    start = time.perf_counter()
    batch = handle.power_flow_batch(batch_p, batch_q)
    batch_ms = (time.perf_counter() - start) * 1e3 / len(batch_p)
    if batch.n_not_converged:
        raise RuntimeError(f"{batch.n_not_converged} batch steps did not converge")
    return {"ours handle": single, "ours wrapper": wrapper, "ours batch": batch_ms,
            **time_newton(handle, p_kw, q_kvar, batch_p, batch_q, repeat)}


def time_newton(handle, p_kw, q_kvar, batch_p, batch_q, repeat: int) -> dict[str, float]:
    """Newton-KLU: one call (symbolic analysis included) and a batch (per step)."""
    single = median_ms(lambda: handle.power_flow(p_kw, q_kvar, method="newton"), max(repeat, 200))
    start = time.perf_counter()
    batch = handle.power_flow_batch(batch_p, batch_q, method="newton")
    batch_ms = (time.perf_counter() - start) * 1e3 / len(batch_p)
    if batch.n_not_converged:
        raise RuntimeError(f"{batch.n_not_converged} Newton batch steps did not converge")
    return {"newton handle": single, "newton batch": batch_ms}


def set_peer_step(net, grid: BenchGrid, step: int) -> None:
    net.load["p_mw"] = grid.load_p_mw[step]
    net.load["q_mvar"] = grid.load_q_mvar[step]
    if len(net.sgen):
        net.sgen["p_mw"] = grid.sgen_p_mw[step]


def time_pandapower(grid: BenchGrid, algorithm: str, repeat: int) -> float:
    import pandapower as pp

    net = copy.deepcopy(grid.peer_net)
    set_peer_step(net, grid, 0)
    return median_ms(lambda: pp.runpp(net, algorithm=algorithm, lightsim2grid=False, numba=False,
                                      calculate_voltage_angles=True, tolerance_mva=1e-8),
                     max(3, repeat // 4))


def lightsim_model(grid: BenchGrid):
    from lightsim2grid.network import init_from_pandapower

    net = copy.deepcopy(grid.peer_net)
    set_peer_step(net, grid, 0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = init_from_pandapower(net)
    slack_vm = float(net.ext_grid.vm_pu.iloc[0])
    shift_rad = np.deg2rad(_bus_shift_deg(net))
    v_init = (slack_vm * np.exp(1j * shift_rad)).astype(np.complex128)
    return model, v_init


def _bus_shift_deg(net) -> np.ndarray:
    """-shift of the transformer feeding each bus (one MV/LV transformer: LV buses)."""
    shift = np.zeros(len(net.bus))
    lv_side = net.bus.vn_kv.to_numpy() < float(net.trafo.vn_hv_kv.max())
    shift[lv_side] = -float(net.trafo.shift_degree.iloc[0])
    return shift


def time_lightsim_single(grid: BenchGrid, repeat: int) -> float:
    model, v_init = lightsim_model(grid)
    voltages = model.ac_pf(v_init, 30, 1e-10)
    if len(voltages) == 0:
        raise RuntimeError("ac_pf diverged")
    return median_ms(lambda: model.ac_pf(v_init, 30, 1e-10), max(repeat, 50))


def time_lightsim_batch(grid: BenchGrid, steps: int) -> float:
    from lightsim2grid.timeSerie import TimeSeriesCPP

    model, v_init = lightsim_model(grid)
    series = TimeSeriesCPP(model)
    series.modify_load_p(np.ascontiguousarray(grid.load_p_mw[:steps]))
    series.modify_load_q(np.ascontiguousarray(grid.load_q_mvar[:steps]))
    if grid.sgen_p_mw.shape[1]:
        series.modify_sgen_p(np.ascontiguousarray(grid.sgen_p_mw[:steps]))
    start = time.perf_counter()
    series.compute(v_init, 30, 1e-10)
    elapsed_ms = (time.perf_counter() - start) * 1e3
    if series.nb_converged() != steps:
        raise RuntimeError(f"{steps - series.nb_converged()} steps did not converge")
    return elapsed_ms / steps


def time_pgm_batch(grid: BenchGrid, method: str, steps: int) -> float:
    import power_grid_model as pgm
    from power_grid_model_io.converters import PandaPowerConverter

    converter = PandaPowerConverter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        input_data, _ = converter.load_input_data(grid.peer_net, make_extra_info=False)
    model = pgm.PowerGridModel(input_data)
    update = {pgm.ComponentType.sym_load: _pgm_load_update(converter, grid, input_data, steps)}
    if grid.sgen_p_mw.shape[1]:
        update[pgm.ComponentType.sym_gen] = _pgm_sgen_update(converter, grid, input_data, steps)
    start = time.perf_counter()
    model.calculate_power_flow(
        symmetric=True, error_tolerance=1e-10, max_iterations=50,
        calculation_method=getattr(pgm.CalculationMethod, method), update_data=update,
        threading=1, output_component_types={pgm.ComponentType.node: ["u_pu"]})
    return (time.perf_counter() - start) * 1e3 / steps


def _pgm_load_update(converter, grid, input_data, steps):
    import power_grid_model as pgm

    loads = grid.peer_net.load.index
    ids = np.array([converter.get_id("load", int(i), name="const_power") for i in loads])
    update = pgm.initialize_array(pgm.DatasetType.update, pgm.ComponentType.sym_load,
                                  (steps, len(ids)))
    update["id"] = ids
    update["p_specified"] = grid.load_p_mw[:steps] * 1e6
    update["q_specified"] = grid.load_q_mvar[:steps] * 1e6
    return update


def _pgm_sgen_update(converter, grid, input_data, steps):
    import power_grid_model as pgm

    ids = np.array([converter.get_id("sgen", int(i)) for i in grid.peer_net.sgen.index])
    update = pgm.initialize_array(pgm.DatasetType.update, pgm.ComponentType.sym_gen,
                                  (steps, len(ids)))
    update["id"] = ids
    update["p_specified"] = grid.sgen_p_mw[:steps] * 1e6
    update["q_specified"] = 0.0
    return update


def attempt(call):
    """``call()``'s value, or ``'failed: <reason>'`` (never raises)."""
    try:
        return call()
    except Exception as error:  # a peer failing must not stop the run
        reason = f"{type(error).__name__}: {error}".replace("|", "/").replace("\n", " ")
        return f"failed: {reason[:80]}"


# ----------------------------------------------------------------------------- report


SINGLE_PEERS = ("pp nr", "pp bfsw", "ls2g ac_pf")
BATCH_PEERS = ("ls2g TS", "pgm ic", "pgm nr")


def bench_grid(grid: BenchGrid, repeat: int, steps: int, peer_steps: int) -> dict:
    peer_steps = min(peer_steps, len(grid.load_p_mw))
    row = {"grid": grid.name, "buses": grid.n_buses}
    ours = attempt(lambda: time_ours(grid, repeat, min(steps, len(grid.p_kw))))
    if isinstance(ours, dict):
        row.update(ours)
    else:
        row.update({key: ours for key in ("ours handle", "ours wrapper", "ours batch",
                                          "newton handle", "newton batch")})
    row["pp nr"] = attempt(lambda: time_pandapower(grid, "nr", repeat))
    row["pp bfsw"] = attempt(lambda: time_pandapower(grid, "bfsw", repeat))
    row["ls2g ac_pf"] = attempt(lambda: time_lightsim_single(grid, repeat))
    row["ls2g TS"] = attempt(lambda: time_lightsim_batch(grid, peer_steps))
    row["pgm ic"] = attempt(lambda: time_pgm_batch(grid, "iterative_current", peer_steps))
    row["pgm nr"] = attempt(lambda: time_pgm_batch(grid, "newton_raphson", peer_steps))
    row.update(speed_ups(row))
    return row


def speed_ups(row: dict) -> dict:
    """Ratios (peer time / our time): single vs pp nr and vs the best single-solve peer; batch
    per step vs pp nr and vs the best batch peer."""
    def ratio(peer, ours):
        return peer / ours if _is_time(peer) and _is_time(ours) else "n/a"

    best_single = min((row[k] for k in SINGLE_PEERS if _is_time(row[k])), default="n/a")
    best_batch = min((row[k] for k in BATCH_PEERS if _is_time(row[k])), default="n/a")
    return {
        "single: x pp nr": ratio(row["pp nr"], row["ours handle"]),
        "single: x best peer": ratio(best_single, row["ours handle"]),
        "batch: x pp nr": ratio(row["pp nr"], row["ours batch"]),
        "batch: x best peer": ratio(best_batch, row["ours batch"]),
        "newton batch: x ls2g TS": ratio(row["ls2g TS"], row["newton batch"]),
    }


def _is_time(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def markdown_table(rows: list[dict]) -> str:
    columns = list(rows[0])
    lines = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(_cell(row[c]) for c in columns) + " |")
    return "\n".join(lines)


def _cell(value) -> str:
    if isinstance(value, str) or isinstance(value, (int, np.integer)):
        return str(value)
    return f"{value:.4g}"


def machine_description() -> str:
    import lightsim2grid
    import pandapower
    import simbench
    from importlib.metadata import version

    def package(name):
        try:
            return version(name)
        except Exception:
            return "not installed"

    return "\n".join([
        f"- CPU: {cpu_model()} ({os.cpu_count()} logical cores), {platform.machine()}, "
        f"{platform.system()} {platform.release()}",
        f"- Python {platform.python_version()}; numpy {np.__version__}; pandas {pd.__version__}",
        f"- dercoord {dercoord.__version__} (commit {git_commit() or 'uncommitted'}); pandapower "
        f"{pandapower.__version__}; simbench {simbench.__version__}; lightsim2grid "
        f"{lightsim2grid.__version__}; power-grid-model {package('power-grid-model')}; "
        f"power-grid-model-io {package('power-grid-model-io')}",
    ])


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, cwd=Path(__file__).parent, check=True)
        return out.stdout.strip() or None
    except (OSError, subprocess.CalledProcessError):
        return None


def machine_folder() -> str:
    slug = re.sub(r"[^a-z0-9]+", "-", f"{cpu_model()} {os.cpu_count()}cores".lower()).strip("-")
    return slug or platform.node()


def write_result(text: str) -> Path:
    folder = Path(__file__).resolve().parent / "results" / machine_folder()
    folder.mkdir(parents=True, exist_ok=True)
    stem = dt.date.today().isoformat() + (f"-{git_commit()}" if git_commit() else "")
    path = folder / f"{stem}.md"
    path.write_text(text)
    return path


# ----------------------------------------------------------------------------- main


def parse_arguments(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--grids", nargs="+", help=f"SimBench codes and/or '{IEEE}' (or 'ieee')")
    parser.add_argument("--all", action="store_true", help="all 18 SimBench LV grids")
    parser.add_argument("--repeat", type=int, default=20,
                        help="single-solve repetitions (median; pandapower: repeat/4, >= 3)")
    parser.add_argument("--steps", type=int, default=YEAR_STEPS,
                        help="steps of our batched solve (default: a year, 35136)")
    parser.add_argument("--peer-steps", type=int, default=2_880,
                        help="steps of the peers' batched solves (default 2880 = 30 days)")
    return parser.parse_args(argv)


def selected_grids(args) -> list[str]:
    if args.grids:
        return [IEEE if g in ("ieee", IEEE) else g for g in args.grids]
    codes = dsb.LV_GRID_CODES if args.all else [c for c in dsb.LV_GRID_CODES if "--2-" in c]
    return [*codes, IEEE]


def quiet_peer_logging() -> None:
    """power-grid-model-io logs a warning per ignored zero-sequence field; keep the table clean."""
    import logging

    import structlog

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.ERROR))


def main(argv=None) -> int:
    args = parse_arguments(argv)
    attempt(quiet_peer_logging)
    rows = []
    for name in selected_grids(args):
        start = time.perf_counter()
        grid = ieee_grid(max(args.steps, args.peer_steps)) if name == IEEE else simbench_grid(name)
        rows.append(bench_grid(grid, args.repeat, args.steps, args.peer_steps))
        print(f"{name}: done in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    header = (f"# Power-flow timings ({dt.date.today().isoformat()})\n\n"
              f"Times in ms (batch columns: ms per step; ours over {args.steps} steps, peers over "
              f"{args.peer_steps}); 'x' columns: peer time / our time.\n\n")
    text = header + markdown_table(rows) + "\n\n" + machine_description() + "\n"
    print(text)
    print(f"written to {write_result(text)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
