"""Re-run the controlled window in pandapower (Newton-Raphson) and report the largest difference.

Each step's implemented set-points become the net consumption of every household's load
(base + EV + HP - PV; q likewise, load convention), device elements stay out of service, and
``pandapower.runpp`` solves with the same shunt and transformer treatment as the tests
(``trafo_model="t"``, ``trafo_loading="current"``). Compared per step: every bus voltage with
its dercoord node, line and transformer loadings.
"""
from __future__ import annotations

import copy
import time

import numpy as np

from dercoord.loop import LoopResult


def run_pandapower_step(net) -> None:
    import pandapower

    pandapower.runpp(net, algorithm="nr", calculate_voltage_angles=True, trafo_model="t",
                     trafo_loading="current", tolerance_mva=1e-10, max_iteration=100,
                     numba=False)


def household_consumption(run: LoopResult, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Net consumption of every household in step ``k`` (MW, Mvar; load convention)."""
    hh = run.households
    p_kw = hh["p_load_kw"][k] + hh["ev_p_kw"][k] + hh["hp_p_kw"][k] - hh["pv_p_kw"][k]
    q_kvar = hh["q_load_kvar"][k] + hh["hp_q_kvar"][k] - hh["ev_q_kvar"][k] - hh["pv_q_kvar"][k]
    return p_kw / 1000.0, q_kvar / 1000.0


def validate_with_pandapower(run: LoopResult, steps=None) -> dict:
    """Largest |dercoord - pandapower| over the window's steps (all by default)."""
    started = time.perf_counter()
    scenario = run.scenario
    net = copy.deepcopy(scenario.net)
    loads = scenario.household_ids
    net.load.loc[loads, "scaling"] = 1.0
    node_of_bus = {int(bus): node for bus, node
                   in scenario.case.data["meta"]["pandapower"]["node_of_bus"].items()}
    position = {int(n): i for i, n in enumerate(scenario.case.handle.node_ids)}
    buses = np.array(sorted(node_of_bus))
    bus_rows = np.array([position[node_of_bus[b]] for b in buses])
    handle = scenario.case.handle
    line_ids, trafo_ids = np.asarray(handle.line_ids), np.asarray(handle.trafo_ids)
    n_lines = len(line_ids)
    worst = {"vm_pu": 0.0, "line_loading_percent": 0.0, "trafo_loading_percent": 0.0}
    steps = range(run.window.n_steps) if steps is None else steps
    for k in steps:
        p_mw, q_mvar = household_consumption(run, k)
        net.load.loc[loads, "p_mw"] = p_mw
        net.load.loc[loads, "q_mvar"] = q_mvar
        run_pandapower_step(net)
        ours_vm = run.vm_pu[k, bus_rows]
        worst["vm_pu"] = max(worst["vm_pu"], float(np.abs(
            ours_vm - net.res_bus.vm_pu.loc[buses].to_numpy()).max()))
        if n_lines:
            worst["line_loading_percent"] = max(worst["line_loading_percent"], float(np.abs(
                run.loading_percent[k, :n_lines]
                - net.res_line.loading_percent.loc[line_ids].to_numpy()).max()))
        if len(trafo_ids):
            worst["trafo_loading_percent"] = max(worst["trafo_loading_percent"], float(np.abs(
                run.loading_percent[k, n_lines:]
                - net.res_trafo.loading_percent.loc[trafo_ids].to_numpy()).max()))
    return {"steps": len(steps), "max_abs_diff": worst,
            "seconds": time.perf_counter() - started}
