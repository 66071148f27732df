"""EV charging sessions: the scenario's Monte Carlo draw or the user's own session table.

A session table has one row per charging session:

| column | unit | meaning |
|---|---|---|
| ``household`` | - | the household id (the pandapower load index) |
| ``arrival`` | timestamp | plugged in from the first step starting at or after it |
| ``departure`` | timestamp | gone from the first step starting at or after it |
| ``energy_kwh`` | kWh | grid-side energy the session needs |
| ``soc_at_arrival`` (optional) | 0..1 | the battery's state of charge on arrival |
| ``battery_kwh`` (optional) | kWh | battery capacity (with ``soc_at_arrival``: SoC from the battery) |

Any number of sessions per EV and day, overnight ones included; one household's sessions may
not overlap. A session that started before the window is plugged in from the window's first
step with its whole need; one that ends after the window stays plugged to the window's end.
Sessions wholly outside the window are ignored.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from dercoord.errors import input_error
from dercoord.scenario import EvSessions, ev_rng, ev_sessions

REQUIRED = ("household", "arrival", "departure", "energy_kwh")
OPTIONAL = ("soc_at_arrival", "battery_kwh")


def read_session_table(path) -> pd.DataFrame:
    """A session table from CSV or Parquet (by the file's suffix), checked (see module doc)."""
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        raise input_error(str(path), "no such file (EV session table)")
    if path.suffix.lower() in (".parquet", ".pq"):
        frame = pd.read_parquet(path)
    else:
        frame = pd.read_csv(path)
    return check_session_table(frame, source=str(path))


def check_session_table(frame: pd.DataFrame, source: str = "ev_sessions") -> pd.DataFrame:
    """The table with typed columns; InputError naming the row and column of a bad entry."""
    missing = [c for c in REQUIRED if c not in frame.columns]
    if missing:
        raise input_error(source, f"missing column(s) {', '.join(missing)} (needs "
                                 f"{', '.join(REQUIRED)})")
    unknown = [c for c in frame.columns if c not in REQUIRED + OPTIONAL]
    if unknown:
        raise input_error(f"{source}.{unknown[0]}", "unknown column")
    out = frame.copy()
    for column in ("arrival", "departure"):
        try:
            out[column] = pd.to_datetime(out[column])
        except (ValueError, TypeError) as exc:
            raise input_error(f"{source}.{column}", f"not a timestamp column ({exc})") from None
    for column in ("energy_kwh",) + tuple(c for c in OPTIONAL if c in out):
        values = pd.to_numeric(out[column], errors="coerce")
        bad = ~np.isfinite(values.to_numpy(float)) | (values.to_numpy(float) < 0)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise input_error(f"{source}[{row}].{column}",
                             f"must be a finite number >= 0, got {frame[column].iloc[row]!r}")
        out[column] = values.astype(float)
    if "soc_at_arrival" in out and (out["soc_at_arrival"] > 1).any():
        row = int(np.flatnonzero(out["soc_at_arrival"].to_numpy() > 1)[0])
        raise input_error(f"{source}[{row}].soc_at_arrival", "must be within [0, 1]")
    late = out["departure"] <= out["arrival"]
    if late.any():
        row = int(np.flatnonzero(late.to_numpy())[0])
        raise input_error(f"{source}[{row}].departure",
                         f"{out['departure'].iloc[row]} is not after the arrival "
                         f"{out['arrival'].iloc[row]}")
    _refuse_overlaps(out, source)
    return out


def _refuse_overlaps(frame: pd.DataFrame, source: str) -> None:
    ordered = frame.sort_values(["household", "arrival"])
    same = ordered["household"].to_numpy()[1:] == ordered["household"].to_numpy()[:-1]
    overlap = same & (ordered["arrival"].to_numpy()[1:] < ordered["departure"].to_numpy()[:-1])
    if overlap.any():
        row = int(ordered.index[1:][overlap][0])
        raise input_error(f"{source}[{row}].arrival",
                         f"household {frame['household'].loc[row]}'s session overlaps its "
                         "previous one (one EV charges one session at a time)")


def sessions_from_table(table: pd.DataFrame, household_ids, window_start: pd.Timestamp,
                        n_steps: int, step_h: float, s_kva, efficiency: float) -> EvSessions:
    """The window's sessions as rows x households (a household's k-th session in row k)."""
    ids = [int(i) for i in household_ids]
    position = {hid: j for j, hid in enumerate(ids)}
    unknown = sorted(set(int(h) for h in table["household"]) - set(ids))
    if unknown:
        raise input_error("ev_sessions.household", f"unknown household id {unknown[0]} (ids are "
                                                  "the grid's load indices)")
    step = pd.Timedelta(hours=step_h)

    def steps_of(stamps: pd.Series) -> np.ndarray:
        offset = (stamps - window_start) / step
        return np.clip(np.ceil(offset.to_numpy(float) - 1e-9), 0, n_steps).astype(np.int64)

    arrival, departure = steps_of(table["arrival"]), steps_of(table["departure"])
    inside = departure > arrival
    rows_of = {}
    for k in np.flatnonzero(inside):
        rows_of.setdefault(position[int(table["household"].iloc[k])], []).append(k)
    n_rows = max([len(v) for v in rows_of.values()], default=1)
    shape = (n_rows, len(ids))
    out = {"arrival": np.full(shape, n_steps, np.int64), "departure": np.full(shape, n_steps, np.int64),
           "need": np.zeros(shape), "exists": np.zeros(shape, bool),
           "soc": np.zeros(shape), "battery": np.zeros(shape)}
    for j, rows in rows_of.items():
        rows.sort(key=lambda k: arrival[k])
        for r, k in enumerate(rows):
            out["arrival"][r, j], out["departure"][r, j] = arrival[k], departure[k]
            out["need"][r, j], out["exists"][r, j] = table["energy_kwh"].iloc[k], True
            if "soc_at_arrival" in table and "battery_kwh" in table:
                out["soc"][r, j] = table["soc_at_arrival"].iloc[k]
                out["battery"][r, j] = table["battery_kwh"].iloc[k]
    with_battery = "soc_at_arrival" in table and "battery_kwh" in table
    return EvSessions(out["arrival"], out["departure"], np.zeros(n_rows, np.int64), out["need"],
                      s_kva, efficiency, out["exists"],
                      out["soc"] if with_battery else None, out["battery"] if with_battery else None)


def window_sessions(scenario, start_step: int, n_steps: int) -> EvSessions:
    """The EV sessions of ``n_steps`` from profile step ``start_step``: the scenario's session
    table where it has one, else the Monte Carlo of today's case study."""
    params = scenario.params
    if scenario.ev_session_table is None:
        start_hour = (start_step * params.step_h) % 24.0
        drawn = ev_sessions(params, scenario.n_households, n_steps, start_hour, ev_rng(scenario))
        has_ev = scenario.ratings["ev_s_kva"] > 0  # households without an EV have no session
        drawn.exists = drawn.exists & has_ev[None, :]
        drawn.need_kwh = np.where(drawn.exists, drawn.need_kwh, 0.0)
        return drawn
    return sessions_from_table(scenario.ev_session_table, scenario.household_ids,
                               scenario.time_index[start_step], n_steps, params.step_h,
                               scenario.ratings["ev_s_kva"], params.ev_efficiency)
