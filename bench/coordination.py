"""Time one coordination step: dercoord (Ipopt) vs CVXPY + Clarabel on the identical model.

For each grid (stressed winter-evening snapshot, 100% EV/HP/PV, tests/python/coordination_cases):
- dercoord solve alone (C++ timings_s.solve, all rounds) and end to end through Python
  (run_step wall time: power flow, build, solve, re-check, result dict);
- CVXPY + Clarabel: first solve including canonicalisation, and a DPP re-solve with new
  parameter values (same grid);
and prints medians, ratios, Ipopt iterations, grid size, machine, next to the paper's 4 s.
No timing is asserted anywhere. Usage: python bench/coordination.py [--repeat N]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests", "python"))

import coordination_cases as cases  # noqa: E402
from reference_socp import ReferenceSocp  # noqa: E402

from dercoord import _core  # noqa: E402

GRIDS = ["1-LV-rural2--2-sw", "1-LV-rural3--2-sw", "1-LV-semiurb4--2-sw"]
PAPER_OPT_S = 4.0


def machine() -> str:
    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(l.split(":", 1)[1].strip() for l in f if l.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cpus, {platform.system()} {platform.release()}, load {os.getloadavg()[0]:.1f}"


def bench_grid(code: str, repeat: int) -> dict:
    case = cases.winter_evening(code)
    handle = _core.CaseHandle.from_json(json.dumps(case))
    solve_s, e2e_s, iters = [], [], 0
    for _ in range(repeat):
        t = time.perf_counter()
        r = _core.run_step(handle)
        e2e_s.append(time.perf_counter() - t)
        solve_s.append(r["timings_s"]["solve"])
        iters = r["iterations"]
    t = time.perf_counter()
    ref = ReferenceSocp(case)
    ref.solve(case)
    cvx_first = time.perf_counter() - t
    cvx_resolve = []
    for _ in range(repeat):
        t = time.perf_counter()
        ref.solve(case)
        cvx_resolve.append(time.perf_counter() - t)
    return {
        "grid": code, "nodes": handle.n_nodes, "households": handle.n_households,
        "status": r["status"], "rounds": len(r["rounds"]), "iterations": iters,
        "solve_s": statistics.median(solve_s), "e2e_s": statistics.median(e2e_s),
        "cvx_first_s": cvx_first, "cvx_dpp_s": statistics.median(cvx_resolve),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--grids", nargs="*", default=GRIDS)
    args = ap.parse_args()
    print(f"machine: {machine()}; dercoord {_core.__version__}; Ipopt 3.11 + MUMPS")
    print(f"{'grid':22} {'nodes':>5} {'hh':>4} {'it':>4} {'rnd':>3} {'solve ms':>9} {'e2e ms':>8} "
          f"{'cvx ms':>8} {'dpp ms':>8} {'cvx/e2e':>7} {'4s/e2e':>7}")
    for code in args.grids:
        b = bench_grid(code, args.repeat)
        print(f"{b['grid']:22} {b['nodes']:5d} {b['households']:4d} {b['iterations']:4d} "
              f"{b['rounds']:3d} {1e3 * b['solve_s']:9.1f} {1e3 * b['e2e_s']:8.1f} "
              f"{1e3 * b['cvx_first_s']:8.1f} {1e3 * b['cvx_dpp_s']:8.1f} "
              f"{b['cvx_dpp_s'] / b['e2e_s']:7.2f} {PAPER_OPT_S / b['e2e_s']:7.0f}")


if __name__ == "__main__":
    main()
