"""The year scan in three phases: the same devices in the balanced and the unbalanced power
flow, and what the balanced one does not see.

The 100 % scenario (PV, EV and heat pump at every household) on a SimBench grid; base loads,
EV chargers (3.68 kVA) and PV inverters single-phase on their household's phase, heat pumps
three-phase; phases dealt round robin and at random (seeds 0..N-1). For each assignment: the
year uncontrolled in one batched unbalanced power flow (``year_scan(phased_case=...)``) next
to the balanced scan of the same devices. Prints a table (markdown) and writes a figure.

Usage: python bench/three_phase_scan.py [--grid 1-LV-rural2--2-sw] [--seeds 3]
       [--figure docs/figures/three_phase_scan.png]
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np
import pandas as pd

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import dercoord  # noqa: E402
from dercoord.scan import year_scan  # noqa: E402
from dercoord.scenario import DEFAULT_GRID, build_scenario  # noqa: E402
from machine import describe_machine  # noqa: E402


def summary(scan, label: str) -> dict:
    s = scan.steps
    out = {
        "power flow": label,
        "violating steps": int((s["n_violations"] > 0).sum()),
        "under-voltage steps": None,
        "worst voltage (pu)": float(s["min_vm_pu"].min()),
        "highest voltage (pu)": float(s["max_vm_pu"].max()),
        "highest loading (%)": float(s["max_loading_percent"].max()),
        "violating days": int((scan.days["violating_steps"] > 0).sum()),
        "power flow (s)": scan.seconds_power_flow,
    }
    out["max VUF (%)"] = float(s["max_vuf_percent"].max()) if "max_vuf_percent" in s else None
    return out


def markdown(table: pd.DataFrame) -> str:
    def cell(v) -> str:
        if v is None or (isinstance(v, float) and np.isnan(v)):
            return "-"
        return f"{v:.4f}" if isinstance(v, float) else str(v)
    head = "| " + " | ".join([table.index.name] + list(table.columns)) + " |"
    rule = "|" + "---|" * (len(table.columns) + 1)
    body = ["| " + " | ".join([str(i)] + [cell(v) for v in r]) + " |"
            for i, r in zip(table.index, table.itertuples(index=False))]
    return "\n".join([head, rule] + body)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid", default=DEFAULT_GRID)
    ap.add_argument("--seeds", type=int, default=3, help="random assignments besides round robin")
    ap.add_argument("--figure", default=os.path.join(HERE, "..", "docs", "figures",
                                                     "three_phase_scan.png"))
    args = ap.parse_args()
    print(describe_machine())
    scenario = build_scenario(args.grid)
    limits = scenario.case.handle.limits
    balanced, _ = year_scan(scenario)
    rows = [summary(balanced, "balanced")]
    under = {"balanced": (balanced.steps["min_vm_pu"] < limits["v_min_pu"])}
    daily = {"balanced": balanced.steps["min_vm_pu"].groupby(
        balanced.steps.index.normalize()).min()}
    assignments = [("round robin", dict(method="round_robin"))] + [
        (f"random, seed {k}", dict(method="random", seed=k)) for k in range(args.seeds)]
    for label, how in assignments:
        phased = dercoord.assign_phases(scenario.case.data, **how)
        scan, _ = year_scan(scenario, phased_case=phased)
        rows.append(summary(scan, f"unbalanced, {label}"))
        under[label] = scan.steps["min_vm_pu"] < limits["v_min_pu"]
        daily[label] = scan.steps["min_vm_pu"].groupby(scan.steps.index.normalize()).min()
    for r, key in zip(rows, ["balanced"] + [a for a, _ in assignments]):
        r["under-voltage steps"] = int(under[key].sum())
    table = pd.DataFrame(rows).set_index("power flow")
    print(f"\n{args.grid}: {scenario.n_households} households, {scenario.n_steps} steps, "
          f"limits {limits['v_min_pu']}..{limits['v_max_pu']} pu, "
          f"{limits['loading_max_percent']} %\n")
    print(markdown(table))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4))
    for label, series in daily.items():
        ax.plot(series.index, series.values, lw=1.2 if label == "balanced" else 0.8,
                color="k" if label == "balanced" else None, label=label)
    ax.axhline(limits["v_min_pu"], color="r", ls="--", lw=0.8, label="v_min")
    ax.set_ylabel("lowest voltage of the day (pu, worst phase)")
    ax.set_title(f"{args.grid}, 100 % scenario, uncontrolled: balanced vs unbalanced power flow")
    ax.legend(fontsize=8, ncol=3)
    fig.tight_layout()
    os.makedirs(os.path.dirname(args.figure), exist_ok=True)
    fig.savefig(args.figure, dpi=120, bbox_inches="tight")
    print(f"\nfigure: {args.figure}")


if __name__ == "__main__":
    main()
