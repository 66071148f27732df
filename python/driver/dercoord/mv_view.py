"""The MV view of a fleet: each LV feeder as its HV-side P/Q in an MV power flow, and the two
levels iterated to a fixed point.

For one snapshot, replacing an LV feeder by the P/Q at its transformer's HV side is exact; the
feeder's own power flow, however, assumed a slack voltage (``LV_SLACK_VM_PU``). The MV solution
gives each MV/LV transformer's HV voltage, which becomes the feeder's slack voltage, the feeder's
HV-side P/Q is recomputed, and so on until the slack voltages move by less than
``FIXED_POINT_TOL_PU`` (the feeders' implemented set-points stay as the closed loop chose them).

A feeder's power flow at another slack voltage needs no new network: with constant-power
injections, the solution at slack ``a v0`` equals ``a`` times the solution at slack ``v0`` for
the injections divided by ``a**2`` (voltages and currents times ``a``, powers and shunt
flows times ``a**2``), so every step of every round is one batched call on the feeder's case.

The MV grid is solved by dercoord's power flow on the MV case (``dercoord.mvlv.MvGrid``; the
MV level's own loads and sgens at their SimBench profiles), tested against pandapower's
``runpp``. MV limits are reported, not controlled.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from dercoord.case import Case

FIXED_POINT_TOL_PU = 1e-9
MAX_ROUNDS = 50
STEP_H = 0.25


@dataclass
class MvModel:
    """The MV case and where things sit in it (node positions), with the MV level's own
    injections (steps x nodes, kW / kvar, generation positive)."""

    case: Case
    net: object
    feeder_position: dict          # feeder name -> node position of its MV bus
    own_p_kw: np.ndarray
    own_q_kvar: np.ndarray
    time_index: pd.DatetimeIndex
    distance_km: np.ndarray        # (nodes,) distance from the substation along the lines
    limits: dict

    @property
    def n_lines(self) -> int:
        return int(self.case.handle.n_lines)


def mv_model(mv, limits: dict | None = None) -> MvModel:
    from dercoord import _core
    from dercoord.importers.pandapower import from_pandapower
    from dercoord.importers.simbench import profile_injections
    import pandapower.topology as topology

    data = from_pandapower(mv.net, name="MV")
    data["limits"] = dict(limits or _core.defaults()["limits"])
    case = Case.from_dict(data)
    node_of_bus = {int(b): n for b, n in data["meta"]["pandapower"]["node_of_bus"].items()}
    position = {node: i for i, node in enumerate(case.handle.node_ids)}
    feeder_position = {name: position[node_of_bus[bus]] for name, bus in mv.feeder_bus.items()}
    own_p, own_q = profile_injections(data, mv.net, mv.profiles)
    index = pd.date_range("2016-01-01", periods=len(own_p), freq="15min")
    distance = topology.calc_distance_to_bus(mv.net, int(mv.net.ext_grid["bus"].iloc[0]))
    distance_km = np.zeros(len(position))
    for bus, km in distance.items():
        if int(bus) in node_of_bus:
            distance_km[position[node_of_bus[int(bus)]]] = float(km)
    return MvModel(case, mv.net, feeder_position, own_p, own_q, index, distance_km,
                   data["limits"])


def mv_power_flow(model: MvModel, rows: slice, feeder_p_kw: dict, feeder_q_kvar: dict):
    """The MV power flow of steps ``rows`` with each feeder's HV-side P/Q (kW / kvar per
    step, consumption positive) at its MV bus; a ``dercoord.power_flow`` batch result."""
    from dercoord.power_flow import power_flow_batch

    p = model.own_p_kw[rows].copy()
    q = model.own_q_kvar[rows].copy()
    for name, values in feeder_p_kw.items():
        p[:, model.feeder_position[name]] -= values
        q[:, model.feeder_position[name]] -= feeder_q_kvar[name]
    return power_flow_batch(model.case, np.ascontiguousarray(p), np.ascontiguousarray(q))


def choose_mv_day(mv, scans: dict, template) -> str:
    """The MV grid's worst winter day (Dec-Feb, days from the window's start hour): the
    uncontrolled MV power flow of every profile step with the feeders' year-scan P/Q, days
    ranked as the feeders' year scans rank them (violations, then the lowest voltage)."""
    from dercoord.scan import WINTER_MONTHS, _day_table, _step_table, non_slack

    model = mv_model(mv, template.limits)
    rows = slice(0, len(model.time_index))
    batch = mv_power_flow(model, rows, {n: s["p_hv_kw"] for n, s in scans.items()},
                          {n: s["q_hv_kvar"] for n, s in scans.items()})
    steps = _step_table(batch, non_slack(model.case), model.case.handle.limits, model.time_index)
    steps.index = steps.index - pd.Timedelta(hours=template.start_hour)
    days = _day_table(steps)
    last = model.time_index[-1] - pd.Timedelta(hours=template.start_hour) \
        - pd.Timedelta(minutes=15 * (template.n_steps - 1))
    first = model.time_index[0] - pd.Timedelta(hours=template.start_hour)
    days = days[(days.index >= first) & (days.index <= last)]
    winter = days[days.index.month.isin(WINTER_MONTHS)]
    chosen = winter if len(winter) else days
    return str(chosen["score"].idxmax().date())


def lv_cases(source, names) -> dict:
    """Each feeder's network as a case (the scenario's grid: SimBench's device elements out of
    service; the node order of the workers' cases)."""
    from dercoord.importers.pandapower import from_pandapower
    from dercoord.scenario import household_net

    known = {f.name: f for f in source.feeders}
    return {n: Case.from_dict(from_pandapower(household_net(known[n].net), name=n))
            for n in names}


def lv_at_slack(case: Case, p_kw: np.ndarray, q_kvar: np.ndarray, slack_vm_pu: np.ndarray):
    """The feeder's power flow at slack voltage ``slack_vm_pu`` (per step): HV-side P/Q (kW /
    kvar) and node voltages (steps x nodes, pu), by the constant-power scaling."""
    v0 = float(case.data["slack"]["vm_pu"])
    ratio = np.asarray(slack_vm_pu, float) / v0
    scale = 1.0 / ratio ** 2
    handle = case.handle
    batch = handle.power_flow_batch(np.ascontiguousarray(p_kw * scale[:, None]),
                                    np.ascontiguousarray(q_kvar * scale[:, None]))
    from dercoord.fleet import lossless_where_not_converged

    trafo = handle.n_lines
    p_hv = np.asarray(batch.p_from_kw)[:, trafo] * ratio ** 2
    q_hv = np.asarray(batch.q_from_kvar)[:, trafo] * ratio ** 2
    p_hv, q_hv = lossless_where_not_converged(p_hv, q_hv, p_kw, q_kvar)
    return p_hv, q_hv, np.asarray(batch.vm_pu) * ratio[:, None], batch


def fixed_point(model: MvModel, rows: slice, cases: dict, injections: dict,
                tol_pu: float = FIXED_POINT_TOL_PU, max_rounds: int = MAX_ROUNDS) -> dict:
    """MV and LV solved together for fixed LV injections (``injections``: name -> (p_node_kw,
    q_node_kvar), steps x nodes). Round 1 is the MV power flow with the feeders' own HV-side P/Q
    (their slack at its own voltage); each further round puts the MV voltages at the MV/LV
    transformers into the feeders. Returns the MV batch, the feeders' HV-side P/Q, slack
    voltages and lowest LV voltage, and the rounds and largest last change (pu)."""
    from dercoord.scan import non_slack

    n = rows.stop - rows.start
    slack = {name: np.full(n, float(cases[name].data["slack"]["vm_pu"])) for name in cases}
    history = []
    for round_ in range(1, max_rounds + 1):
        p_hv, q_hv, lv_min = {}, {}, {}
        for name, case in cases.items():
            p_hv[name], q_hv[name], vm, _ = lv_at_slack(case, *injections[name], slack[name])
            with np.errstate(invalid="ignore"):
                lv_min[name] = np.nanmin(np.where(np.isfinite(vm), vm, np.nan)[:, non_slack(case)],
                                         axis=1, initial=np.inf)
        batch = mv_power_flow(model, rows, p_hv, q_hv)
        vm_mv = np.asarray(batch.vm_pu)
        new = {name: vm_mv[:, model.feeder_position[name]].copy() for name in cases}
        change = max(float(np.abs(new[name] - slack[name]).max()) for name in cases)
        history.append(change)
        slack = new
        if change < tol_pu:
            break
    return {"batch": batch, "p_hv_kw": p_hv, "q_hv_kvar": q_hv, "slack_vm_pu": slack,
            "lv_min_vm_pu": lv_min, "rounds": round_, "changes_pu": history,
            "converged": history[-1] < tol_pu}


@dataclass
class MvView:
    """MV results of the common window, uncontrolled and coordinated."""

    steps: pd.DataFrame              # per run and step: substation P/Q, MV extremes
    vm_pu: dict                      # run -> steps x MV node ids (pu)
    loading_percent: dict            # run -> steps x MV branches (percent)
    feeders: pd.DataFrame            # per feeder: slack voltages and LV voltages at them
    kpis: dict
    distance_km: pd.Series           # MV node id -> km from the substation
    branch_labels: list = field(default_factory=list)

    def write(self, out: Path) -> list[Path]:
        written = []
        tables = {"mv_steps": self.steps, "mv_feeders": self.feeders}
        for run in ("uncontrolled", "controlled"):
            tables[f"mv_vm_pu_{run}"] = self.vm_pu[run]
            tables[f"mv_loading_percent_{run}"] = self.loading_percent[run]
        kpis = pd.DataFrame(self.kpis["table"]).set_index("kpi")
        tables["mv_kpis"] = kpis
        for name, frame in tables.items():
            for suffix in (".parquet", ".csv"):
                path = out / f"{name}{suffix}"
                temporary = path.with_name(f".{path.name}.tmp")
                framed = frame.copy()
                framed.columns = [str(c) for c in framed.columns]
                framed.to_parquet(temporary) if suffix == ".parquet" else framed.to_csv(temporary)
                os.replace(temporary, path)
                written.append(path)
        return written


def mv_view(source, results: dict, template) -> MvView:
    """The MV view of a fleet's loop results (every feeder of ``source`` finished)."""
    model = mv_model(source.mv, template.limits)
    names = [f.name for f in source.feeders]
    cases = lv_cases(source, names)
    for name in names:
        if list(map(int, cases[name].handle.node_ids)) != list(results[name]["node_ids"]):
            raise RuntimeError(f"feeder {name}: node order differs from the worker's case")
    time_index = pd.DatetimeIndex(results[names[0]]["time"])
    start = int(model.time_index.get_loc(time_index[0]))
    rows = slice(start, start + len(time_index))
    handle = model.case.handle
    node_ids = list(map(int, handle.node_ids))
    labels = [f"line {i}" for i in handle.line_ids] + [f"trafo {i}" for i in handle.trafo_ids]
    runs, frames = {}, []
    vm, loading, feeder_rows = {}, {}, []
    for run in ("uncontrolled", "controlled"):
        injections = {n: (results[n][run]["p_node_kw"], results[n][run]["q_node_kvar"])
                      for n in names}
        fp = fixed_point(model, rows, cases, injections)
        # The plain replacement (round 1): the feeders' own HV-side P/Q.
        plain = mv_power_flow(model, rows, {n: results[n][run]["p_hv_kw"] for n in names},
                              {n: results[n][run]["q_hv_kvar"] for n in names})
        runs[run] = fp
        batch = fp["batch"]
        v = np.asarray(batch.vm_pu)
        ld = np.asarray(batch.loading_percent)
        vm[run] = pd.DataFrame(v, index=time_index, columns=node_ids)
        loading[run] = pd.DataFrame(ld, index=time_index, columns=labels)
        non_slack = np.asarray(node_ids) != model.case.data["slack"]["node"]
        trafo_cols = slice(model.n_lines, None)
        q_sub = np.asarray(batch.q_from_kvar)[:, model.n_lines:].sum(axis=1)
        frames.append(pd.DataFrame({
            "run": run, "time": time_index,
            # Drawn from the HV grid (import positive): the HV/MV transformers' HV side.
            "substation_p_kw": np.asarray(batch.p_from_kw)[:, model.n_lines:].sum(axis=1),
            "substation_q_kvar": q_sub,
            "substation_p_kw_without_fixed_point":
                np.asarray(plain.p_from_kw)[:, model.n_lines:].sum(axis=1),
            "lv_p_kw": sum(fp["p_hv_kw"][n] for n in names),
            "mv_min_vm_pu": v[:, non_slack].min(axis=1),
            "mv_max_vm_pu": v[:, non_slack].max(axis=1),
            "mv_max_line_loading_percent": ld[:, : model.n_lines].max(axis=1),
            "hv_mv_trafo_loading_percent": ld[:, trafo_cols].max(axis=1),
            "mv_losses_kw": np.asarray(batch.losses_kw),
            "converged": batch.converged,
        }))
        for n in names:
            feeder_rows.append({"feeder": n, "run": run,
                                "slack_vm_pu_min": float(fp["slack_vm_pu"][n].min()),
                                "slack_vm_pu_max": float(fp["slack_vm_pu"][n].max()),
                                "lv_min_vm_pu_at_mv_voltage": float(fp["lv_min_vm_pu"][n].min()),
                                "lv_min_vm_pu_alone": float(results[n]["kpis"][f"min_vm_pu_{run}"]),
                                "mv_bus_distance_km": float(model.distance_km[
                                    model.feeder_position[n]])})
    steps = pd.concat(frames, ignore_index=True)
    feeders = pd.DataFrame(feeder_rows)
    kpis = _mv_kpis(steps, runs, model, len(names))
    distance = pd.Series(model.distance_km, index=node_ids, name="distance_km")
    return MvView(steps, vm, loading, feeders, kpis, distance, labels)


def _mv_kpis(steps: pd.DataFrame, runs: dict, model: MvModel, n_feeders: int) -> dict:
    u = steps[steps["run"] == "uncontrolled"].reset_index(drop=True)
    c = steps[steps["run"] == "controlled"].reset_index(drop=True)
    limits = model.limits

    def violating(frame):
        return int(((frame["mv_min_vm_pu"] < limits["v_min_pu"])
                    | (frame["mv_max_vm_pu"] > limits["v_max_pu"])
                    | (frame["mv_max_line_loading_percent"] > limits["loading_max_percent"])
                    | (frame["hv_mv_trafo_loading_percent"] > limits["loading_max_percent"]))
                   .sum())

    peak_u, peak_c = float(u["substation_p_kw"].max()), float(c["substation_p_kw"].max())
    lv_u, lv_c = float(u["lv_p_kw"].max()), float(c["lv_p_kw"].max())
    diff = (u["substation_p_kw"] - c["substation_p_kw"]).to_numpy()
    rows = [
        ("substation peak import (kW)", peak_u, peak_c),
        ("substation lowest import (kW; < 0: export)", float(u["substation_p_kw"].min()),
         float(c["substation_p_kw"].min())),
        ("LV feeders' total peak at their HV sides (kW)", lv_u, lv_c),
        ("substation energy (kWh)", float(u["substation_p_kw"].sum() * STEP_H),
         float(c["substation_p_kw"].sum() * STEP_H)),
        ("lowest MV voltage (pu)", float(u["mv_min_vm_pu"].min()), float(c["mv_min_vm_pu"].min())),
        ("highest MV voltage (pu)", float(u["mv_max_vm_pu"].max()), float(c["mv_max_vm_pu"].max())),
        ("highest MV line loading (%)", float(u["mv_max_line_loading_percent"].max()),
         float(c["mv_max_line_loading_percent"].max())),
        ("highest HV/MV transformer loading (%)", float(u["hv_mv_trafo_loading_percent"].max()),
         float(c["hv_mv_trafo_loading_percent"].max())),
        ("MV steps with a violation", violating(u), violating(c)),
        ("MV losses (kWh)", float(u["mv_losses_kw"].sum() * STEP_H),
         float(c["mv_losses_kw"].sum() * STEP_H)),
        ("fixed-point rounds", runs["uncontrolled"]["rounds"], runs["controlled"]["rounds"]),
    ]
    return {
        "feeders": n_feeders,
        "window_start": str(u["time"].iloc[0]), "window_steps": len(u),
        "limits": limits,
        "substation_peak_kw": {"uncontrolled": peak_u, "controlled": peak_c},
        "peak_reduction_kw": peak_u - peak_c,
        "peak_reduction_percent": 100.0 * (peak_u - peak_c) / abs(peak_u) if peak_u else 0.0,
        "lv_total_peak_kw": {"uncontrolled": lv_u, "controlled": lv_c},
        "lv_total_peak_reduction_kw": lv_u - lv_c,
        # Energy the coordination moved: what it took out of some steps (and put into others
        # or left undelivered: the difference of the two energies).
        "energy_shifted_kwh": float(np.clip(diff, 0.0, None).sum() * STEP_H),
        "energy_added_kwh": float(np.clip(-diff, 0.0, None).sum() * STEP_H),
        "fixed_point": {run: {"rounds": r["rounds"], "changes_pu": r["changes_pu"],
                              "converged": bool(r["converged"]), "tol_pu": FIXED_POINT_TOL_PU}
                        for run, r in runs.items()},
        "fixed_point_effect_on_substation_peak_kw": {
            run: float(frame["substation_p_kw"].max()
                       - frame["substation_p_kw_without_fixed_point"].max())
            for run, frame in (("uncontrolled", u), ("controlled", c))},
        "table": [{"kpi": k, "uncontrolled": a, "controlled": b} for k, a, b in rows],
    }


def kpi_lines(kpis: dict) -> str:
    """The MV KPI table as text."""
    lines = [f"  {'MV KPI':40s} {'uncontrolled':>14s} {'coordinated':>14s}"]
    for row in kpis["table"]:
        a, b = row["uncontrolled"], row["controlled"]
        fmt = (lambda x: f"{x:14,.4f}") if isinstance(a, float) and abs(a) < 10 else \
            (lambda x: f"{x:14,.1f}") if isinstance(a, float) else (lambda x: f"{x:14d}")
        lines.append(f"  {row['kpi']:40s} {fmt(a)} {fmt(b)}")
    lines.append(f"  peak reduction {kpis['peak_reduction_kw']:,.1f} kW "
                 f"({kpis['peak_reduction_percent']:.2f} %), energy shifted "
                 f"{kpis['energy_shifted_kwh']:,.1f} kWh")
    return "\n".join(lines)
