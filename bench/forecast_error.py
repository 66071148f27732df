"""Forecast error against coordination: the default grid's worst winter day, decided on noisy
forecasts and implemented on what actually happens, for relative errors of 0, 5, 10 and 20 %,
without and with a safety margin on the limits. Writes docs/forecast_error.md (table) and
docs/figures/forecast_error.png; every number comes from the power flow of what was
implemented.

Usage: python bench/forecast_error.py [--grid CODE] [--errors 0 0.05 0.1 0.2] [--seeds 3]
"""
from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from dercoord.forecast import ForecastModel, with_forecasts
from dercoord.kpis import window_kpis
from dercoord.loop import LoopOptions, run_window
from dercoord.scan import worst_winter_window, year_scan
from dercoord.scenario import DEFAULT_GRID, build_scenario

HERE = os.path.dirname(os.path.abspath(__file__))
DOCS = os.path.join(HERE, "..", "docs")
MARGIN = {"margin_vm_pu": 0.01, "margin_loading_percent": 10.0}


def run(scenario, window, error: float, seed: int, margin: bool) -> dict:
    noisy = with_forecasts(scenario, ForecastModel("noisy", error, seed)) if error else scenario
    options = LoopOptions(control=True, progress=False, **(MARGIN if margin else {}))
    result = run_window(noisy, window, options)
    kpis = window_kpis(result)
    return {"violating": kpis["grid"]["violating_steps"],
            "from_forecast": kpis["grid"]["violating_steps_from_forecast_error"],
            "min_vm": kpis["grid"]["min_vm_pu"], "max_loading": kpis["grid"]["max_loading_percent"],
            "evs_full": kpis["devices"]["evs_full_at_departure"],
            "ev_sessions": kpis["devices"]["ev_sessions"],
            "ev_missing_kwh": kpis["devices"]["ev_energy_needed_kwh"]
            - kpis["devices"]["ev_energy_delivered_kwh"],
            "tank_max_dev": kpis["devices"]["tank_max_abs_dev_degc"],
            "coordinated": kpis["coordination"]["coordinated_steps"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default=DEFAULT_GRID)
    ap.add_argument("--errors", nargs="*", type=float, default=[0.0, 0.05, 0.1, 0.2])
    ap.add_argument("--seeds", type=int, default=3, help="forecast-error draws per setting")
    args = ap.parse_args()
    started = time.perf_counter()
    scenario = build_scenario(args.grid)
    scan, _ = year_scan(scenario)
    window = worst_winter_window(scan, scenario)
    uncontrolled = window_kpis(run_window(scenario, window, LoopOptions(control=False,
                                                                        progress=False)))
    rows = []
    for margin in (False, True):
        for error in args.errors:
            seeds = [0] if error == 0 else range(1, args.seeds + 1)
            runs = [run(scenario, window, error, seed, margin) for seed in seeds]
            mean = {k: float(np.mean([r[k] for r in runs])) for k in runs[0]}
            worst = {k: max(r[k] for r in runs) for k in ("violating", "from_forecast")}
            rows.append((margin, error, len(runs), mean, worst))
            print(f"margin {margin!s:5} error {error:4.0%}: violating {mean['violating']:.1f} "
                  f"(max {worst['violating']}), from forecast {mean['from_forecast']:.1f}, "
                  f"min vm {mean['min_vm']:.4f}, max loading {mean['max_loading']:.1f} %, "
                  f"EVs full {mean['evs_full']:.1f}/{mean['ev_sessions']:.0f}", flush=True)
    write_markdown(args, scan, scenario, window, uncontrolled, rows,
                   time.perf_counter() - started)
    write_figure(args, rows)


def write_markdown(args, scan, scenario, window, uncontrolled, rows, seconds) -> None:
    day = scenario.time_index[window.start_step]
    lines = [
        "# Forecast error and safety margins",
        "",
        f"The default grid ({args.grid}, {scenario.n_households} households, 100 % PV / EV / "
        f"heat pumps), its worst winter day ({day:%Y-%m-%d} from {day:%H:%M}, 96 steps). The "
        "coordination decides on forecasts of the base loads, PV and heat demand that carry a "
        "relative Gaussian error (one draw per household, step and series; "
        f"`ForecastModel(\"noisy\", error)`, {args.seeds} seeds per error, means shown, the "
        "largest count in brackets) and the set-points are implemented on what actually "
        "happens: every number below is the power flow of the implemented state. 'From "
        "forecast error' counts the steps that violate as implemented although the decision's "
        "own after-state met every limit. The margin makes the coordination aim "
        f"{MARGIN['margin_vm_pu']} pu inside each voltage limit and "
        f"{MARGIN['margin_loading_percent']:g} percentage points below the loading limit; the "
        "KPIs are always checked against the limits themselves (0.9-1.1 pu, 100 %).",
        "",
        f"Without control: {uncontrolled['grid']['violating_steps']} violating steps, lowest "
        f"voltage {uncontrolled['grid']['min_vm_pu']:.4f} pu, highest loading "
        f"{uncontrolled['grid']['max_loading_percent']:.1f} %.",
        "",
        "| margin | forecast error | violating steps | of them from forecast error | lowest "
        "voltage (pu) | highest loading (%) | coordinated steps | EVs full at departure | EV "
        "energy missing (kWh) | largest tank deviation (degC) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for margin, error, n, mean, worst in rows:
        lines.append(
            f"| {'yes' if margin else 'no'} | {error:.0%} | {mean['violating']:.1f} "
            f"({worst['violating']}) | {mean['from_forecast']:.1f} ({worst['from_forecast']}) | "
            f"{mean['min_vm']:.4f} | {mean['max_loading']:.1f} | {mean['coordinated']:.1f} | "
            f"{mean['evs_full']:.1f}/{mean['ev_sessions']:.0f} | {mean['ev_missing_kwh']:.2f} | "
            f"{mean['tank_max_dev']:.2f} |")
    lines += ["", "![forecast error](figures/forecast_error.png)", "",
              f"`python bench/forecast_error.py` ({seconds:.0f} s on {platform.processor() or platform.machine()}, "
              f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f} at the end)."]
    with open(os.path.join(DOCS, "forecast_error.md"), "w") as f:
        f.write("\n".join(lines) + "\n")


def write_figure(args, rows) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_v, ax_l) = plt.subplots(1, 2, figsize=(10, 4))
    for margin, style in ((False, "o-"), (True, "s--")):
        sub = [r for r in rows if r[0] == margin]
        errors = [100 * r[1] for r in sub]
        label = "with margin" if margin else "no margin"
        ax_v.plot(errors, [r[3]["violating"] for r in sub], style, label=label)
        ax_l.plot(errors, [r[3]["max_loading"] for r in sub], style, label=label)
    ax_v.set_xlabel("forecast error (relative std, %)")
    ax_v.set_ylabel("violating steps as implemented (of 96)")
    ax_l.axhline(100.0, color="grey", lw=0.8)
    ax_l.set_xlabel("forecast error (relative std, %)")
    ax_l.set_ylabel("highest branch loading as implemented (%)")
    for ax in (ax_v, ax_l):
        ax.legend()
        ax.grid(alpha=0.3)
    fig.suptitle(f"{args.grid}: coordination on forecasts, implemented on actuals")
    fig.tight_layout()
    fig.savefig(os.path.join(DOCS, "figures", "forecast_error.png"), dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
