"""Time the case study, next to the paper's 96 steps x (1 s power flow + 4 s optimisation).

Measured (never asserted):
1. the year scan on the default grid (35,136 uncontrolled power flows in one batched call);
2. the closed-loop day (96 steps, worst winter day, no figures);
3. the whole ``dercoord simulate`` (scenario, scan, both runs, tables, figures);
4. a winter month (January from 08:00 on the 1st) and the whole year, in closed loop, with the
   time per step. Each long run has a budget (``--budget-s``, default 600 s): when the day's
   time per step says it would not fit, only the first days that fit are run and the
   extrapolation is printed (marked "partial").

Usage: python bench/simulate.py [--grid CODE] [--budget-s 600] [--skip-long] [--cache-dir DIR]
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time

from dercoord.loop import LoopOptions, Window, run_window, window_of_day, worst_winter_window, year_scan
from dercoord.results import simulate
from dercoord.scenario import DEFAULT_GRID, STEPS_PER_DAY, build_scenario
from machine import describe_machine  # noqa: E402  (bench/machine.py)

PAPER_POWER_FLOW_S = 1.0
PAPER_STEP_S = PAPER_POWER_FLOW_S + 4.0


def line(label: str, seconds: float, steps: int, note: str = "",
         paper_step_s: float | None = PAPER_STEP_S) -> None:
    paper = ("" if paper_step_s is None else
             f"   paper {steps * paper_step_s:9.0f} s ({paper_step_s:.0f} s/step)")
    print(f"{label:<34} {seconds:9.2f} s  {steps:6d} steps  {1e3 * seconds / steps:9.2f} ms/step"
          f"{paper}  {note}", flush=True)


def closed_loop(scenario, window: Window) -> tuple[float, int]:
    cpu_started = time.process_time()
    run = run_window(scenario, window, LoopOptions(control=True, progress=False))
    print(f"    (CPU time of this process: {time.process_time() - cpu_started:.1f} s; wall time "
          f"is what the table shows, inflated when the machine is shared)", flush=True)
    return run.seconds_total, int(run.steps["coordinated"].sum())


def long_run(label: str, scenario, start_step: int, days: int, day_s: float, budget_s: float
             ) -> None:
    fitting_days = max(1, min(days, int(budget_s / max(day_s, 1e-9))))
    seconds, coordinated = closed_loop(scenario, Window(start_step, fitting_days * STEPS_PER_DAY))
    steps = fitting_days * STEPS_PER_DAY
    note = f"coordinated {coordinated}"
    if fitting_days < days:
        estimate = seconds / fitting_days * days
        note += f"; partial: {fitting_days}/{days} days, whole run ~{estimate:.0f} s"
    line(label, seconds, steps, note)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", default=DEFAULT_GRID)
    parser.add_argument("--budget-s", type=float, default=600.0)
    parser.add_argument("--skip-long", action="store_true", help="no month / year runs")
    parser.add_argument("--cache-dir", default=None)
    args = parser.parse_args(argv)
    print(f"dercoord case-study timings on {args.grid}; {describe_machine()}")
    started = time.perf_counter()
    scenario = build_scenario(args.grid, cache_dir=args.cache_dir)
    line("scenario (SimBench load + devices)", time.perf_counter() - started, scenario.n_steps,
         paper_step_s=None)
    scan, _ = year_scan(scenario)
    line("year scan, power flow", scan.seconds_power_flow, scenario.n_steps,
         f"(with tables {scan.seconds_total:.2f} s)", paper_step_s=PAPER_POWER_FLOW_S)
    window = worst_winter_window(scan, scenario)
    day_s, coordinated = closed_loop(scenario, window)
    line("closed-loop day, no figures", day_s, window.n_steps, f"coordinated {coordinated}")
    with tempfile.TemporaryDirectory() as out:
        started = time.perf_counter()
        simulate(args.grid, out_dir=out, progress=False, cache_dir=args.cache_dir)
        line("dercoord simulate, with figures", time.perf_counter() - started, window.n_steps)
    if not args.skip_long:
        january = window_of_day(scenario, "2016-01-01").start_step
        long_run("winter month (January)", scenario, january, 31, day_s, args.budget_s)
        long_run("whole year", scenario, january, 365, day_s, args.budget_s)
    return 0


if __name__ == "__main__":
    sys.exit(main())
