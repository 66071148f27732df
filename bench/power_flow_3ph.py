"""Unbalanced power-flow timing: dercoord's three-phase sweep and Newton against OpenDSS,
power-grid-model and pandapower, on the IEEE European LV feeder and a SimBench grid.

Run from the repository root (after ``pip install .``)::

    python bench/power_flow_3ph.py                    # IEEE feeder + 1-LV-rural2--2-sw
    python bench/power_flow_3ph.py --repeat 50 --grid 1-LV-semiurb4--2-sw --year-steps 35136

What each row times (median over ``--repeat`` calls; batch rows: total / steps):

- ``dercoord sweep`` / ``dercoord newton``: ``Case.handle.power_flow_3ph(p_kw, q_kvar,
  method=...)`` with numpy inputs (C++ solve and result arrays); ``... batch``:
  ``handle.power_flow_3ph_batch`` over the IEEE feeder's 1,440 load-shape minutes
  (``dercoord.importers.opendss.load_shape_injections``) or the SimBench grid's year;
- ``opendss re-solve``: ``opendssdirect`` ``Solution.Solve()`` of the compiled circuit at one
  time (its own solution as the start); ``opendss time series``: ``set mode=yearly number=1440
  stepsize=1m`` and one ``solve``, per step;
- ``pgm ic`` / ``pgm nr``: power-grid-model asymmetric power flow (``iterative_current``,
  ``newton_raphson``, ``threading=1``) of the model ``tests/python/pgm_reference.py`` builds
  from the dercoord case, single calls and one batch over the same steps (asym_load updates);
- ``pandapower runpp_3ph``: on ``pandapower.networks.ieee_european_lv_asymmetric("on_peak_566")``
  and on the phased SimBench net, everything included. pandapower's copy of the IEEE feeder has
  wrong phase b / c reactive loads and ``runpp_3ph`` is no reference (docs/three_phase.md); it
  is timed because it is what a pandapower user would run.

Every tool solves to 1e-10 (pandapower: its default 1e-8 MVA). The largest voltage difference
of each dercoord engine from OpenDSS (IEEE) and PGM (both grids) is printed next to the times,
so a fast wrong answer shows. Times are wall-clock on the machine printed at the top; say
whether other work was running.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests", "python"))

import dercoord  # noqa: E402
from dercoord.importers.opendss import load_shape_injections  # noqa: E402
from machine import describe_machine  # noqa: E402  (bench/machine.py)

IEEE_MASTER = os.path.join(HERE, "..", "examples", "ieee_eu_lv_opendss", "Master.dss")
MINUTE = 566  # the usual on-peak snapshot: time_step 565 (OpenDSS counts minutes from 1)


def median_s(fn, repeat: int) -> float:
    fn()  # warm-up (caches, lazy imports)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def row(label: str, seconds: float, steps: int = 1, dv: float | None = None,
        ref_s: float | None = None) -> None:
    per = seconds / steps * 1e3
    ratio = f"{ref_s / (seconds / steps):8.1f}x" if ref_s else " " * 9
    err = f"   max|dV| {dv:.1e} pu" if dv is not None else ""
    print(f"  {label:34s} {per:10.3f} ms{'/step' if steps > 1 else '     '} {ratio}{err}")


# --------------------------------------------------------------------------------- dercoord

def ours(case: dercoord.Case, p_kw, q_kvar, p_batch, q_batch, repeat: int):
    h = case.handle
    out = {}
    for method in ("sweep", "newton"):
        r = h.power_flow_3ph(p_kw, q_kvar, method=method)
        assert r.converged, (method, r.status)
        out[method] = (median_s(lambda: h.power_flow_3ph(p_kw, q_kvar, method=method), repeat),
                       np.asarray(r.vm_pu))
        t = time.perf_counter()
        b = h.power_flow_3ph_batch(p_batch, q_batch, method=method)
        out[method + " batch"] = (time.perf_counter() - t, b)
        assert b.n_not_converged == 0, (method, b.n_not_converged)
    return out


# --------------------------------------------------------------------------------- OpenDSS

def opendss_times(repeat: int, steps: int) -> tuple[float, float]:
    import opendssdirect as dss

    from opendss_reference import compile_model

    compile_model(IEEE_MASTER)
    dss.Text.Command("set tolerance=1e-10 maxiterations=100")
    dss.Text.Command(f"set mode=yearly stepsize=1m number=1 hour=0 sec={60 * MINUTE}")
    dss.Solution.Solve()
    resolve = median_s(dss.Solution.Solve, repeat)
    compile_model(IEEE_MASTER)
    dss.Text.Command("set tolerance=1e-10 maxiterations=100")
    dss.Text.Command(f"set mode=yearly stepsize=1m number={steps} hour=0 sec=0")
    t = time.perf_counter()
    dss.Solution.Solve()
    series = (time.perf_counter() - t) / steps
    return resolve, series


# --------------------------------------------------------------------------------- PGM

def pgm_times(case_dict: dict, p_batch, q_batch, repeat: int, p_single=None, q_single=None) -> dict:
    """Single calls solve ``p_single`` / ``q_single`` (default: the batch's first step)."""
    from power_grid_model import CalculationMethod, ComponentType, PowerGridModel, initialize_array

    from pgm_reference import build_pgm

    p0 = p_batch[0] if p_single is None else p_single
    q0 = q_batch[0] if q_single is None else q_single
    data, _, _ = build_pgm(case_dict, p0, q0)
    model = PowerGridModel(data, system_frequency=float(case_dict.get("f_hz", 50.0)))
    loads = data[ComponentType.asym_load]
    # asym_load rows are the case's nodes with an injection, in build_pgm's order (node ids).
    position = {n["id"]: i for i, n in enumerate(case_dict["nodes"])}
    rows = np.array([position[int(node)] for node in loads["node"]])
    steps = p_batch.shape[0]
    update = initialize_array("update", ComponentType.asym_load, (steps, len(loads)))
    update["id"] = loads["id"]
    # Generation positive in dercoord, consumption positive in a PGM load (W, var).
    update["p_specified"] = -p_batch[:, rows, :] * 1e3
    update["q_specified"] = -q_batch[:, rows, :] * 1e3
    out = {}
    for name, method in (("ic", CalculationMethod.iterative_current),
                         ("nr", CalculationMethod.newton_raphson)):
        def single(method=method):
            return model.calculate_power_flow(symmetric=False, error_tolerance=1e-10,
                                              max_iterations=100, calculation_method=method,
                                              output_component_types=[ComponentType.node])
        vm = np.asarray(single()[ComponentType.node]["u_pu"])
        out[name] = (median_s(single, repeat), vm)
        t = time.perf_counter()
        model.calculate_power_flow(symmetric=False, error_tolerance=1e-10, max_iterations=100,
                                   calculation_method=method, threading=1,
                                   update_data={ComponentType.asym_load: update},
                                   output_component_types=[ComponentType.node])
        out[name + " batch"] = time.perf_counter() - t
    return out


def pandapower_ieee_s(repeat: int) -> float:
    import pandapower as pp
    import pandapower.networks as pn

    net = pn.ieee_european_lv_asymmetric("on_peak_566")
    return median_s(lambda: pp.runpp_3ph(net), max(1, repeat // 5))


# --------------------------------------------------------------------------------- grids

def bench_ieee(repeat: int) -> None:
    case_dict = dercoord.from_opendss(IEEE_MASTER, time_step=MINUTE - 1)
    case = dercoord.Case.from_dict(case_dict)
    p_kw, q_kvar = case.handle.scheduled_injections_3ph()
    p_batch, q_batch = load_shape_injections(IEEE_MASTER)
    steps = p_batch.shape[0]
    print(f"\nIEEE European LV feeder: {case.handle.n_nodes} nodes, {len(case_dict['households'])} "
          f"single-phase loads, minute {MINUTE}; batch: {steps} minutes of its load shapes")
    from opendss_reference import solve_opendss

    ref = solve_opendss(MINUTE - 1)  # its 0-based load-shape index, as time_step above
    names = [n["name"].lower() for n in case_dict["nodes"]]
    have = [i for i, name in enumerate(names) if name in ref]
    ref_vm = np.array([ref[names[i]] for i in have])

    def dv(vm):
        return float(np.nanmax(np.abs(vm[have] - ref_vm)))

    o = ours(case, p_kw, q_kvar, p_batch, q_batch, repeat)
    dss_resolve, dss_series = opendss_times(repeat, steps)
    print("  single solve")
    row("opendss re-solve", dss_resolve)
    for method in ("sweep", "newton"):
        row(f"dercoord {method}", o[method][0], dv=dv(o[method][1]), ref_s=dss_resolve)
    pg = pgm_times(case_dict, p_batch, q_batch, repeat, p_kw, q_kvar)  # single: minute 566 too
    for name in ("ic", "nr"):
        row(f"pgm {name}", pg[name][0], dv=dv(pg[name][1]), ref_s=dss_resolve)
    row("pandapower runpp_3ph (its own copy)", pandapower_ieee_s(repeat), ref_s=dss_resolve)
    print(f"  batch of {steps} steps (ratio: OpenDSS time series / tool)")
    row("opendss time series", dss_series * steps, steps)
    for method in ("sweep", "newton"):
        row(f"dercoord {method} batch", o[method + " batch"][0], steps, ref_s=dss_series)
    for name in ("ic", "nr"):
        row(f"pgm {name} batch", pg[name + " batch"], steps, ref_s=dss_series)


def bench_simbench(code: str, repeat: int, year_steps: int) -> None:
    from dercoord.scan import year_scan
    from dercoord.scenario import build_scenario

    from pgm_reference import solve_pgm

    scenario = build_scenario(code)
    phased = dercoord.assign_phases(scenario.case.data, method="round_robin", seed=0)
    case = dercoord.Case.from_dict(phased)
    p_kw, q_kvar = case.handle.scheduled_injections_3ph()
    print(f"\n{code}: {case.handle.n_nodes} nodes, {scenario.n_households} households "
          f"(base loads, EVs and PV single-phase, round robin; heat pumps three-phase)")
    steps = min(year_steps, scenario.n_steps)
    scan, _ = year_scan(scenario, phased_case=phased) if steps == scenario.n_steps else (None, None)
    vm_pgm, _ = solve_pgm(phased, p_kw, q_kvar, method="newton_raphson")

    def dv(vm):
        return float(np.nanmax(np.abs(vm - vm_pgm)))

    h = case.handle
    pgm_single = pgm_times(phased, p_kw[None], q_kvar[None], repeat)
    print("  single solve (ratio: PGM iterative current / tool)")
    ref = pgm_single["ic"][0]
    for method in ("sweep", "newton"):
        r = h.power_flow_3ph(p_kw, q_kvar, method=method)
        row(f"dercoord {method}", median_s(lambda: h.power_flow_3ph(p_kw, q_kvar, method=method),
                                           repeat), dv=dv(np.asarray(r.vm_pu)), ref_s=ref)
    for name in ("ic", "nr"):
        row(f"pgm {name}", pgm_single[name][0], dv=dv(pgm_single[name][1]), ref_s=ref)
    if scan is not None:
        print(f"  the year in three phases ({scenario.n_steps} steps, year_scan): "
              f"{scan.seconds_power_flow:.2f} s power flow, {scan.seconds_total:.2f} s with "
              f"injections and tables")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--grid", default="1-LV-rural2--2-sw")
    ap.add_argument("--year-steps", type=int, default=35136,
                    help="SimBench: run the year scan when this is the whole year")
    ap.add_argument("--skip-ieee", action="store_true")
    args = ap.parse_args()
    print(describe_machine())
    if not args.skip_ieee:
        bench_ieee(args.repeat)
    bench_simbench(args.grid, args.repeat, args.year_steps)


if __name__ == "__main__":
    main()
