"""The paper's figures (model.md section 7) as PNG files, from the runs with and without control.

network_map, household_profiles, voltage_cdf, loading_cdf, slot_before_after,
ev_charging_profiles, tank_temperature, socp_vs_power_flow (all in ``figures/``); on a
three-phase grid also phase_voltages (the lowest voltage of each phase and the largest VUF,
step by step). On a three-phase grid a node's voltage in the map and the feeder profile is its
lowest phase; the CDFs hold every phase and conductor.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dercoord.loop import LoopResult
from dercoord.scan import non_slack

CLOCK_HOUR_LABEL = "hour of the day (24 and above: the next day)"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_figures(uncontrolled: LoopResult, controlled: LoopResult, out_dir: Path) -> list[Path]:
    """Render every figure into ``out_dir``; returns the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = {
        "network_map": lambda: network_map(uncontrolled, controlled),
        "household_profiles": lambda: household_profiles(uncontrolled),
        "voltage_cdf": lambda: voltage_cdf(uncontrolled, controlled),
        "loading_cdf": lambda: loading_cdf(uncontrolled, controlled),
        "slot_before_after": lambda: slot_before_after(controlled),
        "ev_charging_profiles": lambda: ev_charging_profiles(controlled),
        "tank_temperature": lambda: tank_temperature(controlled),
        "socp_vs_power_flow": lambda: socp_vs_power_flow(controlled),
    }
    if controlled.three_phase:
        figures["phase_voltages"] = lambda: phase_voltages(
            {"without coordination": uncontrolled, "with coordination": controlled})
    plt = _pyplot()
    paths = []
    for name, draw in figures.items():
        fig = draw()
        if fig is None:
            continue
        path = out_dir / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def _hours(run: LoopResult) -> np.ndarray:
    return run.window.start_step * run.scenario.params.step_h % 24 + \
        np.arange(run.window.n_steps) * run.scenario.params.step_h


def _node_xy(run: LoopResult) -> np.ndarray | None:
    """(nodes x 2) bus coordinates from pandapower's ``bus.geo`` (GeoJSON points), if any."""
    net = run.scenario.net
    if net is None or "geo" not in net.bus:
        return None
    xy = []
    for node_id in run.scenario.case.handle.node_ids:
        geo = net.bus.at[int(node_id), "geo"]
        if not isinstance(geo, str):
            return None
        xy.append(json.loads(geo)["coordinates"][:2])
    return np.asarray(xy, dtype=float)


def _is_geographic(xy: np.ndarray) -> bool:
    """Whether the coordinates look like longitude / latitude in degrees."""
    return bool(np.all(np.abs(xy[:, 0]) <= 180.0) and np.all(np.abs(xy[:, 1]) <= 90.0))


def _format_map_axes(ax, xy: np.ndarray) -> None:
    """Few, rotated tick labels; axis names; true proportions (cos(latitude) for degrees)."""
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(4))
    ax.yaxis.set_major_locator(MaxNLocator(5))
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.tick_params(axis="x", labelrotation=30)
    if _is_geographic(xy):
        ax.set_xlabel("longitude (deg)")
        if ax.get_subplotspec().is_first_col():
            ax.set_ylabel("latitude (deg)")
        ax.set_aspect(1.0 / max(np.cos(np.radians(xy[:, 1].mean())), 1e-3), adjustable="datalim")
    else:
        ax.set_xlabel("x")
        if ax.get_subplotspec().is_first_col():
            ax.set_ylabel("y")
        ax.set_aspect("equal", adjustable="datalim")


def network_map(uncontrolled: LoopResult, controlled: LoopResult):
    """Lines of the grid, nodes coloured by their lowest voltage over the window."""
    xy = _node_xy(uncontrolled)
    if xy is None:
        return None
    plt = _pyplot()
    data = uncontrolled.scenario.case.data
    position = {int(i): k for k, i in enumerate(uncontrolled.scenario.case.handle.node_ids)}
    fig, axes = plt.subplots(1, 2, figsize=(12, 6), sharey=True, layout="constrained")
    for ax, run, title in ((axes[0], uncontrolled, "without coordination"),
                           (axes[1], controlled, "with coordination")):
        for line in data.get("lines", []):
            a, b = position[line["from_node"]], position[line["to_node"]]
            ax.plot(xy[[a, b], 0], xy[[a, b], 1], color="0.6", lw=0.8, zorder=1)
        lowest = run.vm_pu.min(axis=0)
        lowest = lowest.min(axis=-1) if run.three_phase else lowest
        dots = ax.scatter(xy[:, 0], xy[:, 1], c=lowest, cmap="RdYlGn",
                          vmin=0.85, vmax=1.0, s=18, zorder=2)
        slack = position[data["slack"]["node"]]
        ax.scatter(*xy[slack], marker="s", s=60, color="k", zorder=3, label="MV/LV substation")
        ax.set_title(f"lowest voltage over the day, {title}", fontsize=10)
        _format_map_axes(ax, xy)
        ax.legend(loc="best", fontsize=8)
    fig.colorbar(dots, ax=axes, label="min voltage (pu)")
    fig.suptitle(f"{uncontrolled.scenario.grid}: {uncontrolled.scenario.n_households} households")
    return fig


def household_profiles(run: LoopResult, household: int | None = None):
    """Base load, PV, EV and HP of one household over the window (uncontrolled schedules)."""
    plt = _pyplot()
    hh = run.households
    j = int(np.argmax(hh["hp_p_profile_kw"].sum(axis=0))) if household is None else household
    hours = _hours(run)
    fig, ax = plt.subplots(figsize=(10, 4))
    for name, label in (("p_load_kw", "base load"), ("pv_p_fore_kw", "PV"),
                        ("ev_p_sched_kw", "EV"), ("hp_p_profile_kw", "HP")):
        ax.step(hours, hh[name][:, j], where="post", label=label)
    ax.set_xlabel(CLOCK_HOUR_LABEL)
    ax.set_ylabel("power (kW)")
    ax.set_title(f"household {run.scenario.household_ids[j]}: profiles of the selected day")
    ax.legend()
    fig.tight_layout()
    return fig


def _cdf(ax, values: np.ndarray, label: str) -> None:
    values = np.sort(values.ravel())
    ax.plot(values, np.arange(1, len(values) + 1) / len(values), label=label)


def voltage_cdf(uncontrolled: LoopResult, controlled: LoopResult):
    plt = _pyplot()
    keep = non_slack(controlled.scenario.case)
    fig, ax = plt.subplots(figsize=(7, 4))
    _cdf(ax, uncontrolled.vm_pu[:, keep], "without coordination")
    _cdf(ax, controlled.vm_pu[:, keep], "with coordination")
    ax.axvline(controlled.scenario.case.handle.limits["v_min_pu"], color="k", ls="--", lw=0.8,
               label="limit")
    ax.set_xlabel("node voltage (pu), all nodes"
                  f"{', phases' if controlled.three_phase else ''} and steps (power flow)")
    ax.set_ylabel("CDF")
    ax.legend()
    fig.tight_layout()
    return fig


def loading_cdf(uncontrolled: LoopResult, controlled: LoopResult):
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    _cdf(ax, uncontrolled.loading_percent, "without coordination")
    _cdf(ax, controlled.loading_percent, "with coordination")
    ax.axvline(controlled.scenario.case.handle.limits["loading_max_percent"], color="k",
               ls="--", lw=0.8, label="limit")
    ax.set_xlabel(f"{'conductor' if controlled.three_phase else 'branch'} loading (%), all "
                  "branches and steps (power flow)")
    ax.set_ylabel("CDF")
    ax.legend()
    fig.tight_layout()
    return fig


def worst_coordinated_step(run: LoopResult) -> int | None:
    """The coordinated step with the lowest voltage at the schedules."""
    steps = run.steps
    coordinated = steps["coordinated"].astype(bool).to_numpy()
    if not coordinated.any():
        return None
    lowest = np.where(coordinated, steps["schedule_min_vm_pu"].to_numpy(float), np.inf)
    return int(np.argmin(lowest))


def feeder_distances(run: LoopResult) -> tuple[np.ndarray, np.ndarray, str]:
    """Each node's electrical distance from the MV/LV transformer along the feeder.

    Returns ``(distance, feeder, unit)`` in node order: the cable length (km) summed along the
    path from the transformer's LV node where the pandapower net gives ``length_km`` for every
    line, else the line impedance ``|r + jx|`` (ohm) summed; ``feeder`` is the index of the
    feeder branch (the line leaving the transformer's LV node that the path starts with), -1 for
    the slack and the transformer nodes. Nodes not reached get NaN.
    """
    data = run.scenario.case.data
    node_ids = [int(i) for i in run.scenario.case.handle.node_ids]
    position = {i: k for k, i in enumerate(node_ids)}
    lines = data.get("lines", [])
    net_lines = getattr(run.scenario.net, "line", None)
    lengths = None
    if net_lines is not None and "length_km" in net_lines and lines and all(
            line["id"] in net_lines.index for line in lines):
        lengths = [float(net_lines.at[line["id"], "length_km"]) for line in lines]
        unit = "cable length from the transformer (km)"
    else:
        lengths = [float(np.hypot(line["r_ohm"], line["x_ohm"])) for line in lines]
        unit = "line impedance |r + jx| from the transformer (ohm)"
    neighbours: dict[int, list[tuple[int, float, bool]]] = {k: [] for k in range(len(node_ids))}
    for line, length in zip(lines, lengths):
        a, b = position[line["from_node"]], position[line["to_node"]]
        neighbours[a].append((b, length, True))
        neighbours[b].append((a, length, True))
    for trafo in data.get("transformers", []):
        a, b = position[trafo["hv_node"]], position[trafo["lv_node"]]
        neighbours[a].append((b, 0.0, False))
        neighbours[b].append((a, 0.0, False))
    distance = np.full(len(node_ids), np.nan)
    feeder = np.full(len(node_ids), -1, dtype=int)
    start = position[data["slack"]["node"]]
    distance[start] = 0.0
    queue, n_feeders = [start], 0
    while queue:
        a = queue.pop(0)
        for b, length, is_line in neighbours[a]:
            if not np.isnan(distance[b]):
                continue
            distance[b] = distance[a] + length
            if feeder[a] >= 0:
                feeder[b] = feeder[a]
            elif is_line:
                feeder[b], n_feeders = n_feeders, n_feeders + 1
            queue.append(b)
    return distance, feeder, unit


def _household_feeder(run: LoopResult, feeder: np.ndarray) -> np.ndarray:
    return feeder[np.asarray(run.scenario.node_position)]


def slot_before_after(run: LoopResult):
    """One slot: the voltage profile along each feeder and the EV / HP / PV power per feeder,
    schedules (before) vs set-points (after)."""
    k = worst_coordinated_step(run)
    if k is None:
        return None
    plt = _pyplot()
    distance, feeder, unit = feeder_distances(run)
    data = run.scenario.case.data
    position = {int(i): n for n, i in enumerate(run.scenario.case.handle.node_ids)}
    feeders = sorted(set(int(f) for f in feeder if f >= 0))
    colour = {f: f"C{n % 10}" for n, f in enumerate(feeders)}
    fig, axes = plt.subplots(3, 1, figsize=(10, 10), gridspec_kw={"height_ratios": [3, 2, 1.4]})
    ax = axes[0]
    vm_before, vm_after = run.vm_pu_schedule[k], run.vm_pu[k]
    if run.three_phase:
        vm_before, vm_after = vm_before.min(axis=-1), vm_after.min(axis=-1)
    for line in data.get("lines", []):
        a, b = position[line["from_node"]], position[line["to_node"]]
        f = max(feeder[a], feeder[b])
        for vm, style in ((vm_before, ":"), (vm_after, "-")):
            ax.plot(distance[[a, b]], vm[[a, b]], style, color=colour.get(f, "0.5"), lw=0.9)
    for f in feeders:
        on = feeder == f
        ax.scatter(distance[on], vm_before[on], s=12, facecolors="none",
                   edgecolors=colour[f])
        ax.scatter(distance[on], vm_after[on], s=12, color=colour[f],
                   label=f"feeder {f + 1}")
    ax.plot([], [], ":o", color="0.3", mfc="none", ms=4, label="before (schedules)")
    ax.plot([], [], "-o", color="0.3", ms=4, label="after (set-points)")
    ax.axhline(run.scenario.case.handle.limits["v_min_pu"], color="k", ls="--", lw=0.8,
               label="lower limit")
    ax.set_ylabel(f"voltage (pu){', lowest phase' if run.three_phase else ''}, power flow")
    ax.set_xlabel(unit)
    ax.legend(fontsize=7, ncol=2, loc="best")
    ax.set_title("voltage along each feeder", fontsize=10)

    hh = run.households
    hh_feeder = _household_feeder(run, feeder)
    x = np.arange(len(feeders))
    bars = (("ev_p_sched_kw", "ev_p_kw", "EV", 0), ("hp_p_sched_kw", "hp_p_kw", "HP", 2),
            ("pv_p_fore_kw", "pv_p_kw", "PV", 4))
    width = 0.13
    shown = []
    for before, after, label, n in bars:
        b = np.array([hh[before][k][hh_feeder == f].sum() for f in feeders])
        a = np.array([hh[after][k][hh_feeder == f].sum() for f in feeders])
        if np.abs(b).max() >= 1e-6 or np.abs(a).max() >= 1e-6:  # no PV bars at night
            shown.append((label, n, b, a))
    for m, (label, n, b, a) in enumerate(shown):
        centre = (2 * m + 0.5 - len(shown)) * width
        axes[1].bar(x + centre, b, width, color=f"C{n}", alpha=0.45, label=f"{label} before")
        axes[1].bar(x + centre + width, a, width, color=f"C{n}", label=f"{label} after")
    axes[1].set_ylabel("power, sum over the feeder (kW)")
    axes[1].set_xticks(x, [f"feeder {f + 1}" for f in feeders])
    axes[1].legend(fontsize=7, ncol=5)
    axes[1].set_title("EV / HP / PV power per feeder (devices with power in this slot): "
                      "schedules (before) and set-points (after)", fontsize=10)
    q = np.array([hh["ev_q_kvar"][k][hh_feeder == f].sum() for f in feeders])
    changed = np.abs(hh["ev_p_kw"][k] - hh["ev_p_sched_kw"][k]) > 1e-6
    changed |= np.abs(hh["hp_p_kw"][k] - hh["hp_p_sched_kw"][k]) > 1e-6
    changed |= np.abs(hh["ev_q_kvar"][k]) > 1e-6
    n_changed = [int((changed & (hh_feeder == f)).sum()) for f in feeders]
    n_total = [int((hh_feeder == f).sum()) for f in feeders]
    axes[2].bar(x, q, 0.5, color="C4")
    for xi, qi, c, t in zip(x, q, n_changed, n_total):
        axes[2].annotate(f"{c} of {t} households changed", (xi, qi), ha="center",
                         va="bottom", fontsize=7)
    axes[2].set_ylabel("EV reactive\ninjection (kvar)")
    axes[2].set_xticks(x, [f"feeder {f + 1}" for f in feeders])
    axes[2].margins(y=0.25)
    fig.suptitle(f"slot {run.time_index[k]}: before / after coordination")
    fig.tight_layout()
    return fig


def ev_households_to_show(run: LoopResult, n: int = 3) -> list[int]:
    """One EV that was never curtailed and the (n-1) most curtailed ones."""
    curtailed_kwh = np.clip(run.households["ev_p_sched_kw"] - run.households["ev_p_kw"],
                            0, None).sum(axis=0)
    order = list(np.argsort(-curtailed_kwh))
    untouched = [j for j in range(len(curtailed_kwh)) if curtailed_kwh[j] < 1e-6]
    chosen = ([untouched[0]] if untouched else []) + [j for j in order if curtailed_kwh[j] > 1e-6]
    return chosen[:n]


def ev_charge_label(run: LoopResult) -> tuple[str, str]:
    """(legend, axis) names of the loop's ``ev_soc``: the battery's state of charge where the
    sessions give the battery, else the energy delivered over the energy needed."""
    sessions = run.ev.sessions
    if sessions.soc_at_arrival is not None and sessions.battery_kwh is not None:
        return ("state of charge (energy delivered / needed without battery data)",
                "state of charge")
    return "energy delivered / needed", "energy delivered / needed"


def ev_charging_profiles(run: LoopResult):
    """EV power (schedule and set-point, kW) and the charge delivered, for a few households."""
    plt = _pyplot()
    hours = _hours(run)
    share_label, share_axis = ev_charge_label(run)
    chosen = ev_households_to_show(run)
    fig, axes = plt.subplots(len(chosen), 1, figsize=(10, 2.6 * len(chosen)), sharex=True,
                             squeeze=False)
    for ax, j in zip(axes[:, 0], chosen):
        ax.step(hours, run.households["ev_p_sched_kw"][:, j], where="post", ls="--",
                label="schedule (kW)")
        ax.step(hours, run.households["ev_p_kw"][:, j], where="post", label="set-point (kW)")
        ax.set_ylabel("EV power (kW)")
        twin = ax.twinx()
        twin.plot(hours, run.households["ev_soc"][:, j], color="C2", label=share_label)
        twin.set_ylim(0, 1.05)
        twin.set_ylabel(share_axis)
        ax.set_title(f"household {run.scenario.household_ids[j]}", fontsize=9)
        handles, labels = ax.get_legend_handles_labels()
        twin_handles, twin_labels = twin.get_legend_handles_labels()
        ax.legend(handles + twin_handles, labels + twin_labels, loc="upper left", fontsize=8)
    axes[-1, 0].set_xlabel(CLOCK_HOUR_LABEL)
    fig.tight_layout()
    return fig


def tank_temperature(run: LoopResult):
    plt = _pyplot()
    hours = _hours(run)
    band = run.scenario.params.tank_band_degc
    fig, ax = plt.subplots(figsize=(10, 4))
    ax.plot(hours, run.households["hp_temp_dev_degc"], lw=0.6, alpha=0.7)
    for limit in (-band, band):
        ax.axhline(limit, color="k", ls="--", lw=0.8)
    ax.set_xlabel(CLOCK_HOUR_LABEL)
    ax.set_ylabel("tank temperature deviation (degC)")
    ax.set_title("water tanks, all households (with coordination)")
    fig.tight_layout()
    return fig


def socp_vs_power_flow(run: LoopResult):
    """Voltages and loadings of one coordinated slot: SOCP model vs power flow."""
    k = worst_coordinated_step(run)
    if k is None or k not in run.socp:
        return None
    plt = _pyplot()
    slot = run.socp[k]
    keep = non_slack(run.scenario.case)
    fig, (ax_v, ax_l) = plt.subplots(2, 1, figsize=(10, 7))
    model = "LinDist3Flow model" if run.decision == "unbalanced" else "SOCP"
    _model_vs_flow(ax_v, slot["socp_vm_pu"][keep], slot["vm_pu"][keep], model)
    ax_v.set_ylabel("voltage (pu)")
    ax_v.set_xlabel("node")
    _model_vs_flow(ax_l, slot["socp_loading_percent"], slot["loading_percent"], model)
    ax_l.set_ylabel("loading (%)")
    ax_l.set_xlabel("branch")
    for ax in (ax_v, ax_l):
        ax.legend()
    fig.suptitle(f"slot {run.time_index[k]}: {model} vs power flow (last re-check round)")
    fig.tight_layout()
    return fig


def _model_vs_flow(ax, model_values, flow_values, model: str) -> None:
    """The model's values (o) against the power flow's (x), per phase where either has phases
    (a balanced model on a three-phase grid: its one value per element against each phase)."""
    model_values, flow_values = np.asarray(model_values), np.asarray(flow_values)
    if model_values.ndim == 1 and flow_values.ndim == 1:
        ax.plot(model_values, "o", ms=4, label=model)
        ax.plot(flow_values, "x", ms=4, label="power flow")
        return
    if model_values.ndim == 1:
        ax.plot(model_values, "o", ms=4, color="0.3", mfc="none", label=model)
    for k, phase in enumerate("abc"):
        if model_values.ndim == 2:
            ax.plot(model_values[:, k], "o", ms=4, color=f"C{k}", mfc="none",
                    label=f"{model}, phase {phase}")
        ax.plot(flow_values[:, k], "x", ms=4, color=f"C{k}", label=f"power flow, phase {phase}")


def phase_voltages(runs: dict):
    """Three-phase runs of one window, step by step: the lowest voltage of each phase (non-slack
    nodes, implemented power flow) and the largest voltage unbalance factor."""
    first = next(iter(runs.values()))
    plt = _pyplot()
    keep = non_slack(first.scenario.case)
    hours = _hours(first)
    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    for n, (label, run) in enumerate(runs.items()):
        lowest = run.vm_pu[:, keep, :].min(axis=1)
        for k, phase in enumerate("abc"):
            axes[k].step(hours, lowest[:, k], where="post", color=f"C{n}", label=label)
        axes[3].step(hours, run.steps["implemented_max_vuf_percent"], where="post",
                     color=f"C{n}", label=label)
    limit = (first.limits or first.scenario.case.handle.limits)["v_min_pu"]
    for k, phase in enumerate("abc"):
        axes[k].axhline(limit, color="k", ls="--", lw=0.8)
        axes[k].set_ylabel(f"lowest voltage,\nphase {phase} (pu)")
    axes[3].set_ylabel("largest VUF (%)")
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel(CLOCK_HOUR_LABEL)
    fig.suptitle(f"{first.scenario.grid}: the three phases, implemented power flow")
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------ fleet figures


def write_fleet_figures(result, out_dir: Path) -> list[Path]:
    """The fleet's figures (``dercoord.fleet.FleetResult``): KPI distributions across feeders;
    with an MV view, the substation load curve, the MV voltage profile along the feeders and
    the map of the feeders coloured by violating steps, before and after coordination."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = {"fleet_kpi_distributions": lambda: fleet_kpi_distributions(result.kpis)}
    if result.mv is not None:
        figures["fleet_substation_load"] = lambda: fleet_substation_load(result.mv)
        figures["fleet_mv_voltage_profile"] = lambda: fleet_mv_voltage_profile(result.mv)
    if result.source.geo:
        figures["fleet_map"] = lambda: fleet_map(result.kpis, result.source.geo)
    plt = _pyplot()
    written = []
    for name, make in figures.items():
        fig = make()
        path = out_dir / f"{name}.png"
        temporary = out_dir / f".{name}.tmp.png"
        fig.savefig(temporary, dpi=110, bbox_inches="tight")
        plt.close(fig)
        temporary.replace(path)
        written.append(path)
    return written


def fleet_kpi_distributions(kpis):
    """Histograms across feeders: lowest voltage, highest loading, violating steps, before and
    after coordination."""
    plt = _pyplot()
    ok = kpis[kpis["status"] == "ok"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    panels = (("min_vm_pu", "lowest voltage in the window (pu)"),
              ("max_loading_percent", "highest branch loading (%)"),
              ("violating_steps", "steps with a violation"))
    for ax, (kpi, label) in zip(axes, panels):
        u = ok[f"{kpi}_uncontrolled"].to_numpy(float)
        c = ok[f"{kpi}_controlled"].to_numpy(float)
        bins = np.histogram_bin_edges(np.concatenate([u, c]), bins=20)
        ax.hist(u, bins=bins, alpha=0.6, label="uncontrolled", color="C3")
        ax.hist(c, bins=bins, alpha=0.6, label="coordinated", color="C0")
        ax.set_xlabel(label)
        ax.set_ylabel("feeders")
    axes[0].legend()
    fig.suptitle(f"{len(ok)} LV feeders: KPIs of the window")
    fig.tight_layout()
    return fig


def fleet_substation_load(view):
    """The substation's active power (HV side of the HV/MV transformers) and the LV feeders'
    total over the window, uncontrolled and coordinated."""
    plt = _pyplot()
    fig, (ax, ax_lv) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for run, color, label in (("uncontrolled", "C3", "uncontrolled"),
                              ("controlled", "C0", "coordinated")):
        s = view.steps[view.steps["run"] == run]
        ax.plot(s["time"], s["substation_p_kw"] / 1000.0, color=color, label=label)
        ax_lv.plot(s["time"], s["lv_p_kw"] / 1000.0, color=color, label=label)
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_ylabel("substation import (MW)")
    ax_lv.set_ylabel("LV feeders' total (MW)")
    ax.legend()
    k = view.kpis
    ax.set_title(f"substation peak {k['substation_peak_kw']['uncontrolled'] / 1000:.3f} -> "
                 f"{k['substation_peak_kw']['controlled'] / 1000:.3f} MW; LV total peak "
                 f"{k['lv_total_peak_kw']['uncontrolled'] / 1000:.3f} -> "
                 f"{k['lv_total_peak_kw']['controlled'] / 1000:.3f} MW")
    fig.autofmt_xdate()
    fig.tight_layout()
    return fig


def fleet_mv_voltage_profile(view):
    """MV bus voltages against their distance from the substation along the lines: the lowest
    over the window, uncontrolled and coordinated."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 4.5))
    km = view.distance_km
    for run, color, label, marker in (("uncontrolled", "C3", "uncontrolled", "o"),
                                      ("controlled", "C0", "coordinated", "x")):
        vm = view.vm_pu[run]
        ax.scatter(km.loc[vm.columns], vm.min(axis=0), s=14, color=color, marker=marker,
                   label=f"{label}: lowest over the window")
    ax.set_xlabel("distance from the substation along the MV lines (km)")
    ax.set_ylabel("MV voltage (pu)")
    ax.legend()
    ax.set_title("MV voltage profile along the feeders")
    fig.tight_layout()
    return fig


def fleet_map(kpis, geo: dict):
    """The feeders at their buses' mean position, coloured by violating steps, before and
    after coordination."""
    plt = _pyplot()
    ok = kpis[kpis["status"] == "ok"]
    names = [n for n in ok.index if n in geo]
    xy = np.array([geo[n] for n in names])
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    vmax = max(1.0, float(ok.loc[names, "violating_steps_uncontrolled"].max()))
    for ax, run, title in ((axes[0], "uncontrolled", "uncontrolled"),
                           (axes[1], "controlled", "coordinated")):
        values = ok.loc[names, f"violating_steps_{run}"].to_numpy(float)
        sc = ax.scatter(xy[:, 0], xy[:, 1], c=values, cmap="Reds", vmin=0, vmax=vmax, s=40,
                        edgecolors="0.3", linewidths=0.4)
        ax.set_title(f"{title}: {int((values > 0).sum())} feeders with violations")
        _format_map_axes(ax, xy)
    fig.colorbar(sc, ax=axes, label="steps with a violation")
    return fig
