"""Time one three-phase coordination step (``"phase_model": "unbalanced"``, the LinDist3Flow
model, docs/coordination.md): dercoord (Ipopt) against CVXPY + Clarabel on the same model, in
the same run.

Grids (every case violates a per-phase limit at its schedules):
- ``rural3-winter``: ``coordination_cases.winter_one_phase()`` (1-LV-rural3--2-sw, 129 nodes,
  winter evening with phases dealt round robin and every third charging EV moved to phase c);
- ``rural3-summer``: ``coordination_cases.summer_one_phase_pv()`` (summer noon, the PV of phase
  a's households moved to phase b, v_max 1.09 pu);
- ``rural2-winter``: ``winter_one_phase("1-LV-rural2--2-sw")`` (97 nodes, built the same way);
- ``ieee-eu-lv``: the IEEE European LV feeder from its OpenDSS files
  (``dercoord.from_opendss(examples/ieee_eu_lv_opendss/Master.dss, time_step=566)``, 908
  nodes, 55 single-phase loads at their load shapes' point 566), every household given a
  3.68 kVA EV on its own phase charging at 3.68 kW (state of charge uniform in [0, 0.8], seed
  7; step 40 of 96): phase b overloads 35 lines (up to 116 %), no voltage violation.

Per grid:
- Clarabel: the first solve (``ReferenceLinDist3Flow``: CVXPY's build and canonicalisation
  plus Clarabel), the parametrised model's first solve (``ParametricLinDist3Flow``: building a
  DPP problem costs more) and its parameter re-solve (new parameter values, canonicalisation
  skipped: what a user who keeps the model pays per step), at Clarabel's default tolerances;
- dercoord: ``run_step`` end to end (a one-off: case handle, structure, every re-check round,
  result dict) and ``StepSession.step`` (structure kept; the first step, which builds it, not
  counted), for each linear solver asked for;
- medians of N repeats, Ipopt iterations, re-check rounds, model size, the objective of the
  model's optimum (round 0) against Clarabel's at tight tolerances, the machine and the load
  average before and after each grid; ratios Clarabel DPP / ours.

No timing is asserted anywhere. Writes the table to bench/results/<machine>/<date>-coordination-3ph.md.
Usage: python bench/coordination_3ph.py [--repeat N] [--grids G ...] [--linear-solvers ldl mumps]
       [--max-repeat-s S] [--no-write]
"""
from __future__ import annotations

import argparse
import copy
import datetime
import json
import os
import platform
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "..")
sys.path.insert(0, os.path.join(ROOT, "tests", "python"))

import coordination_cases as cases  # noqa: E402
from reference_lindist3flow import ParametricLinDist3Flow, ReferenceLinDist3Flow  # noqa: E402

import dercoord  # noqa: E402
from dercoord import _core  # noqa: E402
from coordination import CLARABEL_DEFAULTS, step_inputs  # noqa: E402  (bench/coordination.py)
from machine import describe_machine  # noqa: E402  (bench/machine.py)

GRIDS = ["rural3-winter", "rural3-summer", "rural2-winter", "ieee-eu-lv"]
IEEE_MASTER = os.path.join(ROOT, "examples", "ieee_eu_lv_opendss", "Master.dss")
IEEE_TIME_STEP = 566
IEEE_SEED = 7
#: the project's goals for the three-phase step (reported, not asserted)
GOAL_IEEE_S = 0.100


def ieee_eu_lv_evs() -> dict:
    """The IEEE European LV feeder at load-shape point 566 with a charging 3.68 kVA EV in every
    household, on the household's phase (see the module docstring)."""
    case = dercoord.from_opendss(IEEE_MASTER, time_step=IEEE_TIME_STEP)
    case["name"] = "IEEE European LV, every household an EV charging on its phase"
    case["step"] = {"t": 40, "t_max": 96}
    rng = np.random.default_rng(IEEE_SEED)
    for h in case["households"]:
        h["ev"] = {"s_kva": 3.68, "p_sched_kw": 3.68, "soc": float(rng.uniform(0.0, 0.8))}
    return case


def grid_case(name: str) -> dict:
    if name == "rural3-winter":
        return cases.winter_one_phase()
    if name == "rural3-summer":
        return cases.summer_one_phase_pv()
    if name == "rural2-winter":
        return cases.winter_one_phase("1-LV-rural2--2-sw")
    if name == "semiurb4-winter":
        return cases.winter_one_phase("1-LV-semiurb4--2-sw")
    if name == "ieee-eu-lv":
        return ieee_eu_lv_evs()
    raise SystemExit(f"unknown grid {name!r} (known: {GRIDS + ['semiurb4-winter']})")


def violations_summary(case: dict) -> str:
    """E.g. 'under_voltage c 26, overloading c 8' of the exact power flow at the schedules."""
    counts: dict[tuple, int] = {}
    for v in dercoord.power_flow(case).violations:
        counts[(v["kind"], v["phase"])] = counts.get((v["kind"], v["phase"]), 0) + 1
    return ", ".join(f"{k} {p} {n}" for (k, p), n in sorted(counts.items())) or "none"


def timed(fn, repeat: int, max_total_s: float):
    """(median wall time, list of times, last result) of fn() repeated; stops early once the
    repeats so far took max_total_s (at least one run)."""
    times, result = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t)
        if sum(times) >= max_total_s:
            break
    return statistics.median(times), times, result


def bench_clarabel(case: dict, repeat: int, max_total_s: float) -> dict:
    t = time.perf_counter()
    plain = ReferenceLinDist3Flow(case)
    plain.solve(**CLARABEL_DEFAULTS)
    first_s = time.perf_counter() - t
    t = time.perf_counter()
    dpp = ParametricLinDist3Flow(case)
    assert dpp.problem.is_dpp()
    dpp.solve(case, **CLARABEL_DEFAULTS)
    dpp_first_s = time.perf_counter() - t
    resolve_s, times, res = timed(lambda: dpp.solve(case, **CLARABEL_DEFAULTS), repeat, max_total_s)
    # the optimum the objectives are compared with: tight tolerances, outside the timings
    tight = dpp.solve(case)
    return {"first_s": first_s, "dpp_first_s": dpp_first_s, "dpp_s": resolve_s,
            "dpp_repeats": len(times), "iterations": dpp.problem.solver_stats.num_iters,
            "status": res["status"], "objective": tight["objective_eur_per_h"],
            "variables": sum(v.size for v in dpp.problem.variables())}


def bench_ours(case: dict, linear_solver: str, repeat: int, max_total_s: float) -> dict:
    case = copy.deepcopy(case)
    case.setdefault("coordination", {})["linear_solver"] = linear_solver
    handle = _core.CaseHandle.from_json(json.dumps(case))
    solve_times = []

    def one_step():
        result = _core.run_step(handle)
        solve_times.append(result["timings_s"]["solve"])
        return result

    e2e_s, times, r = timed(one_step, repeat, max_total_s)
    # the model as the case states it (no bias correction): what the reference solves
    round0 = _core.run_step(handle, max_recheck_rounds=0, linear_bias_correction=False)
    session = _core.StepSession(dercoord.Case.from_dict(case).handle)
    inputs = step_inputs(case)
    session.step(**inputs)  # builds the structure
    session_s, session_times, s = timed(lambda: session.step(**inputs), repeat, max_total_s)
    return {
        "linear_solver": linear_solver, "status": r["status"], "feasible": r["feasible"],
        "iterations": r["iterations"], "rounds": len(r["rounds"]),
        "solve_s": statistics.median(solve_times), "e2e_s": e2e_s, "e2e_repeats": len(times),
        "session_s": session_s, "session_repeats": len(session_times),
        "session_iterations": s.iterations, "session_rounds": len(s.rounds),
        "session_structure_builds": session.structure_builds,
        "round0_objective": round0["objective_eur_per_h"]["total"],
        "round0_iterations": round0["iterations"], "model_size": r["model_size"],
        "after_unmet": len(r["after_unmet"]),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--grids", nargs="*", default=GRIDS)
    ap.add_argument("--linear-solvers", nargs="*", default=["ldl", "mumps"],
                    help="none: time the Clarabel side alone")
    ap.add_argument("--max-repeat-s", type=float, default=60.0,
                    help="stop repeating a measurement once its runs took this long")
    ap.add_argument("--skip", nargs="*", default=["ieee-eu-lv:ldl"],
                    help="GRID:SOLVER pairs not timed (default: LDL' on the IEEE feeder, where "
                         "one step took over 200 s on 2026-12-17)")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    head = (f"machine: {describe_machine()}; dercoord {_core.__version__}; repeat {args.repeat} "
            f"(fewer where a measurement's runs reached {args.max_repeat_s:.0f} s: the n column); "
            f"Clarabel at its defaults {CLARABEL_DEFAULTS}")
    lines = [head, "",
             "Times in ms, medians. cvx first: ReferenceLinDist3Flow built and solved; DPP first: "
             "ParametricLinDist3Flow built and solved; DPP: its parameter re-solve. run_step: end "
             "to end, every re-check round; session: StepSession.step with the structure kept. "
             "obj rel: |objective of run_step(max_recheck_rounds=0, linear_bias_correction=False), "
             "the model alone, - Clarabel's (tol 1e-12)| / Clarabel's; 'model alone' its Ipopt "
             "iterations. Ratios: Clarabel DPP over ours (above 1: ours faster).", "",
             "| grid | nodes | model nodes / branches | before | lin. solver | Ipopt it (model alone) "
             "| rounds | session it / rounds | status | solve ms | run_step ms (n) | session ms (n) | Clarabel it | "
             "cvx first ms | DPP first ms | DPP ms (n) | obj rel | DPP / run_step | DPP / session "
             "| load before / after |",
             "|---|---:|---|---|---|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    print(head, flush=True)
    goals = []
    for name in args.grids:
        load_before = os.getloadavg()[0]
        case = grid_case(name)
        before = violations_summary(case)
        clar = bench_clarabel(case, args.repeat, args.max_repeat_s)
        if not args.linear_solvers:  # the Clarabel side alone
            row = (f"| {name} | {len(case['nodes'])} | - | {before} | - | - | - | - | - | - | - | - | "
                   f"{clar['iterations']} | {1e3 * clar['first_s']:.0f} | "
                   f"{1e3 * clar['dpp_first_s']:.0f} | {1e3 * clar['dpp_s']:.1f} "
                   f"({clar['dpp_repeats']}) | - | - | - | {load_before:.1f} / "
                   f"{os.getloadavg()[0]:.1f} |")
            print(row, flush=True)
            lines.append(row)
        for solver in args.linear_solvers:
            if f"{name}:{solver}" in args.skip:
                row = f"| {name} | {len(case['nodes'])} | | {before} | {solver} | not run (--skip) | |"
                print(row, flush=True)
                lines.append(row)
                goals.append(f"- {name}, {solver}: not run")
                continue
            ours = bench_ours(case, solver, args.repeat, args.max_repeat_s)
            load_after = os.getloadavg()[0]
            ms = ours["model_size"]
            rel = abs(ours["round0_objective"] - clar["objective"]) / abs(clar["objective"])
            row = (f"| {name} | {len(case['nodes'])} | {ms.get('model_nodes')} / "
                   f"{ms.get('model_branches')} | {before} | {solver} | {ours['iterations']} "
                   f"({ours['round0_iterations']}) | {ours['rounds']} | {ours['session_iterations']} / "
                   f"{ours['session_rounds']} | {ours['status']}"
                   f"{'' if ours['feasible'] else ', not feasible'} | "
                   f"{1e3 * ours['solve_s']:.1f} | {1e3 * ours['e2e_s']:.1f} ({ours['e2e_repeats']}) | "
                   f"{1e3 * ours['session_s']:.1f} ({ours['session_repeats']}) | "
                   f"{clar['iterations']} | {1e3 * clar['first_s']:.0f} | "
                   f"{1e3 * clar['dpp_first_s']:.0f} | {1e3 * clar['dpp_s']:.1f} "
                   f"({clar['dpp_repeats']}) | {rel:.1e} | {clar['dpp_s'] / ours['e2e_s']:.2f} | "
                   f"{clar['dpp_s'] / ours['session_s']:.2f} | {load_before:.1f} / {load_after:.1f} |")
            print(row, flush=True)
            lines.append(row)
            met = ours["e2e_s"] <= clar["dpp_s"]
            goals.append(f"- {name}, {solver}: run_step {1e3 * ours['e2e_s']:.1f} ms vs Clarabel "
                         f"DPP {1e3 * clar['dpp_s']:.1f} ms: {'met' if met else 'not met'}"
                         + (f"; <= {1e3 * GOAL_IEEE_S:.0f} ms: "
                            f"{'met' if ours['e2e_s'] <= GOAL_IEEE_S else 'not met'}"
                            if name == "ieee-eu-lv" else ""))
    lines += ["", "Goals (median run_step no slower than Clarabel's parameter re-solve; "
              f"<= {1e3 * GOAL_IEEE_S:.0f} ms on the IEEE feeder):", *goals,
              "", f"load at the end: {os.getloadavg()[0]:.1f}"]
    print("\n".join(lines[-len(goals) - 4:]))
    if not args.no_write:
        out = os.path.join(HERE, "results", platform.node() or "machine")
        os.makedirs(out, exist_ok=True)
        path = os.path.join(out, f"{datetime.date.today().isoformat()}-coordination-3ph.md")
        with open(path, "w") as f:
            f.write("# Three-phase coordination step benchmark\n\n" + "\n".join(lines) + "\n")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
