"""Writes this example's data: pandapower's Kerber Dorfnetz (57 households behind a 400 kVA
transformer) as a pandapower JSON file, three winter days of household load profiles, a device
table and an EV session table. The profiles are SimBench's standard household shapes (H0-A ...
H0-L, per unit of 1 MWh/year), each household drawn one and scaled to its yearly consumption.

Run from anywhere: python examples/kerber_dorfnetz/make_data.py (rewrites the four files).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pandapower as pp
import pandapower.networks as pn

from dercoord.importers.simbench import load_simbench

HERE = Path(__file__).resolve().parent
START, DAYS = pd.Timestamp("2016-01-19"), 3
ANNUAL_KWH = (2500.0, 5000.0)  # yearly household consumption, drawn uniformly


def main() -> None:
    rng = np.random.default_rng(2016)
    net = pn.create_kerber_dorfnetz()
    pp.to_json(net, str(HERE / "grid.json"))
    loads = list(net.load.index)
    shapes = load_simbench("1-LV-rural2--2-sw").profiles["load"]
    names = sorted(c for c in shapes.columns if c.startswith("H0") and c.endswith("_pload"))
    first = (START.dayofyear - 1) * 96
    rows = slice(first, first + DAYS * 96)
    time = pd.date_range(START, periods=DAYS * 96, freq="15min")
    profile = pd.DataFrame({"time": time})
    for load in loads:
        shape = shapes[names[rng.integers(len(names))]].to_numpy(float)
        annual_kwh = rng.uniform(*ANNUAL_KWH)
        # Scaled so that the shape's year (15-minute steps) is the household's consumption.
        kw_per_unit = annual_kwh / (shape.sum() * 0.25)
        profile[str(load)] = np.round(shape[rows] * kw_per_unit, 4)
    profile.to_csv(HERE / "loads.csv", index=False)

    devices = pd.DataFrame({"household": loads})
    devices["pv_kwp"] = np.where(rng.random(len(loads)) < 0.6, rng.choice([4.0, 6.0, 8.0], len(loads)), 0.0)
    devices["pv_kva"] = devices["pv_kwp"]
    devices["ev_kw"] = rng.choice([3.68, 7.4, 11.0], len(loads), p=[0.5, 0.3, 0.2])
    devices["hp_kw"] = np.where(rng.random(len(loads)) < 0.8, rng.choice([2.5, 3.5], len(loads)), 0.0)
    devices["tank_l"] = np.where(devices["hp_kw"] > 0, 1000.0, 0.0)
    devices.to_csv(HERE / "devices.csv", index=False)

    sessions = []
    for load in loads:
        for day in range(DAYS):
            evening = START + pd.Timedelta(days=day, hours=float(rng.normal(18.5, 1.2)))
            morning = START + pd.Timedelta(days=day + 1, hours=float(rng.normal(7.0, 0.5)))
            sessions.append((load, evening, morning, round(float(rng.uniform(6.0, 14.0)), 2)))
            if load % 5 == 0 and day < DAYS - 1:  # a second, daytime session
                noon = START + pd.Timedelta(days=day + 1, hours=11.0)
                sessions.append((load, noon, noon + pd.Timedelta(hours=3), 4.0))
    table = pd.DataFrame(sessions, columns=["household", "arrival", "departure", "energy_kwh"])
    table["arrival"] = table["arrival"].dt.round("min")
    table["departure"] = table["departure"].dt.round("min")
    table.to_csv(HERE / "ev_sessions.csv", index=False)


if __name__ == "__main__":
    main()
