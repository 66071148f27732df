"""Cases for the coordination tests and the benchmark (plain case dicts, format v1).

SimBench snapshots at 100% EV / HP / PV penetration, built on the pandapower importer:
every household gets a 3.68 kVA EV charger, a heat pump and a 4.5 kVA PV system; the
stress comes from the step's schedules (seeded, so every run sees the same case).
"""
from __future__ import annotations

import copy
import functools
import math

import numpy as np

WINTER_SEED = 7
SUMMER_SEED = 11


@functools.lru_cache(maxsize=None)
def simbench_net(code: str):
    import simbench as sb
    return sb.get_simbench_net(code)


@functools.lru_cache(maxsize=None)
def _imported(code: str) -> dict:
    from dercoord.importers.pandapower import from_pandapower
    return from_pandapower(simbench_net(code))


def _with_devices(case: dict, rng, *, load_factor, ev_share, hp_set_kw, pv_fore_kw, dev_span):
    for h in case["households"]:
        h["p_load_kw"] = load_factor * h.get("p_load_kw", 0.0)
        h["q_load_kvar"] = load_factor * h.get("q_load_kvar", 0.0)
        charging = rng.random() < ev_share
        h["ev"] = {"s_kva": 3.68, "p_sched_kw": 3.68 if charging else 0.0,
                   "soc": float(rng.uniform(0.0, 0.8))}
        h["hp"] = {"p_max_kw": 3.0, "p_set_kw": hp_set_kw, "pf": 0.95,
                   "temp_dev_degc": float(rng.uniform(-dev_span, dev_span))}
        h["pv"] = {"s_kva": 4.5, "p_fore_kw": pv_fore_kw}
    return case


def winter_evening(code: str = "1-LV-rural3--2-sw") -> dict:
    """Evening peak: half the EVs charging at full power, every HP at 1.5 of 3 kW, no sun."""
    case = copy.deepcopy(_imported(code))
    case["name"] = f"{code} winter evening"
    case["step"] = {"t": 40, "t_max": 96}
    return _with_devices(case, np.random.default_rng(WINTER_SEED), load_factor=0.5,
                         ev_share=0.5, hp_set_kw=1.5, pv_fore_kw=0.0, dev_span=4.0)


def ieee_winter_evening() -> dict:
    """The IEEE European LV feeder (pandapower's ieee_european_lv_asymmetric('on_peak_566'),
    balanced equivalent, 907 nodes) with the winter-evening devices. Its loads are light
    (~1 kW each) and its cables strong: every EV charging and 3x the base load make it violate."""
    import pandapower.networks as pn
    from dercoord.importers.pandapower import balanced_equivalent, from_pandapower
    case = from_pandapower(balanced_equivalent(pn.ieee_european_lv_asymmetric("on_peak_566")))
    case["name"] = "IEEE European LV winter evening"
    case["step"] = {"t": 40, "t_max": 96}
    return _with_devices(case, np.random.default_rng(WINTER_SEED), load_factor=3.0,
                         ev_share=1.0, hp_set_kw=1.5, pv_fore_kw=0.0, dev_span=4.0)


def summer_noon(code: str = "1-LV-rural3--2-sw") -> dict:
    """Clear-sky noon: every PV at 3.8 kW, low load, no EV charging, HPs on hot water only."""
    case = copy.deepcopy(_imported(code))
    case["name"] = f"{code} summer noon"
    case["step"] = {"t": 16, "t_max": 96}
    case = _with_devices(case, np.random.default_rng(SUMMER_SEED), load_factor=0.15,
                         ev_share=0.0, hp_set_kw=0.3, pv_fore_kw=3.8, dev_span=2.0)
    return case


def _two_bus(r_ohm: float, x_ohm: float, i_max_a: float, households: list[dict]) -> dict:
    return {
        "format": "dercoord-case", "version": 1, "name": "two-bus",
        "nodes": [{"id": 0, "vn_kv": 0.4}, {"id": 1, "vn_kv": 0.4}],
        "slack": {"node": 0, "vm_pu": 1.0},
        "lines": [{"id": 10, "from_node": 0, "to_node": 1, "r_ohm": r_ohm, "x_ohm": x_ohm,
                   "i_max_a": i_max_a}],
        "households": households,
    }


def reactive_only() -> dict:
    """Under-voltage (0.898 pu) behind a reactive line; the EVs (3 kW on 3.68 kVA) lift it
    with reactive power alone (the C++ test's case)."""
    hh = [{"id": k + 1, "node": 1, "p_load_kw": 60.5,
           "ev": {"s_kva": 3.68, "p_sched_kw": 3.0, "soc": 0.0, "pf_min": 0.9}}
          for k in range(3)]
    return _two_bus(0.05, 0.2, 1000.0, hh)


def infeasible_base_load() -> dict:
    """80 kW of base load behind a 100 A line (~66 kW): the loading limit cannot be met."""
    hh = [{"id": 1, "node": 1, "p_load_kw": 80.0,
           "ev": {"p_sched_kw": 3.68, "soc": 0.0},
           "hp": {"p_max_kw": 4.0, "p_set_kw": 2.0}}]
    return _two_bus(0.1, 0.05, 100.0, hh)


def quiet(code: str = "1-LV-rural3--2-sw") -> dict:
    """A mild step with no violation (the no-solve property)."""
    case = copy.deepcopy(_imported(code))
    case["name"] = f"{code} quiet"
    return _with_devices(case, np.random.default_rng(3), load_factor=0.2, ev_share=0.05,
                         hp_set_kw=0.5, pv_fore_kw=0.5, dev_span=1.0)


def apply_setpoints_to_pandapower(code: str, case: dict, households: dict):
    """A copy of the SimBench net whose loads / sgens carry the households' set-points
    (households keyed by id, set-points in kW / kvar as run_step returns them, unrounded):
    dercoord.apply_setpoints, which also switches off the storages the importer folded into
    the base loads."""
    from dercoord.writeback import apply_setpoints
    return apply_setpoints(simbench_net(code), case, households, round_kw=None)


def hp_q_kvar(p_kw: float, pf: float = 0.95) -> float:
    return p_kw * math.sqrt(1 - pf * pf) / pf


# ---------------------------------------------------------------- three-phase cases
def _phased(case: dict) -> dict:
    from dercoord.phasing import assign_phases
    return assign_phases(case, method="round_robin")


def winter_one_phase(code: str = "1-LV-rural3--2-sw") -> dict:
    """The winter evening on phases dealt round robin, every third charging EV moved to phase c:
    phase c falls to 0.84 pu while a and b stay above 0.9 pu."""
    case = _phased(winter_evening(code))
    case["name"] = f"{code} winter evening, EVs crowding phase c"
    charging = [h for h in case["households"] if h["ev"]["p_sched_kw"] > 0]
    for h in charging[2::3]:
        h["ev"]["phase"] = "c"
    return case


def summer_one_phase_pv(code: str = "1-LV-rural3--2-sw") -> dict:
    """The summer noon on phases dealt round robin, the PV of phase a's households moved to
    phase b, with v_max 1.09 pu: phase b reaches 1.098 pu, a and c stay below 1.08 pu."""
    case = _phased(summer_noon(code))
    case["name"] = f"{code} summer noon, PV crowding phase b"
    for h in case["households"]:
        if h["pv"]["phase"] == "a":
            h["pv"]["phase"] = "b"
    case["limits"] = {**case.get("limits", {}), "v_max_pu": 1.09}
    return case


def _two_bus_3ph(households: list[dict], i_max_a: float) -> dict:
    """0.4 kV source bus and one cable with coupled phases (Z0 = 4 Z1)."""
    case = _two_bus(0.02, 0.08, i_max_a, households)
    case["phase_model"] = "unbalanced"
    case["lines"][0].update(r0_ohm=0.08, x0_ohm=0.32)
    return case


def reactive_only_3ph() -> dict:
    """Phase a at 0.949 pu (v_min 0.95) behind a reactive cable; the three single-phase EVs on
    phase a (3 kW on 3.68 kVA) lift it with reactive power alone."""
    hh = [{"id": k + 1, "node": 1, "phase": "a", "p_load_kw": 12.0,
           "ev": {"s_kva": 3.68, "p_sched_kw": 3.0, "soc": 0.0, "pf_min": 0.9}}
          for k in range(3)]
    hh.append({"id": 4, "node": 1, "phase": "b", "p_load_kw": 5.0})
    case = _two_bus_3ph(hh, 1000.0)
    case["name"] = "two-bus three-phase reactive only"
    case["limits"] = {"v_min_pu": 0.95}
    return case


def infeasible_one_phase() -> dict:
    """40 kW of base load on phase a behind 100 A conductors (~23 kW per phase): phase a's
    current limit cannot be met; b and c are light."""
    hh = [{"id": 1, "node": 1, "phase": "a", "p_load_kw": 40.0,
           "ev": {"p_sched_kw": 3.68, "soc": 0.0}, "hp": {"p_max_kw": 4.0, "p_set_kw": 2.0}},
          {"id": 2, "node": 1, "phase": "b", "p_load_kw": 3.0}]
    case = _two_bus_3ph(hh, 100.0)
    case["name"] = "two-bus three-phase infeasible"
    return case
