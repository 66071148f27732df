"""Device states and schedules between steps (model.md section 5), vectorised over households.

- EV (:class:`EvFleet`): the schedule is full power (charger rating) while plugged in and not
  full, the last step only what is left. A curtailment leaves energy undelivered; since the
  schedule is always computed from the energy still to deliver, it is added to the following
  steps (charging is extended), never above the rating. SoC = grid energy delivered / needed.
- Heat pump + tank (:class:`TankFleet`): the tank's deviation from its reference temperature
  follows the heat not delivered against the heat pump's own profile ``p_profile``:
  ``dT(t+1) = dT(t) + COP (p_hp - p_profile) dt / (rho c V)``. The schedule catches up within
  the capacity ``[0, p_max]`` as fast as possible: ``p_sched = clip(p_profile - dT rho c V /
  (COP dt), 0, p_max)`` (more after a curtailment, less after upward regulation).
- PV: curtailment is lost, nothing to carry (:func:`pv_curtailed_kwh`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dercoord.scenario import EvSessions, tank_heat_capacity_kwh_per_degc

#: Energy below this is "delivered" (kWh): the solver's tolerance, not a missing charge.
ENERGY_TOL_KWH = 1e-6


@dataclass
class EvFleet:
    """EV sessions of a window and the grid energy delivered in each (rows x households)."""

    sessions: EvSessions
    step_h: float
    delivered_kwh: np.ndarray = field(default=None)

    def __post_init__(self):
        if self.delivered_kwh is None:
            self.delivered_kwh = np.zeros_like(self.sessions.need_kwh, dtype=float)
        self._households = np.arange(self.sessions.need_kwh.shape[1])
        self._rows_cache: tuple = (None, None)
        self._step_cache: tuple = (None, None)

    def rows_at(self, k: int) -> np.ndarray:
        """(H,) each household's session row at step ``k``: the first one not yet departed
        (the one plugged in, or the next to come; the last row once all have left)."""
        if self._rows_cache[0] != k:
            # Rows are in time order per household: count the sessions gone by step k, near the
            # previous answer (a window walks forward, so this is O(H) per step, not O(rows H)).
            departure = self.sessions.departure_step
            rows = self._rows_cache[1] if self._rows_cache[0] is not None and \
                self._rows_cache[0] < k else np.zeros(departure.shape[1], dtype=np.int64)
            last = departure.shape[0] - 1
            while True:
                gone = (rows < last) & (departure[rows, self._households] <= k)
                if not gone.any():
                    break
                rows = rows + gone
            self._rows_cache = (k, rows)
        return self._rows_cache[1]

    def _at(self, values: np.ndarray, k: int) -> np.ndarray:
        return values[self.rows_at(k), self._households]

    def _sessions_at(self, k: int) -> dict:
        """The sessions' own fields at step ``k`` (which never change), gathered once per step:
        a step asks for them several times (plan, schedule, state of charge)."""
        if self._step_cache[0] != k:
            s = self.sessions
            need = self._at(s.need_kwh, k)
            departure = self._at(s.departure_step, k)
            at = {"need_kwh": need, "departure_step": departure,
                  "plugged_in": (self._at(s.exists, k) & (self._at(s.arrival_step, k) <= k)
                                 & (k < departure))}
            if s.soc_at_arrival is not None and s.battery_kwh is not None:
                at["battery_kwh"] = self._at(s.battery_kwh, k)
                at["soc_at_arrival"] = self._at(s.soc_at_arrival, k)
            self._step_cache = (k, at)
        return self._step_cache[1]

    def plugged_in(self, k: int) -> np.ndarray:
        return self._sessions_at(k)["plugged_in"]

    def departure_step_at(self, k: int) -> np.ndarray:
        """(H,) departure of the session plugged in at step ``k`` (0 where none is)."""
        at = self._sessions_at(k)
        return np.where(at["plugged_in"], at["departure_step"], 0)

    def remaining_kwh(self, k: int) -> np.ndarray:
        return np.maximum(0.0, self._sessions_at(k)["need_kwh"] - self._at(self.delivered_kwh, k))

    def soc(self, k: int) -> np.ndarray:
        """State of charge in the session of step ``k``: from the battery where the session
        gives one (``soc_at_arrival``, ``battery_kwh``), else the share of its need delivered
        (1 when nothing is needed)."""
        at = self._sessions_at(k)
        need, delivered = at["need_kwh"], self._at(self.delivered_kwh, k)
        safe_need = np.where(need > 0, need, 1.0)
        share = np.where(need > 0, np.minimum(1.0, delivered / safe_need), 1.0)
        if "battery_kwh" not in at:
            return share
        battery = at["battery_kwh"]
        from_battery = at["soc_at_arrival"] + self.sessions.efficiency * delivered / np.where(
            battery > 0, battery, 1.0)
        return np.where(battery > 0, np.clip(from_battery, 0.0, 1.0), share)

    def schedule_kw(self, k: int) -> np.ndarray:
        """Charging power wanted in step ``k``: the rest of the need, at most the rating."""
        remaining = self.remaining_kwh(k)
        remaining = np.where(remaining > ENERGY_TOL_KWH, remaining, 0.0)
        wanted_kw = np.minimum(self.sessions.s_kva, remaining / self.step_h)
        return np.where(self.plugged_in(k), wanted_kw, 0.0)

    def apply(self, k: int, p_ev_kw: np.ndarray) -> None:
        """Book the grid energy of step ``k`` (``p_ev_kw`` as implemented)."""
        rows = self.rows_at(k)
        self.delivered_kwh[rows, self._households] += np.asarray(p_ev_kw, dtype=float) * self.step_h

    def battery_kwh(self) -> np.ndarray:
        """Energy stored in the batteries per session (grid energy x efficiency)."""
        return self.delivered_kwh * self.sessions.efficiency

    def full_at_departure(self) -> np.ndarray:
        """(sessions,) whether each session delivered its need (within ENERGY_TOL_KWH)."""
        full = self.delivered_kwh >= self.sessions.need_kwh - ENERGY_TOL_KWH
        return full[self.sessions.exists]

    def delivered_share(self) -> np.ndarray:
        """(sessions,) energy delivered / needed (1 where nothing was needed)."""
        need = self.sessions.need_kwh[self.sessions.exists]
        delivered = self.delivered_kwh[self.sessions.exists]
        return np.where(need > 0, delivered / np.where(need > 0, need, 1.0), 1.0)


@dataclass
class TankFleet:
    """Heat pumps with hot-water tanks (arrays over households)."""

    p_max_kw: np.ndarray
    volume_l: np.ndarray
    cop: np.ndarray | float
    step_h: float
    temp_dev_degc: np.ndarray = field(default=None)

    def __post_init__(self):
        self.p_max_kw = np.asarray(self.p_max_kw, dtype=float)
        self.volume_l = np.asarray(self.volume_l, dtype=float)
        if self.temp_dev_degc is None:
            self.temp_dev_degc = np.zeros_like(self.p_max_kw)

    @property
    def heat_capacity_kwh_per_degc(self) -> np.ndarray:
        return tank_heat_capacity_kwh_per_degc(self.volume_l)

    def schedule_kw(self, p_profile_kw: np.ndarray, cop=None) -> np.ndarray:
        """The profile plus the electrical power that cancels the deviation in one step,
        within [0, p_max]."""
        cop = self.cop if cop is None else cop
        catch_up_kw = -self.temp_dev_degc * self.heat_capacity_kwh_per_degc / (cop * self.step_h)
        return np.clip(np.asarray(p_profile_kw) + catch_up_kw, 0.0, self.p_max_kw)

    def apply(self, p_hp_kw: np.ndarray, p_profile_kw: np.ndarray, cop=None) -> None:
        """dT += COP (p_hp - p_profile) dt / (rho c V)."""
        cop = self.cop if cop is None else cop
        heat_surplus_kwh = cop * (np.asarray(p_hp_kw) - np.asarray(p_profile_kw)) * self.step_h
        self.temp_dev_degc = self.temp_dev_degc + heat_surplus_kwh / self.heat_capacity_kwh_per_degc


def pv_curtailed_kwh(p_pv_fore_kw: np.ndarray, p_pv_kw: np.ndarray, step_h: float) -> np.ndarray:
    """PV energy lost in a step (not carried over)."""
    return np.maximum(0.0, np.asarray(p_pv_fore_kw) - np.asarray(p_pv_kw)) * step_h
