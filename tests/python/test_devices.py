"""Device models between steps (model.md section 5), against hand-computed numbers.

EV: 3.68 kW charger, 15-minute steps: a full step delivers 3.68 x 0.25 = 0.92 kWh (grid side),
so 7.5 kWh take 8 full steps (7.36 kWh) and 0.14 kWh (0.56 kW) in the ninth.
Tank: 1000 L, rho c V = 4.186 x 1000 / 3600 = 1.162778 kWh/K; COP 3.
"""
from __future__ import annotations

import numpy as np
import pytest

from dercoord.cost_terms import cost_ev, cost_hp
from dercoord.devices import EvFleet, TankFleet, pv_curtailed_kwh
from dercoord.scenario import (EvSessions, ScenarioParameters, ev_sessions, tank_volume_l,
                               tank_heat_capacity_kwh_per_degc, uncontrolled_ev_kw)

STEP_H = 0.25
TANK_KWH_PER_DEGC = 4.186 * 1000.0 / 3600.0


def one_ev(need_kwh: float = 7.5, arrival: int = 0, departure: int = 20) -> EvFleet:
    sessions = EvSessions(np.array([[arrival]]), np.array([[departure]]), np.array([0]),
                          np.array([[need_kwh]]), s_kva=3.68, efficiency=0.9)
    return EvFleet(sessions, STEP_H)


def test_ev_curtailed_then_extended():
    ev = one_ev()
    implemented = []
    for k in range(12):
        schedule = ev.schedule_kw(k)[0]
        p_kw = 1.68 if k == 2 else schedule  # step 2 curtailed by 2.0 kW = 0.5 kWh
        implemented.append((schedule, p_kw))
        ev.apply(k, np.array([p_kw]))
        if k == 2:
            assert ev.soc(k)[0] == pytest.approx((0.92 + 0.92 + 0.42) / 7.5)
    schedules = [s for s, _ in implemented]
    assert schedules[:8] == pytest.approx([3.68] * 8)
    # Uncontrolled the 9th step would be 0.56 kW; the 0.5 kWh not delivered is added to it:
    # (0.14 + 0.5) kWh / 0.25 h = 2.56 kW, within the 3.68 kW rating; nothing after.
    assert schedules[8] == pytest.approx(2.56)
    assert schedules[9:] == pytest.approx([0.0, 0.0, 0.0])
    assert ev.full_at_departure().all()
    assert ev.battery_kwh()[0, 0] == pytest.approx(7.5 * 0.9)


def test_ev_extension_is_spread_within_the_rating():
    ev = one_ev()
    for k in range(4):  # four steps fully curtailed: 3.68 kWh to catch up
        ev.schedule_kw(k)
        ev.apply(k, np.array([0.0]))
    schedules = []
    for k in range(4, 20):
        schedules.append(ev.schedule_kw(k)[0])
        ev.apply(k, np.array([schedules[-1]]))
    assert max(schedules) == pytest.approx(3.68)
    assert schedules[:8] == pytest.approx([3.68] * 8)
    assert schedules[8] == pytest.approx(2.56 - 2.0)  # 0.14 kWh left = 0.56 kW
    assert ev.full_at_departure().all()


def test_ev_absent_outside_its_session():
    ev = one_ev(arrival=5, departure=10)
    assert ev.schedule_kw(4)[0] == 0.0
    assert ev.schedule_kw(5)[0] == pytest.approx(3.68)
    assert ev.schedule_kw(10)[0] == 0.0


def one_tank(p_max_kw: float = 3.0) -> TankFleet:
    return TankFleet(np.array([p_max_kw]), np.array([1000.0]), 3.0, STEP_H)


def test_tank_volume_and_heat_capacity():
    params = ScenarioParameters()
    assert tank_volume_l(np.array([4.0, 5.0, 8.5]), params) == pytest.approx([1000, 1000, 1700])
    assert tank_heat_capacity_kwh_per_degc(1000.0) == pytest.approx(1.1627778)


def test_tank_cooled_by_curtailment_then_restored():
    tank = one_tank()
    profile_kw = np.array([2.0])
    # Curtailed to 0 for two steps: 2 x 3 x 2 x 0.25 = 3 kWh_th missing. The second step's
    # schedule already wants to catch up (2 kW + 1 kW extra, at the capacity).
    for expected_schedule_kw in (2.0, 3.0):
        assert tank.schedule_kw(profile_kw)[0] == pytest.approx(expected_schedule_kw)
        tank.apply(np.array([0.0]), profile_kw)
    assert tank.temp_dev_degc[0] == pytest.approx(-3.0 / TANK_KWH_PER_DEGC)  # -2.580 K
    # Catch-up: 1 kWh_el extra would be 4 kW in one step, the capacity allows 1 kW more:
    # four steps at 3 kW, each +0.75 kWh_th = +0.645 K.
    for step in range(4):
        assert tank.schedule_kw(profile_kw)[0] == pytest.approx(3.0)
        tank.apply(tank.schedule_kw(profile_kw), profile_kw)
        assert tank.temp_dev_degc[0] == pytest.approx(-(3.0 - 0.75 * (step + 1))
                                                      / TANK_KWH_PER_DEGC)
    assert tank.temp_dev_degc[0] == pytest.approx(0.0, abs=1e-12)
    assert tank.schedule_kw(profile_kw)[0] == pytest.approx(2.0)


def test_tank_after_upward_regulation_consumes_less():
    tank = one_tank()
    profile_kw = np.array([1.0])
    tank.apply(np.array([3.0]), profile_kw)  # +1.5 kWh_th
    assert tank.temp_dev_degc[0] == pytest.approx(1.5 / TANK_KWH_PER_DEGC)
    assert tank.schedule_kw(profile_kw)[0] == pytest.approx(0.0)  # 1 - 2 kW, clipped at 0
    tank.apply(np.array([0.0]), profile_kw)  # -0.75 kWh_th
    assert tank.schedule_kw(profile_kw)[0] == pytest.approx(0.0)   # 1 - 1 kW
    tank.apply(np.array([0.0]), profile_kw)
    assert tank.temp_dev_degc[0] == pytest.approx(0.0, abs=1e-12)


def test_pv_curtailment_is_not_carried_over():
    assert pv_curtailed_kwh(np.array([4.0, 1.0]), np.array([3.0, 1.0]), STEP_H) == \
        pytest.approx([0.25, 0.0])


@pytest.mark.parametrize("soc, t, expected", [(0.25, 1, 11.25), (0.5, 95, 360.0),
                                              (0.0, 96, 1440.0), (1.0, 50, 0.0)])
def test_ev_cost_points(soc, t, expected):
    assert cost_ev(soc, t) == pytest.approx(expected)  # 1440 (1 - SoC) / (96 - t + 1)


@pytest.mark.parametrize("temp_dev_degc, expected", [(-2.5, (10.0, 75.0)), (2.5, (75.0, 10.0)),
                                                     (0.0, (10.0, 10.0)), (5.0, (150.0, 10.0)),
                                                     (-7.5, (10.0, 150.0))])
def test_hp_cost_points(temp_dev_degc, expected):
    assert cost_hp(temp_dev_degc) == pytest.approx(expected)  # max(10, +-150 dT / 5)


def test_energy_closes_over_a_day():
    """Random curtailments before midnight, free catch-up after: every EV gets its need, every
    tank returns to its reference, and the books balance at every step."""
    rng = np.random.default_rng(3)
    params = ScenarioParameters()
    n = 20
    sessions = ev_sessions(params, n, 96, 8.0, rng)
    ev = EvFleet(sessions, STEP_H)
    tanks = TankFleet(np.full(n, 3.0), np.full(n, 1200.0), 3.0, STEP_H)
    profile_kw = rng.uniform(0.5, 2.0, size=(96, n))
    ev_kwh = hp_kwh = 0.0
    for k in range(96):
        factor = rng.uniform(0.0, 1.0, n) if k < 64 else np.ones(n)
        p_ev = ev.schedule_kw(k) * factor
        p_hp = tanks.schedule_kw(profile_kw[k]) * (factor if k < 40 else 1.0)
        ev.apply(k, p_ev)
        tanks.apply(p_hp, profile_kw[k])
        ev_kwh += p_ev.sum() * STEP_H
        hp_kwh += p_hp.sum() * STEP_H
    assert ev.full_at_departure().all()
    assert ev_kwh == pytest.approx(ev.delivered_kwh.sum())
    assert ev.delivered_kwh.sum() == pytest.approx(sessions.need_kwh.sum(), abs=1e-5)
    heat_missing_kwh = 3.0 * (profile_kw.sum() * STEP_H - hp_kwh)
    assert heat_missing_kwh == pytest.approx(-(tanks.temp_dev_degc
                                               * tanks.heat_capacity_kwh_per_degc).sum())
    assert np.abs(tanks.temp_dev_degc).max() < 1e-9


def test_ev_sessions_fit_before_departure_and_match_uncontrolled_energy():
    params = ScenarioParameters()
    sessions = ev_sessions(params, 500, 2 * 96 + 6, 8.0, np.random.default_rng(1))
    charge_steps = int(np.ceil(7.5 / 3.68 / STEP_H))
    assert (sessions.arrival_step[:2] >= sessions.day_start_step[:2, None]).all()
    assert (sessions.arrival_step[:2] + charge_steps <= sessions.departure_step[:2]).all()
    p_kw = uncontrolled_ev_kw(sessions, 2 * 96 + 6, STEP_H)
    assert p_kw.max() == pytest.approx(3.68)
    assert p_kw.sum() * STEP_H == pytest.approx(sessions.need_kwh.sum())
    assert sessions.need_kwh[2] == pytest.approx(0.9 * 3.68 * 6 * STEP_H)  # short last day
    clock_h = (8.0 + (sessions.arrival_step[0] - 0) * STEP_H) % 24
    assert 17.0 < np.mean(np.where(clock_h < 8, clock_h + 24, clock_h)) < 21.0
