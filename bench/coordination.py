"""Time one coordination step: dercoord (Ipopt) vs CVXPY + Clarabel on the identical model.

For each grid (stressed winter-evening snapshot, 100% EV/HP/PV, tests/python/coordination_cases):
- dercoord solve alone (C++ timings_s.solve, all rounds) and end to end through Python
  (run_step wall time: power flow, build, solve, re-check, result dict);
- CVXPY + Clarabel: first solve including canonicalisation, and a DPP re-solve with new
  parameter values (same grid);
and prints medians, ratios, Ipopt iterations, grid size, machine, next to the paper's 4 s.
No timing is asserted anywhere. Also the IEEE European LV feeder (pandapower's ieee_european_lv_asymmetric('on_peak_566'),
positive-sequence via dercoord.importers.pandapower.balanced_equivalent, the same devices), and
pandapower's runopp on an active-power-only version of the SimBench problem where practical
(controllable EV / HP loads, same limits; its own AC OPF, not the same model: a reference for
the order of magnitude only). Writes the table to bench/results/<machine>/<date>-coordination.md.
Also prints Clarabel's iteration count and dercoord's solve time per Ipopt iteration;
synthetic long feeders (chain-2000, chain-10000; see chain_feeder) run when named in --grids.
--line-search solves with Ipopt's filter line search instead of Mehrotra's predictor-corrector
(coordination option mehrotra false; docs/coordination.md, "Barrier method"), --cone-form picks
the cone row's form (option cone_form).
--no-reduce-chains solves the full model (coordination option reduce_chains false) instead of
the chain-reduced one (docs/coordination.md, "Chain reduction").
Usage: python bench/coordination.py [--repeat N] [--no-runopp] [--no-reduce-chains] [--line-search]
       [--cone-form product|convex] [--grids G ...]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests", "python"))

import coordination_cases as cases  # noqa: E402
from reference_socp import ReferenceSocp  # noqa: E402

from dercoord import _core  # noqa: E402
from machine import describe_machine  # noqa: E402  (bench/machine.py)

GRIDS = ["1-LV-rural2--2-sw", "1-LV-rural3--2-sw", "1-LV-semiurb4--2-sw", "ieee-eu-lv"]
# Synthetic long feeders ("chain-N", any N >= 200): not in the default list (CVXPY's first
# solve alone takes tens of seconds at 10,000 nodes); pass them with --grids.
SYNTHETIC = ["chain-2000", "chain-10000"]
PAPER_OPT_S = 4.0
# What a user would run: Clarabel at its own defaults (the tests' reference solves tighter).
CLARABEL_DEFAULTS = {"tol_gap_abs": 1e-8, "tol_gap_rel": 1e-8, "tol_feas": 1e-8,
                     "equilibrate_enable": True}


def chain_feeder(n_nodes: int, seed: int = 3) -> dict:
    """A 0.4 kV chain of n_nodes - 1 equal cable sections (0.08 + j0.04 ohm in total, 1500 A),
    slack at 1.0 pu, ~100 households spread evenly along it (0.5-2 kW, every other one with a
    3.68 kW EV): the far end sags to ~0.915 pu against v_min 0.95, so the EVs are curtailed.
    The same electrical feeder whatever n_nodes: only the number of injection-free sections
    between households grows (what a long-feeder model has to cope with)."""
    rng = np.random.default_rng(seed)
    every = max(1, n_nodes // 100)
    households = []
    for k, node in enumerate(range(every, n_nodes, every)):
        households.append({
            "id": k, "node": node, "p_load_kw": float(rng.uniform(0.5, 2.0)), "q_load_kvar": 0.1,
            "ev": {"s_kva": 11.0, "p_sched_kw": 3.68 if k % 2 == 0 else 0.0,
                   "soc": float(rng.uniform(0.0, 1.0)), "pf_min": 0.9}})
    return {
        "format": "dercoord-case", "version": 1, "name": f"chain {n_nodes}",
        "nodes": [{"id": i, "vn_kv": 0.4} for i in range(n_nodes)],
        "slack": {"node": 0, "vm_pu": 1.0},
        "lines": [{"id": i, "from_node": i, "to_node": i + 1, "r_ohm": 0.08 / (n_nodes - 1),
                   "x_ohm": 0.04 / (n_nodes - 1), "i_max_a": 1500.0} for i in range(n_nodes - 1)],
        "households": households,
        "limits": {"v_min_pu": 0.95, "v_max_pu": 1.05, "loading_max_percent": 100.0},
    }


def grid_case(code: str) -> dict:
    if code == "ieee-eu-lv":
        return cases.ieee_winter_evening()
    if code.startswith("chain-"):
        return chain_feeder(int(code.split("-", 1)[1]))
    return cases.winter_evening(code)


def runopp_s(code: str, case: dict, repeat: int) -> float | None:
    """Median pandapower runopp time on an active-power-only version of the problem: each
    household's EV and HP as one controllable load between 0 and its schedule (cost = its
    curtailment cost), fixed loads as they are, the same voltage / loading limits."""
    try:
        import pandapower as pp
        net = cases.apply_setpoints_to_pandapower(code, case, {
            h["id"]: {"p_ev_kw": 0.0, "q_ev_kvar": 0.0, "p_hp_kw": 0.0, "q_hp_kvar": 0.0,
                      "p_pv_kw": 0.0, "q_pv_kvar": 0.0} for h in case["households"]})
        lim = case.get("limits", {})
        net.bus["min_vm_pu"] = lim.get("v_min_pu", 0.9)
        net.bus["max_vm_pu"] = lim.get("v_max_pu", 1.1)
        net.line["max_loading_percent"] = lim.get("loading_max_percent", 100.0)
        net.trafo["max_loading_percent"] = lim.get("loading_max_percent", 100.0)
        net.ext_grid["controllable"] = True
        bus_of = {n["id"]: n["id"] for n in case["nodes"]}
        for h in case["households"]:
            p = h["ev"]["p_sched_kw"] + h["hp"]["p_set_kw"]
            if p <= 0:
                continue
            k = pp.create_load(net, bus_of[h["node"]], p_mw=p / 1e3, controllable=True,
                               min_p_mw=0.0, max_p_mw=p / 1e3, min_q_mvar=0.0, max_q_mvar=0.0)
            pp.create_poly_cost(net, k, "load", cp1_eur_per_mw=-100.0)
        pp.create_poly_cost(net, net.ext_grid.index[0], "ext_grid", cp1_eur_per_mw=0.0)
        ts = []
        for _ in range(max(1, min(repeat, 5))):
            t = time.perf_counter()
            pp.runopp(net, verbose=False)
            ts.append(time.perf_counter() - t)
        return statistics.median(ts)
    except Exception as e:  # noqa: BLE001 -- a reference only: report, do not fail the bench
        print(f"  runopp on {code}: not run ({type(e).__name__}: {e})")
        return None


def step_inputs(case: dict) -> dict:
    """The case's per-household values as StepSession.step's arrays (household order)."""
    hh = case["households"]

    def column(device: str | None, key: str) -> np.ndarray:
        return np.array([float((h if device is None else h.get(device, {})).get(key, 0.0))
                         for h in hh])

    step = case.get("step", {})
    return {"p_load_kw": column(None, "p_load_kw"), "q_load_kvar": column(None, "q_load_kvar"),
            "pv_p_fore_kw": column("pv", "p_fore_kw"), "ev_p_sched_kw": column("ev", "p_sched_kw"),
            "ev_soc": column("ev", "soc"), "hp_p_set_kw": column("hp", "p_set_kw"),
            "hp_temp_dev_degc": column("hp", "temp_dev_degc"), "t": int(step.get("t", 1)),
            "t_max": int(step.get("t_max", 96))}


def session_step_s(handle, case: dict, repeat: int) -> tuple[float, float]:
    """Median wall time and solve time of StepSession.step on the same inputs (kept
    structure, cold solves: what the closed loop pays per coordinated step)."""
    session = _core.StepSession(handle)
    inputs = step_inputs(case)
    session.step(**inputs)  # the first step builds the structure
    e2e, solve = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        r = session.step(**inputs)
        e2e.append(time.perf_counter() - t)
        solve.append(r.timings_s["solve"])
    return statistics.median(e2e), statistics.median(solve)


def bench_grid(code: str, repeat: int, with_runopp: bool, options: dict) -> dict:
    case = grid_case(code)
    # The case's coordination object reaches run_step and StepSession alike.
    case.setdefault("coordination", {}).update(options)
    handle = _core.CaseHandle.from_json(json.dumps(case))
    solve_s, e2e_s, iters = [], [], 0
    for _ in range(repeat):
        t = time.perf_counter()
        r = _core.run_step(handle)
        e2e_s.append(time.perf_counter() - t)
        solve_s.append(r["timings_s"]["solve"])
        iters = r["iterations"]
    session_e2e_s, session_solve_s = session_step_s(handle, case, repeat)
    cvx_first, clarabel_iterations, cvx_resolve = float("nan"), "-", [float("nan")]
    try:
        t = time.perf_counter()
        ref = ReferenceSocp(case)
        ref.solve(case, **CLARABEL_DEFAULTS)
        cvx_first = time.perf_counter() - t
        clarabel_iterations = ref.problem.solver_stats.num_iters
        cvx_resolve = []
        for _ in range(repeat):
            t = time.perf_counter()
            ref.solve(case, **CLARABEL_DEFAULTS)
            cvx_resolve.append(time.perf_counter() - t)
    except MemoryError as e:  # CVXPY's canonicalisation of a 10,000-node chain needs ~26 GiB
        print(f"  CVXPY on {code}: not run ({type(e).__name__})")
    return {
        "grid": code, "nodes": handle.n_nodes, "households": handle.n_households,
        "status": r["status"], "rounds": len(r["rounds"]), "iterations": iters,
        "model_nodes": r["model_size"]["model_nodes"],
        "clarabel_iterations": clarabel_iterations,
        "solve_s": statistics.median(solve_s), "e2e_s": statistics.median(e2e_s),
        "session_e2e_s": session_e2e_s, "session_solve_s": session_solve_s,
        "cvx_first_s": cvx_first, "cvx_dpp_s": statistics.median(cvx_resolve),
        "runopp_s": (runopp_s(code, case, repeat)
                     if with_runopp and code.startswith("1-LV-") else None),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--grids", nargs="*", default=GRIDS)
    ap.add_argument("--no-runopp", action="store_true")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--no-reduce-chains", action="store_true")
    ap.add_argument("--line-search", action="store_true")
    ap.add_argument("--cone-form", choices=("product", "convex"))
    args = ap.parse_args()
    defaults = _core.defaults()["coordination"]
    options = {"reduce_chains": not args.no_reduce_chains,
               "cone_form": args.cone_form or defaults["cone_form"],
               "mehrotra": defaults["mehrotra"] and not args.line_search}
    lines = [f"machine: {describe_machine()}; dercoord {_core.__version__}; Ipopt 3.11 + dercoord LDL' (SuiteSparse; default linear solver); "
             f"repeat {args.repeat}; coordination options "
             + ", ".join(f"{k} {v}" for k, v in options.items()),
             "",
             "e2e: run_step (one-off: case handle, structure built per call, result dict); "
             "session: StepSession.step (structure kept, typed result); 'not solve' is the "
             "share of the step's wall time outside Ipopt.",
             "",
             "| grid | nodes | model nodes | hh | Ipopt it | Clarabel it | rounds | solve ms | solve ms / it | "
             "e2e ms | not solve | session ms | not solve | cvx first ms | cvx DPP ms | runopp ms | "
             "cvx first/e2e | DPP/e2e | DPP/session | 4 s/e2e |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    print(lines[0])
    for code in args.grids:
        b = bench_grid(code, args.repeat, not args.no_runopp, options)
        ro = f"{1e3 * b['runopp_s']:.0f}" if b["runopp_s"] else "-"
        not_solve = 1.0 - b["solve_s"] / b["e2e_s"]
        session_not_solve = 1.0 - b["session_solve_s"] / b["session_e2e_s"]
        per_it = 1e3 * b["solve_s"] / max(1, b["iterations"])
        row = (f"| {b['grid']} | {b['nodes']} | {b['model_nodes']} | {b['households']} | "
               f"{b['iterations']} | "
               f"{b['clarabel_iterations']} | {b['rounds']} | {1e3 * b['solve_s']:.1f} | "
               f"{per_it:.2f} | {1e3 * b['e2e_s']:.1f} | "
               f"{100 * not_solve:.0f} % | {1e3 * b['session_e2e_s']:.1f} | "
               f"{100 * session_not_solve:.0f} % | "
               f"{1e3 * b['cvx_first_s']:.1f} | {1e3 * b['cvx_dpp_s']:.1f} | {ro} | "
               f"{b['cvx_first_s'] / b['e2e_s']:.2f} | {b['cvx_dpp_s'] / b['e2e_s']:.2f} | "
               f"{b['cvx_dpp_s'] / b['session_e2e_s']:.2f} | {PAPER_OPT_S / b['e2e_s']:.0f} |")
        print(row, flush=True)
        lines.append(row)
    lines.append(f"\nload at the end: {os.getloadavg()[0]:.1f}")
    if not args.no_write:
        import datetime
        host = platform.node() or "machine"
        out = os.path.join(HERE, "results", host)
        os.makedirs(out, exist_ok=True)
        path = os.path.join(out, f"{datetime.date.today().isoformat()}-coordination.md")
        with open(path, "w") as f:
            f.write("# Coordination step benchmark\n\n" + "\n".join(lines) + "\n")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
