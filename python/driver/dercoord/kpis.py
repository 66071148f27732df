"""Key performance indicators of a window, with and without control (model.md section 7).

Every grid number comes from the power flow of what was implemented (``LoopResult.vm_pu``,
``loading_percent``), never from the optimisation model.
"""
from __future__ import annotations

import numpy as np

from dercoord.devices import ENERGY_TOL_KWH
from dercoord import _core
from dercoord.loop import LoopResult
from dercoord.scan import non_slack

#: Violations below the core's re-check tolerances are the solver's tolerance, not a grid
#: problem (the same rule as the step's after-state).
_TOLERANCES = _core.defaults()["coordination"]
VOLTAGE_TOL_PU = _TOLERANCES["recheck_tol_vm_pu"]
LOADING_TOL_PERCENT = _TOLERANCES["recheck_tol_loading_percent"]


def grid_kpis(run: LoopResult) -> dict:
    """Violations and extremes of the implemented grid state over the window. On a three-phase
    run every phase of every non-slack node and every conductor is checked, and the steps with
    a violation on each phase are counted (``violating_steps_phase_a``, ...), as is the
    largest voltage unbalance factor."""
    limits = dict(run.limits or run.scenario.case.handle.limits)
    vm = run.vm_pu[:, non_slack(run.scenario.case)]
    loading = run.loading_percent
    under_by = vm < limits["v_min_pu"] - VOLTAGE_TOL_PU
    over_by = vm > limits["v_max_pu"] + VOLTAGE_TOL_PU
    overloaded_by = loading > limits["loading_max_percent"] + LOADING_TOL_PERCENT
    under, over, overloaded = (_any_per_step(m) for m in (under_by, over_by, overloaded_by))
    steps = run.steps
    out = {
        "steps": int(run.window.n_steps),
        "violating_steps": int((under | over | overloaded).sum()),
        "under_voltage_steps": int(under.sum()),
        "over_voltage_steps": int(over.sum()),
        "overloading_steps": int(overloaded.sum()),
        "min_vm_pu": float(vm.min()),
        "max_vm_pu": float(vm.max()),
        "max_loading_percent": float(loading.max()),
        "losses_kwh": float(steps["implemented_losses_kw"].sum() * run.scenario.params.step_h),
        "not_converged_steps": int((steps["implemented_status"] != "converged").sum()),
        # Steps that violate as implemented although the decision's own (forecast) after-state
        # did not: the forecast was wrong.
        "violating_steps_from_forecast_error": int(
            ((under | over | overloaded) & (steps["decided_n_violations"] == 0).to_numpy()).sum()),
    }
    if run.three_phase:
        out.update(_phase_kpis(run, limits, under_by | over_by, overloaded_by))
        out["violating_steps"] = int((under | over | overloaded | out.pop("_unbalanced")).sum())
    return out


def _any_per_step(mask: np.ndarray) -> np.ndarray:
    """(steps,) whether any value of a step's (steps x ...) mask is set."""
    return mask.reshape(len(mask), -1).any(axis=1)


def _phase_kpis(run: LoopResult, limits: dict, voltage_by: np.ndarray,
                overloaded_by: np.ndarray) -> dict:
    """Per phase: the steps with a voltage or loading violation on it, its extremes; the
    largest VUF over the window and the steps above the case's VUF limit (if it sets one)."""
    out = {}
    for k, phase in enumerate("abc"):
        on_phase = voltage_by[..., k].any(axis=1) | overloaded_by[..., k].any(axis=1)
        out[f"violating_steps_phase_{phase}"] = int(on_phase.sum())
        out[f"min_vm_pu_phase_{phase}"] = float(run.vm_pu[:, non_slack(run.scenario.case), k].min())
    vuf = run.steps["implemented_max_vuf_percent"].to_numpy(float)
    out["max_vuf_percent"] = float(np.nanmax(vuf))
    vuf_max = limits.get("vuf_max_percent")
    unbalanced = (vuf > vuf_max) if vuf_max is not None else np.zeros(len(vuf), bool)
    out["unbalance_steps"] = int(unbalanced.sum())
    out["_unbalanced"] = unbalanced
    return out


def device_kpis(run: LoopResult) -> dict:
    """Energy curtailed by device type, EV satisfaction and tank band (model.md section 5)."""
    hh = run.households
    step_h = run.scenario.params.step_h
    band = run.scenario.params.tank_band_degc
    temp_dev = np.vstack([hh["hp_temp_dev_degc"], run.tanks.temp_dev_degc[None, :]])
    has_hp = run.scenario.hp_p_max_kw > 0
    full = run.ev.full_at_departure()
    heat_capacity = run.tanks.heat_capacity_kwh_per_degc
    return {
        # What the sun gave and the heat actually asked for (the forecasts where they are perfect).
        "pv_curtailed_kwh": _positive_kwh(hh["pv_p_available_kw"] - hh["pv_p_kw"], step_h),
        "ev_curtailed_kwh": _positive_kwh(hh["ev_p_sched_kw"] - hh["ev_p_kw"], step_h),
        "hp_down_regulated_kwh": _positive_kwh(hh["hp_p_sched_kw"] - hh["hp_p_kw"], step_h),
        "hp_up_regulated_kwh": _positive_kwh(hh["hp_p_kw"] - hh["hp_p_sched_kw"], step_h),
        "ev_energy_needed_kwh": float(run.ev.sessions.need_kwh[run.ev.sessions.exists].sum()),
        "ev_energy_delivered_kwh": float(run.ev.delivered_kwh.sum()),
        "ev_sessions": int(full.size),
        "evs_full_at_departure": int(full.sum()),
        "ev_min_soc_at_departure": (float(run.ev.delivered_share().min()) if full.size
                                    else 1.0),
        "hp_energy_kwh": float(hh["hp_p_kw"].sum() * step_h),
        "hp_profile_energy_kwh": float(hh["hp_p_profile_actual_kw"].sum() * step_h),
        "heat_deficit_at_end_kwh": float(-(run.tanks.temp_dev_degc * heat_capacity).sum()),
        "tank_max_abs_dev_degc": float(np.abs(temp_dev).max()),
        "tank_min_dev_degc": float(temp_dev.min()),
        "tanks_within_band": int(((np.abs(temp_dev) <= band + 1e-9).all(axis=0) & has_hp).sum()),
        "tanks": int(has_hp.sum()),
        "ev_energy_balance_error_kwh": float(abs(hh["ev_p_kw"].sum() * step_h
                                                 - run.ev.delivered_kwh.sum())),
    }


def _positive_kwh(difference_kw: np.ndarray, step_h: float) -> float:
    return float(np.clip(difference_kw, 0.0, None).sum() * step_h)


def coordination_kpis(run: LoopResult) -> dict:
    """How often and how well the coordination ran, and what a step costs in time."""
    steps = run.steps
    coordinated = steps["coordinated"].astype(bool)
    out = {
        "coordinated_steps": int(coordinated.sum()),
        "status_counts": {str(k): int(v) for k, v in steps["status"].value_counts().items()},
        "time_per_step_s_mean": float(steps["time_step_s"].mean()),
        "time_per_step_s_max": float(steps["time_step_s"].max()),
        "time_power_flow_s_mean": float(steps["time_power_flow_s"].mean()),
        "time_loop_s": float(run.seconds_total),
    }
    if coordinated.any():
        sub = steps[coordinated]
        out.update({
            "time_per_coordinated_step_s_mean": float(sub["time_step_s"].mean()),
            "time_solve_s_mean": float(sub["time_solve_s"].mean()),
            "time_outside_solve_s_mean": float((sub["time_step_s"] - sub["time_solve_s"]).mean()),
            "relaxation_gap_max_pu": float(sub["relaxation_gap_max_pu"].max()),
            "relaxation_gap_median_pu": float(sub["relaxation_gap_max_pu"].median()),
            "recheck_rounds_max": int(sub["rounds"].max()),
            "recheck_rounds_mean": float(sub["rounds"].mean()),
            "steps_with_unmet_limits": int((sub["unmet_limits"] > 0).sum()),
        })
    return out


def window_kpis(run: LoopResult) -> dict:
    """All KPIs of one run."""
    return {"grid": grid_kpis(run), "devices": device_kpis(run),
            "coordination": coordination_kpis(run)}


def _r(value: float, digits: int) -> float:
    """Rounded, without a negative zero."""
    return round(value, digits) + 0.0


def kpi_table(uncontrolled: LoopResult, controlled: LoopResult) -> list[tuple[str, object, object]]:
    """(KPI, uncontrolled, controlled) rows for the report."""
    return kpi_rows(uncontrolled, controlled)


def kpi_rows(*runs: LoopResult) -> list[tuple]:
    """(KPI, one value per run) rows: the report's table for any number of runs of the same
    window (e.g. uncontrolled, balanced and unbalanced coordination). Three-phase runs add the
    steps with a violation per phase, the worst voltage per phase and the largest VUF."""
    k = [window_kpis(run) for run in runs]

    def row(name: str, value) -> tuple:
        return (name, *(value(x) for x in k))

    def g(key: str, digits: int | None = None):
        return lambda x: x["grid"][key] if digits is None else _r(x["grid"][key], digits)

    rows = [row("steps with a violation", g("violating_steps"))]
    if all(run.three_phase for run in runs):
        rows += [row(f"  with a violation on phase {p}", g(f"violating_steps_phase_{p}"))
                 for p in "abc"]
    rows += [
        row("  under-voltage steps", g("under_voltage_steps")),
        row("  overloading steps", g("overloading_steps")),
        row("  of them from forecast error", g("violating_steps_from_forecast_error")),
        row("lowest voltage (pu)", g("min_vm_pu", 4)),
        row("highest voltage (pu)", g("max_vm_pu", 4)),
    ]
    if all(run.three_phase for run in runs):
        rows += [row(f"  lowest voltage on phase {p} (pu)", g(f"min_vm_pu_phase_{p}", 4))
                 for p in "abc"]
        rows.append(row("highest voltage unbalance (VUF, %)", g("max_vuf_percent", 3)))
    def dev(key: str, digits: int):
        return lambda x: _r(x["devices"][key], digits)

    rows += [
        row("highest loading (%)", g("max_loading_percent", 1)),
        row("losses (kWh)", g("losses_kwh", 1)),
        row("coordinated steps", lambda x: x["coordination"]["coordinated_steps"]),
        row("PV curtailed (kWh)", dev("pv_curtailed_kwh", 2)),
        row("EV curtailed vs the step's schedule (kWh, summed over steps)",
            dev("ev_curtailed_kwh", 2)),
        row("EV energy missing at departure (kWh)", lambda x: _r(
            x["devices"]["ev_energy_needed_kwh"] - x["devices"]["ev_energy_delivered_kwh"], 4)),
        row("HP down-regulated vs the step's schedule (kWh, summed)",
            dev("hp_down_regulated_kwh", 2)),
        row("HP up-regulated (kWh)", dev("hp_up_regulated_kwh", 2)),
        row("HP energy vs its profile (kWh)", lambda x: _r(
            x["devices"]["hp_energy_kwh"] - x["devices"]["hp_profile_energy_kwh"], 2)),
        row("tank heat missing at the end (kWh_th)",
            lambda x: _r(x["devices"]["heat_deficit_at_end_kwh"], 2)),
        row("EVs full at departure", lambda x: f"{x['devices']['evs_full_at_departure']}/"
                                              f"{x['devices']['ev_sessions']}"),
        row("tanks within +-5 degC", lambda x: f"{x['devices']['tanks_within_band']}/"
                                              f"{x['devices']['tanks']}"),
        row("largest tank deviation (degC)", dev("tank_max_abs_dev_degc", 2)),
        row("time per step, mean (s)",
            lambda x: round(x["coordination"]["time_per_step_s_mean"], 4)),
    ]
    if any("relaxation_gap_max_pu" in x["coordination"] for x in k):
        rows.append(row("largest relaxation gap (pu)", lambda x: (
            f"{x['coordination']['relaxation_gap_max_pu']:.2e}"
            if "relaxation_gap_max_pu" in x["coordination"] else "-")))
        rows.append(row("time per coordinated step, mean (s)", lambda x: (
            round(x["coordination"]["time_per_coordinated_step_s_mean"], 3)
            if "time_per_coordinated_step_s_mean" in x["coordination"] else "-")))
    return rows
