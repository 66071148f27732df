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
    """Violations and extremes of the implemented grid state over the window."""
    limits = run.scenario.case.handle.limits
    vm = run.vm_pu[:, non_slack(run.scenario.case)]
    loading = run.loading_percent
    under = (vm < limits["v_min_pu"] - VOLTAGE_TOL_PU).any(axis=1)
    over = (vm > limits["v_max_pu"] + VOLTAGE_TOL_PU).any(axis=1)
    overloaded = (loading > limits["loading_max_percent"] + LOADING_TOL_PERCENT).any(axis=1)
    step_h = run.scenario.params.step_h
    return {
        "steps": int(run.window.n_steps),
        "violating_steps": int((under | over | overloaded).sum()),
        "under_voltage_steps": int(under.sum()),
        "over_voltage_steps": int(over.sum()),
        "overloading_steps": int(overloaded.sum()),
        "min_vm_pu": float(vm.min()),
        "max_vm_pu": float(vm.max()),
        "max_loading_percent": float(loading.max()),
        "losses_kwh": float(run.steps["implemented_losses_kw"].sum() * step_h),
        "not_converged_steps": int((run.steps["implemented_status"] != "converged").sum()),
        # Steps that violate as implemented although the decision's own (forecast) after-state
        # did not: the forecast was wrong.
        "violating_steps_from_forecast_error": int(
            ((under | over | overloaded) & (run.steps["decided_n_violations"] == 0).to_numpy()).sum()),
    }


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
    u, c = window_kpis(uncontrolled), window_kpis(controlled)
    rows = [
        ("steps with a violation", u["grid"]["violating_steps"], c["grid"]["violating_steps"]),
        ("  under-voltage steps", u["grid"]["under_voltage_steps"], c["grid"]["under_voltage_steps"]),
        ("  overloading steps", u["grid"]["overloading_steps"], c["grid"]["overloading_steps"]),
        ("  of them from forecast error", u["grid"]["violating_steps_from_forecast_error"],
         c["grid"]["violating_steps_from_forecast_error"]),
        ("lowest voltage (pu)", round(u["grid"]["min_vm_pu"], 4), round(c["grid"]["min_vm_pu"], 4)),
        ("highest voltage (pu)", round(u["grid"]["max_vm_pu"], 4), round(c["grid"]["max_vm_pu"], 4)),
        ("highest loading (%)", round(u["grid"]["max_loading_percent"], 1),
         round(c["grid"]["max_loading_percent"], 1)),
        ("losses (kWh)", round(u["grid"]["losses_kwh"], 1), round(c["grid"]["losses_kwh"], 1)),
        ("coordinated steps", 0, c["coordination"]["coordinated_steps"]),
        ("PV curtailed (kWh)", 0.0, round(c["devices"]["pv_curtailed_kwh"], 2)),
        ("EV curtailed vs the step's schedule (kWh, summed over steps)", 0.0,
         round(c["devices"]["ev_curtailed_kwh"], 2)),
        ("EV energy missing at departure (kWh)",
         _r(u["devices"]["ev_energy_needed_kwh"] - u["devices"]["ev_energy_delivered_kwh"], 4),
         _r(c["devices"]["ev_energy_needed_kwh"] - c["devices"]["ev_energy_delivered_kwh"], 4)),
        ("HP down-regulated vs the step's schedule (kWh, summed)", 0.0,
         round(c["devices"]["hp_down_regulated_kwh"], 2)),
        ("HP up-regulated (kWh)", 0.0, round(c["devices"]["hp_up_regulated_kwh"], 2)),
        ("HP energy vs its profile (kWh)",
         _r(u["devices"]["hp_energy_kwh"] - u["devices"]["hp_profile_energy_kwh"], 2),
         _r(c["devices"]["hp_energy_kwh"] - c["devices"]["hp_profile_energy_kwh"], 2)),
        ("tank heat missing at the end (kWh_th)", _r(u["devices"]["heat_deficit_at_end_kwh"], 2),
         _r(c["devices"]["heat_deficit_at_end_kwh"], 2)),
        ("EVs full at departure", f"{u['devices']['evs_full_at_departure']}/{u['devices']['ev_sessions']}",
         f"{c['devices']['evs_full_at_departure']}/{c['devices']['ev_sessions']}"),
        ("tanks within +-5 degC", f"{u['devices']['tanks_within_band']}/{u['devices']['tanks']}",
         f"{c['devices']['tanks_within_band']}/{c['devices']['tanks']}"),
        ("largest tank deviation (degC)", round(u["devices"]["tank_max_abs_dev_degc"], 2),
         round(c["devices"]["tank_max_abs_dev_degc"], 2)),
        ("time per step, mean (s)", round(u["coordination"]["time_per_step_s_mean"], 4),
         round(c["coordination"]["time_per_step_s_mean"], 4)),
    ]
    if "relaxation_gap_max_pu" in c["coordination"]:
        rows.append(("largest relaxation gap (pu)", "-",
                     f"{c['coordination']['relaxation_gap_max_pu']:.2e}"))
        rows.append(("time per coordinated step, mean (s)", "-",
                     round(c["coordination"]["time_per_coordinated_step_s_mean"], 3)))
    return rows
