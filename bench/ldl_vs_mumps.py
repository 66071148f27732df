"""Linear solvers inside Ipopt: dercoord's LDL' (default) against MUMPS on every SimBench LV grid.

For each of the 18 SimBench LV grids (6 grids x scenarios 0-2), the winter-evening and the
summer-noon snapshot of tests/python/coordination_cases: one real-time step with each linear
solver (end to end through Python, median of --repeat runs), with status, Ipopt iterations,
re-check rounds, whether the re-check is clean, the objective difference and the time ratio.
Snapshots without a violation need no solve and are listed as such. No timing is asserted.
Usage: python bench/ldl_vs_mumps.py [--repeat N]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests", "python"))

import coordination_cases as cases  # noqa: E402

from dercoord import _core  # noqa: E402
from machine import describe_machine  # noqa: E402  (bench/machine.py)

CODES = [f"1-LV-{g}--{s}-sw" for g in ["rural1", "rural2", "rural3", "semiurb4", "semiurb5", "urban6"]
         for s in (0, 1, 2)]


def timed_step(handle, repeat: int, linear_solver: str) -> tuple[dict, float]:
    times, r = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        r = _core.run_step(handle, linear_solver=linear_solver)
        times.append(time.perf_counter() - t)
    return r, statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"machine: {describe_machine()}; dercoord {_core.__version__}; repeat {args.repeat}")
    print("| grid | snapshot | nodes | status | iterations (ldl / mumps) | rounds | clean | "
          "ldl ms | mumps ms | mumps / ldl | objective rel. diff |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    worst = 0.0
    for code in CODES:
        for make in (cases.winter_evening, cases.summer_noon):
            handle = _core.CaseHandle.from_json(json.dumps(make(code)))
            a, ta = timed_step(handle, args.repeat, "ldl")
            b, tb = timed_step(handle, args.repeat, "mumps")
            if not a["coordinated"]:
                print(f"| {code} | {make.__name__} | {handle.n_nodes} | no violation, no solve "
                      f"| - | - | - | - | - | - | - |")
                continue
            oa, ob = a["objective_eur_per_h"]["total"], b["objective_eur_per_h"]["total"]
            rel = abs(oa - ob) / abs(ob)
            worst = max(worst, rel)
            clean = a["after"]["violations"] == [] and b["after"]["violations"] == []
            print(f"| {code} | {make.__name__} | {handle.n_nodes} | {a['status']} / {b['status']} "
                  f"| {a['iterations']} / {b['iterations']} | {len(a['rounds'])} | {clean} "
                  f"| {1e3 * ta:.1f} | {1e3 * tb:.1f} | {tb / ta:.1f} | {rel:.1e} |")
    print(f"\nlargest objective difference: {worst:.1e} relative")


if __name__ == "__main__":
    main()
