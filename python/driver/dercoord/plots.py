"""The paper's figures (model.md section 7) as PNG files, from the runs with and without control.

network_map, household_profiles, voltage_cdf, loading_cdf, slot_before_after,
ev_charging_profiles, tank_temperature, socp_vs_power_flow (all in ``figures/``).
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
    if "geo" not in net.bus:
        return None
    xy = []
    for node_id in run.scenario.case.handle.node_ids:
        geo = net.bus.at[int(node_id), "geo"]
        if not isinstance(geo, str):
            return None
        xy.append(json.loads(geo)["coordinates"][:2])
    return np.asarray(xy, dtype=float)


def network_map(uncontrolled: LoopResult, controlled: LoopResult):
    """Lines of the grid, nodes coloured by their lowest voltage over the window."""
    xy = _node_xy(uncontrolled)
    if xy is None:
        return None
    plt = _pyplot()
    data = uncontrolled.scenario.case.data
    position = {int(i): k for k, i in enumerate(uncontrolled.scenario.case.handle.node_ids)}
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5))
    for ax, run, title in ((axes[0], uncontrolled, "without coordination"),
                           (axes[1], controlled, "with coordination")):
        for line in data.get("lines", []):
            a, b = position[line["from_node"]], position[line["to_node"]]
            ax.plot(xy[[a, b], 0], xy[[a, b], 1], color="0.6", lw=0.8, zorder=1)
        dots = ax.scatter(xy[:, 0], xy[:, 1], c=run.vm_pu.min(axis=0), cmap="RdYlGn",
                          vmin=0.85, vmax=1.0, s=18, zorder=2)
        slack = position[data["slack"]["node"]]
        ax.scatter(*xy[slack], marker="s", s=60, color="k", zorder=3, label="MV/LV substation")
        ax.set_title(f"lowest voltage over the day, {title}")
        ax.set_aspect("equal", adjustable="datalim")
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
    ax.set_xlabel("node voltage (pu), all nodes and steps (power flow)")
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
    ax.set_xlabel("branch loading (%), all branches and steps (power flow)")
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


def slot_before_after(run: LoopResult):
    """One slot: voltages, EV / HP power and EV reactive power, schedules vs set-points."""
    k = worst_coordinated_step(run)
    if k is None:
        return None
    plt = _pyplot()
    keep = non_slack(run.scenario.case)
    hh = run.households
    fig, axes = plt.subplots(3, 1, figsize=(10, 9))
    axes[0].plot(run.vm_pu_schedule[k, keep], "o-", ms=3, label="before (schedules)")
    axes[0].plot(run.vm_pu[k, keep], "o-", ms=3, label="after (set-points)")
    axes[0].axhline(run.scenario.case.handle.limits["v_min_pu"], color="k", ls="--", lw=0.8)
    axes[0].set_ylabel("voltage (pu)")
    axes[0].set_xlabel("node")
    x = np.arange(run.scenario.n_households)
    width = 0.2
    for offset, name, label in ((-1.5, "ev_p_sched_kw", "EV before"), (-0.5, "ev_p_kw", "EV after"),
                                (0.5, "hp_p_sched_kw", "HP before"), (1.5, "hp_p_kw", "HP after")):
        axes[1].bar(x + offset * width, hh[name][k], width, label=label)
    axes[1].set_ylabel("power (kW)")
    axes[2].bar(x, hh["ev_q_kvar"][k], color="C4")
    axes[2].set_ylabel("EV reactive power (kvar)")
    axes[2].set_xlabel("household (case order)")
    for ax in axes[:2]:
        ax.legend(fontsize=8)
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


def ev_charging_profiles(run: LoopResult):
    plt = _pyplot()
    hours = _hours(run)
    chosen = ev_households_to_show(run)
    fig, axes = plt.subplots(len(chosen), 1, figsize=(10, 2.6 * len(chosen)), sharex=True,
                             squeeze=False)
    for ax, j in zip(axes[:, 0], chosen):
        ax.step(hours, run.households["ev_p_sched_kw"][:, j], where="post", ls="--",
                label="schedule")
        ax.step(hours, run.households["ev_p_kw"][:, j], where="post", label="set-point")
        ax.set_ylabel("kW")
        twin = ax.twinx()
        twin.plot(hours, run.households["ev_soc"][:, j], color="C2", label="SoC")
        twin.set_ylim(0, 1.05)
        twin.set_ylabel("SoC")
        ax.set_title(f"household {run.scenario.household_ids[j]}", fontsize=9)
        ax.legend(loc="upper left", fontsize=8)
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
    ax_v.plot(slot["socp_vm_pu"][keep], "o", ms=4, label="SOCP")
    ax_v.plot(slot["vm_pu"][keep], "x", ms=4, label="power flow")
    ax_v.set_ylabel("voltage (pu)")
    ax_v.set_xlabel("node")
    ax_l.plot(slot["socp_loading_percent"], "o", ms=4, label="SOCP")
    ax_l.plot(slot["loading_percent"], "x", ms=4, label="power flow")
    ax_l.set_ylabel("loading (%)")
    ax_l.set_xlabel("branch")
    for ax in (ax_v, ax_l):
        ax.legend()
    fig.suptitle(f"slot {run.time_index[k]}: SOCP vs power flow (last re-check round)")
    fig.tight_layout()
    return fig
