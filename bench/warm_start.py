"""Warm start vs cold start on real consecutive steps (docs/coordination.md, "Warm start").

For each grid: the closed-loop worst winter day, controlled with cold starts. Every coordinated
step after the first is solved twice on the same case: cold (what the loop did) and warm from
the previous coordinated step's solver point. Prints, per grid and per `warm_start_bound_push`
value, the median / max Ipopt iterations and the median solve time of both, their ratio, and
the largest relative objective difference (warm vs cold; never asserted: tests do that).

Usage: python bench/warm_start.py [--grid CODE ...] [--push X ...]
Writes the table to bench/results/<host>/<date>-warm-start.md.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

from dercoord import _core
import dercoord.loop as loop
from dercoord.scenario import ScenarioParameters, build_scenario
from machine import describe_machine  # noqa: E402  (bench/machine.py)

GRIDS = ["1-LV-rural2--2-sw", "1-LV-rural3--2-sw"]
PUSHES = [3e-2]


def step_pairs(grid: str) -> list[tuple]:
    """(case handle, previous solver point) of every coordinated step after the first, from
    the closed-loop day run with cold starts."""
    scenario = build_scenario(grid, ScenarioParameters(seed=0))
    scan, _ = loop.year_scan(scenario)
    window = loop.worst_winter_window(scan, scenario)
    run = loop.run_window(scenario, window, loop.LoopOptions(control=True, progress=False,
                                                             warm_start=False))
    pairs, previous = [], None
    for _, row in run.steps[run.steps["coordinated"].astype(bool)].iterrows():
        k = int(row["step"])
        plan = {name: run.households[name][k] for name in run.households}
        plan.update(t=int(row["t"]), t_max=int(row["t_max"]))
        handle = _core.CaseHandle.from_json(json.dumps(loop.step_case_dict(scenario, plan)))
        if previous is not None:
            pairs.append((handle, previous))
        previous = _core.run_step(handle)["solver_point"]
    return pairs


def measure(pairs: list[tuple], push: float) -> dict:
    rows = []
    for handle, point in pairs:
        cold = _core.run_step(handle)
        warm = _core.run_step(handle, warm_start=point, warm_start_bound_push=push)
        a, b = cold["objective_eur_per_h"]["total"], warm["objective_eur_per_h"]["total"]
        rows.append((cold["iterations"], warm["iterations"], cold["timings_s"]["solve"],
                     warm["timings_s"]["solve"], abs(a - b) / abs(a), warm["warm_start"] == "used"))
    cold_it, warm_it, cold_s, warm_s, rel, used = zip(*rows)
    return {"pairs": len(rows), "used": sum(used),
            "cold_it": (statistics.median(cold_it), max(cold_it)),
            "warm_it": (statistics.median(warm_it), max(warm_it)),
            "cold_ms": 1e3 * statistics.median(cold_s), "warm_ms": 1e3 * statistics.median(warm_s),
            "rel_max": max(rel)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", nargs="*", default=GRIDS)
    ap.add_argument("--push", nargs="*", type=float, default=PUSHES)
    args = ap.parse_args(argv)
    lines = ["# Warm start vs cold start on consecutive closed-loop steps", "",
             f"machine: {describe_machine()}; Python {platform.python_version()}", "",
             "| grid | push | pairs | warm used | cold it median/max | warm it median/max | "
             "cold solve ms | warm solve ms | cold/warm | max rel obj diff |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    print("\n".join(lines), flush=True)
    for grid in args.grid:
        started = time.perf_counter()
        pairs = step_pairs(grid)
        for push in args.push:
            m = measure(pairs, push)
            row = (f"| {grid} | {push:g} | {m['pairs']} | {m['used']} | "
                   f"{m['cold_it'][0]:.0f} / {m['cold_it'][1]} | {m['warm_it'][0]:.0f} / "
                   f"{m['warm_it'][1]} | {m['cold_ms']:.1f} | {m['warm_ms']:.1f} | "
                   f"{m['cold_ms'] / m['warm_ms']:.2f} | {m['rel_max']:.1e} |")
            lines.append(row)
            print(row, flush=True)
        print(f"  ({grid}: {time.perf_counter() - started:.0f} s)", flush=True)
    lines += ["", f"load at the end: {os.getloadavg()[0]:.1f}"]
    out_dir = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results",
                           platform.node() or "machine")
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, time.strftime("%Y-%m-%d") + "-warm-start.md")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"written: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
