"""How many feeders one machine coordinates per 15-minute slot: real-time steps of many
feeders at once, serial and in a thread pool (run_step releases the GIL; the default LDL'
linear solver has no lock, docs/threading.md).

The fleet: every SimBench LV snapshot of tests/python/coordination_cases that violates a limit
(winter evening and summer noon of the 18 grids: 15 coordinated cases, 44-129 nodes), repeated
--copies times. Each feeder's case handle is built once (the per-slot work is the step).
Prints the wall time of the whole fleet serially and with 1..N threads, the throughput in
coordinated steps per second, and the fleet a 15-minute slot would hold at that rate, next to
the paper's 4 s per optimisation (225 feeders per slot per core). Checks that every threaded
result equals its serial one (same objective to the last bit: the solves are deterministic).

Usage: python bench/fleet_threads.py [--copies 4] [--threads 1 2]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests", "python"))

import coordination_cases as cases  # noqa: E402

from dercoord import _core  # noqa: E402
from machine import describe_machine  # noqa: E402  (bench/machine.py)

CODES = [f"1-LV-{g}--{s}-sw" for g in ["rural1", "rural2", "rural3", "semiurb4", "semiurb5", "urban6"]
         for s in (0, 1, 2)]
SLOT_S = 900.0
PAPER_SOLVE_S = 4.0


def coordinated_handles() -> list:
    handles = []
    for code in CODES:
        for make in (cases.winter_evening, cases.summer_noon):
            handle = _core.CaseHandle.from_json(json.dumps(make(code)))
            if _core.run_step(handle)["coordinated"]:
                handles.append(handle)
    return handles


def objective(handle) -> float:
    return _core.run_step(handle)["objective_eur_per_h"]["total"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--copies", type=int, default=4)
    ap.add_argument("--threads", type=int, nargs="*", default=[1, 2])
    args = ap.parse_args()
    handles = coordinated_handles()
    fleet = handles * args.copies
    print(f"machine: {describe_machine()}; fleet: {len(handles)} coordinated SimBench snapshots "
          f"x {args.copies} = {len(fleet)} feeder steps")
    started = time.perf_counter()
    serial = [objective(h) for h in fleet]
    serial_s = time.perf_counter() - started
    print("| threads | wall s | steps/s | feeders per 15-min slot | x serial | paper's 4 s per solve, same cores |")
    print("|---|---|---|---|---|---|")
    print(f"| serial | {serial_s:.2f} | {len(fleet) / serial_s:.1f} | "
          f"{SLOT_S * len(fleet) / serial_s:,.0f} | 1.00 | {SLOT_S / PAPER_SOLVE_S:,.0f} |")
    for n in args.threads:
        started = time.perf_counter()
        with ThreadPoolExecutor(max_workers=n) as pool:
            threaded = list(pool.map(objective, fleet))
        wall = time.perf_counter() - started
        if threaded != serial:
            print(f"threaded results differ from serial ones with {n} threads", file=sys.stderr)
            return 1
        print(f"| {n} | {wall:.2f} | {len(fleet) / wall:.1f} | {SLOT_S * len(fleet) / wall:,.0f} | "
              f"{serial_s / wall:.2f} | {n * SLOT_S / PAPER_SOLVE_S:,.0f} |")
    print(f"\nload at the end: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
