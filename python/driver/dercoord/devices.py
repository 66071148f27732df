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
    """EV sessions of a window and the grid energy delivered in each (days x households)."""

    sessions: EvSessions
    step_h: float
    delivered_kwh: np.ndarray = field(default=None)

    def __post_init__(self):
        if self.delivered_kwh is None:
            self.delivered_kwh = np.zeros_like(self.sessions.need_kwh, dtype=float)

    def day_of_step(self, k: int) -> int:
        """The session (day-window) step ``k`` of the window belongs to."""
        return int(np.searchsorted(self.sessions.day_start_step, k, side="right") - 1)

    def plugged_in(self, k: int) -> np.ndarray:
        d = self.day_of_step(k)
        return (self.sessions.arrival_step[d] <= k) & (k < self.sessions.departure_step[d])

    def remaining_kwh(self, k: int) -> np.ndarray:
        d = self.day_of_step(k)
        return np.maximum(0.0, self.sessions.need_kwh[d] - self.delivered_kwh[d])

    def soc(self, k: int) -> np.ndarray:
        """Energy delivered / needed in the session of step ``k`` (1 when nothing is needed)."""
        d = self.day_of_step(k)
        need = self.sessions.need_kwh[d]
        safe_need = np.where(need > 0, need, 1.0)
        return np.where(need > 0, np.minimum(1.0, self.delivered_kwh[d] / safe_need), 1.0)

    def schedule_kw(self, k: int) -> np.ndarray:
        """Charging power wanted in step ``k``: the rest of the need, at most the rating."""
        remaining = self.remaining_kwh(k)
        remaining = np.where(remaining > ENERGY_TOL_KWH, remaining, 0.0)
        wanted_kw = np.minimum(self.sessions.s_kva, remaining / self.step_h)
        return np.where(self.plugged_in(k), wanted_kw, 0.0)

    def apply(self, k: int, p_ev_kw: np.ndarray) -> None:
        """Book the grid energy of step ``k`` (``p_ev_kw`` as implemented)."""
        d = self.day_of_step(k)
        self.delivered_kwh[d] += np.asarray(p_ev_kw, dtype=float) * self.step_h

    def battery_kwh(self) -> np.ndarray:
        """Energy stored in the batteries per session (grid energy x efficiency)."""
        return self.delivered_kwh * self.sessions.efficiency

    def full_at_departure(self) -> np.ndarray:
        """(days x H) whether each session delivered its need (within ENERGY_TOL_KWH)."""
        return self.delivered_kwh >= self.sessions.need_kwh - ENERGY_TOL_KWH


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
