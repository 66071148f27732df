"""Regenerates docs/three_phase_coordination.md and its figures: the 100 % scenario with
single-phase devices on two three-phase grids, (a) uncontrolled, (b) the balanced coordination
implemented on the three-phase grid, (c) the coordination deciding on the unbalanced grid.

Grids: SimBench 1-LV-rural2--2-sw (phases dealt round robin, PV and EV charger on the
household's phase, heat pumps three-phase; the worst winter day of the unbalanced year scan,
08:00 to 08:00) and the IEEE European LV feeder (its own phases and day of load shapes, base
loads x LOAD_SCALE, the same devices; 00:00 to 24:00).

Usage: python docs/three_phase_coordination.py [--steps 96] [--cache-dir DIR]
Writes docs/three_phase_coordination.md, docs/figures/three_phase_coordination_*.png and
docs/figures/three_phase_coordination.json; prints the README's table.
"""
from __future__ import annotations

import argparse
import datetime
import json
import platform
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
IEEE_MASTER = ROOT / "examples" / "ieee_eu_lv_opendss" / "Master.dss"
#: The IEEE feeder's base loads are small (55 households, 40 kW at the day's peak); scaled by
#: this factor the 100 % scenario violates its limits on the three-phase grid.
LOAD_SCALE = 3.0
VARIANTS = {"a": "(a) uncontrolled", "b": "(b) balanced coordination",
            "c": "(c) unbalanced coordination"}
DESCRIPTIONS = {
    "a": "**(a) uncontrolled**: every device at its schedule;",
    "b": "**(b) balanced coordination**: the coordination decides on the balanced model (the "
         "phases\n  summed, what a balanced planning or control tool sees); its set-points are "
         "implemented on\n  the three-phase grid and judged there;",
    "c": "**(c) unbalanced coordination**: the coordination decides on the three-phase grid\n"
         "  (`decision=\"unbalanced\"`, its LinDist3Flow model, re-checked in the exact "
         "unbalanced power\n  flow).",
}


def runs_of(scenario, phased, window, progress: bool, variants=None) -> dict:
    """The three variants of one window, plus the uncontrolled run in the balanced power flow
    (what the balanced model sees of the same schedules)."""
    from dercoord.loop import LoopOptions, run_window

    options = {
        "a": LoopOptions(control=False, progress=False, phased_case=phased),
        "b": LoopOptions(control=True, progress=progress, phased_case=phased, decision="balanced"),
        "c": LoopOptions(control=True, progress=progress, phased_case=phased,
                         decision="unbalanced"),
        "balanced_view": LoopOptions(control=False, progress=False),
    }
    out = {}
    variants = VARIANTS if variants is None else variants
    for key, option in options.items():
        if key not in variants and key != "balanced_view":
            continue
        started = time.perf_counter()
        out[key] = run_window(scenario, window, option)
        print(f"  {key}: {time.perf_counter() - started:.1f} s", flush=True)
    return out


def numbers(runs: dict) -> dict:
    """The side-by-side numbers of one grid (per variant)."""
    from dercoord.kpis import window_kpis

    out = {}
    for key in [v for v in VARIANTS if v in runs]:
        k = window_kpis(runs[key])
        g, d, c = k["grid"], k["devices"], k["coordination"]
        out[key] = {
            "violating_steps": g["violating_steps"],
            **{f"violating_steps_phase_{p}": g[f"violating_steps_phase_{p}"] for p in "abc"},
            "under_voltage_steps": g["under_voltage_steps"],
            "over_voltage_steps": g["over_voltage_steps"],
            "overloading_steps": g["overloading_steps"],
            "min_vm_pu": g["min_vm_pu"],
            **{f"min_vm_pu_phase_{p}": g[f"min_vm_pu_phase_{p}"] for p in "abc"},
            "max_vm_pu": g["max_vm_pu"],
            "max_loading_percent": g["max_loading_percent"],
            "max_vuf_percent": g["max_vuf_percent"],
            "losses_kwh": g["losses_kwh"],
            "pv_curtailed_kwh": d["pv_curtailed_kwh"],
            "ev_energy_delivered_kwh": d["ev_energy_delivered_kwh"],
            "ev_energy_needed_kwh": d["ev_energy_needed_kwh"],
            "evs_full_at_departure": d["evs_full_at_departure"],
            "ev_sessions": d["ev_sessions"],
            "hp_down_regulated_kwh": d["hp_down_regulated_kwh"],
            "heat_deficit_at_end_kwh": d["heat_deficit_at_end_kwh"],
            "tanks_within_band": d["tanks_within_band"],
            "tanks": d["tanks"],
            "tank_max_abs_dev_degc": d["tank_max_abs_dev_degc"],
            "coordinated_steps": c["coordinated_steps"],
            "time_per_coordinated_step_s": c.get("time_per_coordinated_step_s_mean"),
            "time_solve_s": c.get("time_solve_s_mean"),
            "time_loop_s": c["time_loop_s"],
        }
    view = window_kpis(runs["balanced_view"])["grid"]
    out["balanced_view"] = {"violating_steps": view["violating_steps"],
                            "min_vm_pu": view["min_vm_pu"],
                            "max_loading_percent": view["max_loading_percent"]}
    return out


def _cell(value, digits: int) -> str:
    if value is None:
        return "-"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return f"{round(value, digits) + 0.0:.{digits}f}"


ROWS = [  # (label, key or function of the numbers, digits)
    ("steps with a violation (three-phase power flow)", "violating_steps", 0),
    ("  on phase a / b / c", lambda n: " / ".join(str(n[f"violating_steps_phase_{p}"])
                                                   for p in "abc"), 0),
    ("  under-voltage / overloading steps",
     lambda n: f"{n['under_voltage_steps']} / {n['overloading_steps']}", 0),
    ("worst phase voltage (pu)", "min_vm_pu", 4),
    ("  lowest on phase a / b / c (pu)", lambda n: " / ".join(
        f"{n[f'min_vm_pu_phase_{p}']:.4f}" for p in "abc"), 0),
    ("highest phase voltage (pu)", "max_vm_pu", 4),
    ("highest conductor loading (%)", "max_loading_percent", 1),
    ("max VUF (%)", "max_vuf_percent", 2),
    ("PV curtailed (kWh)", "pv_curtailed_kwh", 2),
    ("EV energy delivered / needed (kWh)", lambda n: f"{n['ev_energy_delivered_kwh']:.2f} / "
                                                     f"{n['ev_energy_needed_kwh']:.2f}", 0),
    ("EVs full at departure", lambda n: f"{n['evs_full_at_departure']}/{n['ev_sessions']}", 0),
    ("HP down-regulated vs schedule (kWh)", "hp_down_regulated_kwh", 2),
    ("tank heat missing at the end (kWh_th)", "heat_deficit_at_end_kwh", 2),
    ("tanks within +-5 degC", lambda n: f"{n['tanks_within_band']}/{n['tanks']}", 0),
    ("largest tank deviation (degC)", "tank_max_abs_dev_degc", 2),
    ("losses (kWh)", "losses_kwh", 1),
    ("coordinated steps", "coordinated_steps", 0),
    ("time per coordinated step, mean (s)", "time_per_coordinated_step_s", 3),
    ("  of it in the solver (s)", "time_solve_s", 3),
]


def table(per_variant: dict) -> str:
    shown = [v for v in VARIANTS if v in per_variant]
    lines = ["| | " + " | ".join(VARIANTS[v] for v in shown) + " |",
             "|---|" + "---:|" * len(shown)]
    for label, key, digits in ROWS:
        cells = [key(per_variant[v]) if callable(key) else _cell(per_variant[v][key], digits)
                 for v in shown]
        lines.append(f"| {label.strip() if not label.startswith('  ') else '&nbsp;&nbsp;' + label.strip()} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines)


def readme_table(results: dict) -> str:
    lines = ["| grid, variant | violating steps | worst phase voltage (pu) | max VUF (%) | "
             "PV curtailed (kWh) | EV energy delivered / needed (kWh) |",
             "|---|---:|---:|---:|---:|---:|"]
    for grid, result in results.items():
        for v, label in VARIANTS.items():
            if v not in result["numbers"]:
                continue
            n = result["numbers"][v]
            lines.append(f"| {grid}, {label} | {n['violating_steps']} | {n['min_vm_pu']:.4f} | "
                         f"{n['max_vuf_percent']:.2f} | {n['pv_curtailed_kwh']:.2f} | "
                         f"{n['ev_energy_delivered_kwh']:.1f} / {n['ev_energy_needed_kwh']:.1f} |")
    return "\n".join(lines)


def figure(runs: dict, path: Path) -> None:
    from dercoord.plots import _pyplot, phase_voltages

    fig = phase_voltages({VARIANTS[v]: runs[v] for v in VARIANTS if v in runs})
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)


def simbench(steps: int, cache_dir, progress: bool) -> dict:
    from dercoord.phasing import assign_phases
    from dercoord.scan import Window, year_scan
    from dercoord.scenario import DEFAULT_GRID, build_scenario
    from dercoord.study import Study, choose_window

    scenario = build_scenario(DEFAULT_GRID, cache_dir=cache_dir)
    phased = assign_phases(scenario.case, method="round_robin")
    scan, _ = year_scan(scenario, phased_case=phased)
    window = choose_window(Study(n_steps=steps), scan, scenario)
    window = Window(window.start_step, steps)
    print(f"{DEFAULT_GRID}: window {scenario.time_index[window.start_step]} + {steps} steps")
    runs = runs_of(scenario, phased, window, progress)
    return {"grid": DEFAULT_GRID, "households": scenario.n_households,
            "nodes": scenario.case.handle.n_nodes,
            "window": str(scenario.time_index[window.start_step]), "steps": steps,
            "counts": phased["meta"]["phasing"]["counts"], "runs": runs,
            "numbers": numbers(runs)}


def ieee(steps: int, cache_dir, progress: bool, variants: str) -> dict:
    from dercoord.scan import Window
    from dercoord.scenario_ieee import ieee_scenario

    scenario, phased = ieee_scenario(IEEE_MASTER, load_scale=LOAD_SCALE, cache_dir=cache_dir)
    window = Window(0, steps)
    print(f"IEEE European LV feeder: {scenario.time_index[0]} + {steps} steps")
    runs = runs_of(scenario, phased, window, progress, variants)
    peak_kw = float(scenario.base_p_kw.sum(axis=1).max())
    return {"grid": "IEEE European LV", "households": scenario.n_households,
            "nodes": scenario.case.handle.n_nodes, "window": str(scenario.time_index[0]),
            "steps": steps, "counts": phased["meta"]["phasing"]["counts"], "runs": runs,
            "numbers": numbers(runs), "base_peak_kw": peak_kw,
            "base_peak_kw_unscaled": peak_kw / LOAD_SCALE,
            "hp_p_max_kw_mean": float(scenario.hp_p_max_kw.mean())}


TEXT = """# Coordination on the three-phase grid

<!-- generated by docs/three_phase_coordination.py: do not edit by hand -->

LV households are single-phase, and so are most PV inverters and home EV chargers: a feeder's
phases carry different loads, and the phase that carries the most decides whether a limit is
violated. [three_phase.md](three_phase.md) shows what the balanced power flow misses over a
year without control. This page asks what that means for the coordination: the same 100 %
scenario (every household a 4.5 kWp PV system, a 3.68 kW EV charger and a heat pump with a
tank), judged in the unbalanced power flow, in {n_variants} variants:

{variants}

Every grid number is the unbalanced power flow of what was implemented: every phase of every
node, every conductor, limits {v_min} to {v_max} pu and {loading:g} % loading, a violation
being beyond the limit by more than the step's re-check tolerance (1e-6 pu, 1e-4 %); VUF is the
largest voltage unbalance factor of a non-slack node (no VUF limit is set, so it is reported,
not enforced). Forecasts are perfect.

{findings}
## SimBench {sb_grid}

{sb_households} households on {sb_nodes} nodes; phases dealt round robin in case order
(`dercoord.assign_phases(case, method="round_robin")`: base loads a {sb_a}, b {sb_b}, c {sb_c}),
each PV system and EV charger on its household's phase, heat pumps three-phase. The window is
the study's default: the worst winter day of the unbalanced year scan, {sb_window} + {sb_steps}
quarter hours.

{sb_table}

The same uncontrolled schedules in the balanced power flow: {sb_view_steps} violating steps,
lowest voltage {sb_view_vm:.4f} pu, highest loading {sb_view_loading:.1f} %.

![the three phases, SimBench](figures/three_phase_coordination_simbench.png)

## IEEE European LV feeder

`dercoord.scenario_ieee.ieee_scenario("examples/ieee_eu_lv_opendss/Master.dss",
load_scale={scale:g})`: the feeder of `dercoord.from_opendss` ({ieee_households} households on
{ieee_nodes} nodes, each on the phase OpenDSS gives it: a {ieee_a}, b {ieee_b}, c {ieee_c}), its
day of 1-minute load shapes averaged to quarter hours (`load_shape_injections`), 00:00 to 24:00.
What was added, so that the feeder violates its limits:

- **the same devices** as on SimBench: every household a 4.5 kWp PV system and a 3.68 kW EV
  charger on its own phase, and a three-phase heat pump with a tank (heat-pump and PV shapes
  drawn per household from SimBench's, on 20 January; rated {ieee_hp:.2f} kW electrical on
  average); EV sessions from the scenario's Monte Carlo (arrival ~ N(18.6 h, 3.6 h), 7.5 kWh,
  all leaving at midnight);
- **base loads x {scale:g}**: the feeder's own loads peak at {ieee_peak0:.1f} kW for all
  {ieee_households} households together ({ieee_per_house0:.2f} kW each); with them the 100 %
  scenario stays within 0.9-1.1 pu and 100 % all day. Times
  {scale:g} ({ieee_peak:.1f} kW, {ieee_per_house:.2f} kW per household at the peak) it violates.

The source stays at the feeder's 1.05 pu.

{ieee_table}
{ieee_missing}
The same uncontrolled schedules in the balanced power flow: {ieee_view_steps} violating
steps, lowest voltage {ieee_view_vm:.4f} pu, highest loading {ieee_view_loading:.1f} %.

![the three phases, IEEE feeder](figures/three_phase_coordination_ieee.png)

## How to read it

- Times are wall-clock seconds on {machine} (2 shared cores), from the loop's step table: a
  coordinated step's time includes its power flows, re-checks and, for (b), the three-phase
  judging of its set-points.
- (b) decides only where the balanced power flow sees a violation, and then against the sum of
  the phases: where the balanced view of the schedules shows no violation, (b) does nothing.
- In code:

```python
import dercoord
from dercoord.loop import LoopOptions, run_window

phased = dercoord.assign_phases(scenario.case, method="round_robin")
run = run_window(scenario, window, LoopOptions(phased_case=phased, decision="unbalanced"))
```

or, for a study, `dercoord simulate --three-phase round_robin [--decision balanced]`, or a
`[three_phase]` section in the study file ([study_file.md](study_file.md)).

Regenerate with `python docs/three_phase_coordination.py` ({date}; {runtime:.0f} s).
"""


#: Why the IEEE table has no (c) column when it is run without it.
IEEE_MISSING = """
(c) is not in this table: it was not asked for (`--ieee-variants`).
"""


def findings(results: dict) -> str:
    """What the tables show, from their numbers (only with all three variants)."""
    lines = []
    for name, r in results.items():
        n = r["numbers"]
        if not all(v in n for v in "abc"):
            continue
        a, b, c = n["a"], n["b"], n["c"]
        line = (f"- **{name}**: violating steps (a) {a['violating_steps']}, (b) "
                f"{b['violating_steps']}, (c) {c['violating_steps']}; highest conductor loading "
                f"{a['max_loading_percent']:.1f} / {b['max_loading_percent']:.1f} / "
                f"{c['max_loading_percent']:.1f} %, worst phase voltage {a['min_vm_pu']:.4f} / "
                f"{b['min_vm_pu']:.4f} / {c['min_vm_pu']:.4f} pu. (c) down-regulates the heat "
                f"pumps by {c['hp_down_regulated_kwh']:.0f} kWh (b: {b['hp_down_regulated_kwh']:.0f}),"
                f" EVs full at departure {a['evs_full_at_departure']} / {b['evs_full_at_departure']} / "
                f"{c['evs_full_at_departure']} of {c['ev_sessions']},"
                f" {c['time_per_coordinated_step_s']:.2f} s per coordinated step.")
        if b["max_loading_percent"] > 100.0 + 1e-3 and b["coordinated_steps"] > 0:
            line += (" The balanced decision holds each branch's total current at its limit while "
                     "the most loaded phase conductor carries more.")
        if b["coordinated_steps"] == 0 and b["violating_steps"] > 0:
            line += (" The balanced decision never acts: the sum of the phases violates nothing, "
                     "the phases do.")
        lines.append(line)
    if not lines:
        return ""
    return "## What it shows\n\n" + "\n".join(lines) + "\n"


def document(sb: dict, ie: dict, runtime: float, results: dict) -> str:
    from dercoord import _core

    limits = _core.defaults()["limits"]
    n_sb, n_ie = sb["numbers"], ie["numbers"]
    return TEXT.format(
        n_variants={2: "two", 3: "three"}.get(len(VARIANTS), str(len(VARIANTS))),
        variants="\n".join(f"- {DESCRIPTIONS[v]}" for v in VARIANTS),
        v_min=limits["v_min_pu"], v_max=limits["v_max_pu"], loading=limits["loading_max_percent"],
        sb_grid=sb["grid"], sb_households=sb["households"], sb_nodes=sb["nodes"],
        sb_a=sb["counts"]["load"]["a"], sb_b=sb["counts"]["load"]["b"],
        sb_c=sb["counts"]["load"]["c"], sb_window=sb["window"], sb_steps=sb["steps"],
        sb_table=table(n_sb), sb_view_steps=n_sb["balanced_view"]["violating_steps"],
        sb_view_vm=n_sb["balanced_view"]["min_vm_pu"],
        sb_view_loading=n_sb["balanced_view"]["max_loading_percent"],
        scale=LOAD_SCALE, ieee_households=ie["households"], ieee_nodes=ie["nodes"],
        ieee_a=ie["counts"]["load"]["a"], ieee_b=ie["counts"]["load"]["b"],
        ieee_c=ie["counts"]["load"]["c"], ieee_hp=ie["hp_p_max_kw_mean"],
        ieee_peak0=ie["base_peak_kw_unscaled"],
        ieee_per_house0=ie["base_peak_kw_unscaled"] / ie["households"],
        ieee_peak=ie["base_peak_kw"], ieee_per_house=ie["base_peak_kw"] / ie["households"],
        ieee_table=table(n_ie), ieee_missing=IEEE_MISSING if "c" not in n_ie else "",
        ieee_view_steps=n_ie["balanced_view"]["violating_steps"],
        ieee_view_vm=n_ie["balanced_view"]["min_vm_pu"],
        ieee_view_loading=n_ie["balanced_view"]["max_loading_percent"],
        findings=findings(results),
        machine=platform.processor() or platform.machine(),
        date=datetime.date.today().isoformat(), runtime=runtime)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=96, help="window length (15-minute steps)")
    ap.add_argument("--cache-dir", default=None, help="pickle cache for SimBench nets")
    ap.add_argument("--progress", action="store_true", help="progress bars")
    ap.add_argument("--variants", default="abc", help="which of a, b, c to run")
    ap.add_argument("--ieee-variants", default=None,
                    help="which of them to run on the IEEE feeder (default: --variants)")
    args = ap.parse_args()
    for key in [k for k in VARIANTS if k not in args.variants]:
        del VARIANTS[key]
    started = time.perf_counter()
    results = {"SimBench 1-LV-rural2--2-sw": simbench(args.steps, args.cache_dir, args.progress),
               "IEEE European LV": ieee(args.steps, args.cache_dir, args.progress,
                                        args.ieee_variants or args.variants)}
    sb, ie = results.values()
    figures = HERE / "figures"
    figure(sb["runs"], figures / "three_phase_coordination_simbench.png")
    figure(ie["runs"], figures / "three_phase_coordination_ieee.png")
    runtime = time.perf_counter() - started
    (HERE / "three_phase_coordination.md").write_text(document(sb, ie, runtime, results))
    (figures / "three_phase_coordination.json").write_text(json.dumps(
        {name: {k: v for k, v in r.items() if k != "runs"} for name, r in results.items()},
        indent=2, default=float) + "\n")
    print(readme_table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
