"""Shared fixtures for the Python power-flow tests.

- ``simbench_grid(code)``: a SimBench net with its case and absolute profiles, loaded once per
  session; the nets are pickled in pytest's cache directory (``.pytest_cache/d/simbench_nets``,
  keyed by code and versions), so only the first run pays ~5 s per grid for the CSV data.
- ``run_pandapower(net)``: the reference, Newton-Raphson with pandapower's own solver
  (``lightsim2grid=False``), tight tolerance, voltage angles and the T transformer model.
- ``pandapower_deviations(result, net, case)`` / ``assert_matches_pandapower``: largest
  differences of voltages, angles, loadings and losses, bus by bus through the importer's
  bus -> node map.
"""
from __future__ import annotations

import copy
import os
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest

from dercoord.importers.pandapower import from_pandapower
from dercoord.importers import simbench as dsb

#: Agreement required with pandapower NR (the brief's tolerances).
TOLERANCES = {"vm_pu": 1e-6, "va_degree": 1e-4, "loading_percent": 1e-3, "losses_mw": 1e-6}

_DEVIATION_LOG: list[dict] = []


@dataclass
class SimbenchGrid:
    """A SimBench grid: the net (modify a copy), its imported case and absolute profiles."""

    code: str
    net: object
    case: dict
    profiles: dict

    def fresh_net(self):
        """A deep copy of the net, safe to modify."""
        return copy.deepcopy(self.net)


@pytest.fixture(scope="session")
def simbench_grid(request):
    """Function code -> SimbenchGrid, cached for the session and on disk.

    On a cold cache, the grids the session's tests ask for are first loaded by a pool of two
    processes (SimBench's CSV parsing is single-threaded and takes ~5 s per grid).
    """
    cache_dir = request.config.cache.mkdir("simbench_nets")
    _prefetch_in_parallel(_requested_codes(request.session), cache_dir)
    loaded: dict[str, SimbenchGrid] = {}

    def get(code: str) -> SimbenchGrid:
        if code not in loaded:
            net = dsb.load_simbench(code, cache_dir=cache_dir)
            loaded[code] = SimbenchGrid(code, net, from_pandapower(net, name=code),
                                        dsb.absolute_profiles(net))
        return loaded[code]

    return get


def _requested_codes(session) -> list[str]:
    codes = {item.callspec.params["code"] for item in session.items
             if hasattr(item, "callspec") and "code" in item.callspec.params}
    return sorted(codes)


def _prefetch_in_parallel(codes: list[str], cache_dir) -> None:
    missing = [c for c in codes if not dsb.cache_path(cache_dir, c).exists()]
    if len(missing) < 2:
        return
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=min(2, os.cpu_count() or 1)) as pool:
        list(pool.map(_load_into_cache, missing, [str(cache_dir)] * len(missing)))


def _load_into_cache(code: str, cache_dir: str) -> None:
    dsb.load_simbench(code, cache_dir=cache_dir)


def run_pandapower(net, *, algorithm: str = "nr", init: str = "dc") -> None:
    """pandapower's reference solve, results in ``net.res_*`` (raises if it fails)."""
    import pandapower

    pandapower.runpp(net, algorithm=algorithm, lightsim2grid=False, tolerance_mva=1e-11,
                     calculate_voltage_angles=True, trafo_model="t", trafo_loading="current",
                     init=init, max_iteration=100, numba=False)


def pandapower_deviations(result, net, case: dict) -> dict[str, float]:
    """Largest |ours - pandapower| of vm (pu), va (deg), line/trafo loading (%), losses (MW).

    Every in-service pandapower bus is compared with the node it was fused into.
    """
    node_of_bus = {int(b): n for b, n in case["meta"]["pandapower"]["node_of_bus"].items()}
    buses = np.array(sorted(node_of_bus))
    nodes = np.array([node_of_bus[b] for b in buses])
    ours_bus = result.res_bus.loc[nodes]
    theirs_bus = net.res_bus.loc[buses]
    lines = result.res_line.index
    trafos = result.res_trafo.index
    losses_mw = net.res_line.pl_mw.sum() + net.res_trafo.pl_mw.sum()
    return {
        "vm_pu": _max_abs(ours_bus.vm_pu.to_numpy() - theirs_bus.vm_pu.to_numpy()),
        "va_degree": _max_abs(_wrap_deg(ours_bus.va_degree.to_numpy()
                                        - theirs_bus.va_degree.to_numpy())),
        "loading_percent": max(
            _max_abs(result.res_line.loading_percent.to_numpy()
                     - net.res_line.loading_percent.loc[lines].to_numpy()),
            _max_abs(result.res_trafo.loading_percent.to_numpy()
                     - net.res_trafo.loading_percent.loc[trafos].to_numpy())),
        "losses_mw": abs(result.losses_kw / 1e3 - losses_mw),
        "p_branch_mw": max(
            _max_abs(result.res_line.p_from_mw.to_numpy()
                     - net.res_line.p_from_mw.loc[lines].to_numpy()),
            _max_abs(result.res_trafo.p_hv_mw.to_numpy()
                     - net.res_trafo.p_hv_mw.loc[trafos].to_numpy())),
    }


def _max_abs(values: np.ndarray) -> float:
    return float(np.max(np.abs(values))) if len(values) else 0.0


def _wrap_deg(delta_deg: np.ndarray) -> np.ndarray:
    return (delta_deg + 180.0) % 360.0 - 180.0


def assert_matches_pandapower(result, net, case: dict, *, label: str) -> dict[str, float]:
    """Assert the tolerances of :data:`TOLERANCES`; logs the deviations for the summary."""
    assert result.converged, f"{label}: {result.status}"
    deviations = pandapower_deviations(result, net, case)
    _DEVIATION_LOG.append({"case": label, **deviations})
    failed = {k: v for k, v in deviations.items() if k in TOLERANCES and v > TOLERANCES[k]}
    assert not failed, f"{label}: deviations above tolerance {failed} (tolerances {TOLERANCES})"
    return deviations


def pytest_terminal_summary(terminalreporter):
    """Print the largest deviation per grid (max over its steps) after the run."""
    if not _DEVIATION_LOG:
        return
    log = pd.DataFrame(_DEVIATION_LOG)
    log["grid"] = log["case"].str.split("@").str[0]
    table = log.groupby("grid", sort=False).agg(
        steps=("case", "size"), vm_pu=("vm_pu", "max"), va_degree=("va_degree", "max"),
        loading_percent=("loading_percent", "max"), losses_mw=("losses_mw", "max"),
        p_branch_mw=("p_branch_mw", "max"))
    terminalreporter.section("largest deviations from pandapower NR")
    terminalreporter.write_line(table.to_string(float_format=lambda v: f"{v:.2e}"))


#: The closed-loop test grid: 1-LV-rural1--2-sw (13 households) with limits tightened so that
#: its 100 % winter day violates both (docs/scenario.md).
RURAL1 = "1-LV-rural1--2-sw"
RURAL1_LIMITS = {"v_min_pu": 1.006, "v_max_pu": 1.1, "loading_max_percent": 50.0}


@pytest.fixture(scope="session")
def rural1_day(simbench_grid):
    """(scenario, year scan, worst winter window, uncontrolled run, controlled run) of the
    tightened rural1 grid, shared by the loop and step-session tests (~5 s once)."""
    from dercoord.loop import LoopOptions, run_window, worst_winter_window, year_scan
    from dercoord.scenario import build_scenario

    scenario = build_scenario(RURAL1, net=simbench_grid(RURAL1).fresh_net(), limits=RURAL1_LIMITS)
    scan, _ = year_scan(scenario)
    window = worst_winter_window(scan, scenario)
    uncontrolled = run_window(scenario, window, LoopOptions(control=False, progress=False))
    controlled = run_window(scenario, window, LoopOptions(control=True, progress=False))
    return scenario, scan, window, uncontrolled, controlled
