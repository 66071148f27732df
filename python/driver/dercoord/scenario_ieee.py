"""The 100 % PV / EV / heat-pump scenario on the IEEE European LV test feeder.

The feeder (``examples/ieee_eu_lv_opendss/``, read by :func:`dercoord.from_opendss`) has 55
single-phase households on their own phases and one day of 1-minute load shapes. Here:

- **base loads**: each household's load shape (``load_shape_injections``), averaged over each
  quarter hour (minutes 0-14 are the 00:00 step, ...), times ``load_scale``; reactive power at
  the loads' own power factor (0.95);
- **devices**: every household gets a PV system, an EV and a heat pump with a tank, sized and
  shaped as :func:`dercoord.scenario.build_scenario` does (the paper's parameters; PV and
  heat-pump shapes drawn per household with the seed from the SimBench shapes of
  ``shape_grid``), taken on ``day``: the feeder's one day of load shapes is given that date;
- **phases**: PV and EV charger on the household's phase (a single-phase house connection),
  the heat pump three-phase (``hp="abc"``; ``"single"`` puts it on the household's phase).

:func:`ieee_scenario` returns the scenario (its case balanced: the phases summed, what a
balanced coordination sees) and the phased case dict (``LoopOptions.phased_case``).
"""
from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pandas as pd

from dercoord.case import Case
from dercoord.errors import InputError
from dercoord.phasing import phase_counts
from dercoord.scenario import (DEFAULT_GRID, STEPS_PER_DAY, DevicePlan, Scenario,
                               ScenarioParameters, _add_devices, _device_sizes,
                               _household_profile_names, _pick_columns, _shape_on,
                               household_net, scale_hp_shape_kw, scenario_of)

#: The feeder's load shapes: 1-minute points of one day.
MINUTES_PER_STEP = 15


def quarter_hour_means(per_minute: np.ndarray) -> np.ndarray:
    """(1440, ...) minute values -> (96, ...) means over each quarter hour."""
    per_minute = np.asarray(per_minute, float)
    if per_minute.shape[0] % MINUTES_PER_STEP:
        raise InputError(f"load shapes of {per_minute.shape[0]} minutes do not fill whole "
                         "quarter hours")
    return per_minute.reshape((-1, MINUTES_PER_STEP) + per_minute.shape[1:]).mean(axis=1)


def household_load_shapes(master_path, case: dict) -> tuple[np.ndarray, np.ndarray]:
    """(minutes x households) kW and kvar of each household's load shape, in case order, from
    the node injections of ``load_shape_injections`` (each household is alone on its node and
    phase on this feeder; refused otherwise)."""
    from dercoord.importers.opendss import load_shape_injections

    p_kw, q_kvar = load_shape_injections(master_path)
    position = {node["id"]: i for i, node in enumerate(case["nodes"])}
    seats = [(position[h["node"]], "abc".index(h["phase"])) for h in case["households"]
             if h.get("phase") in ("a", "b", "c")]
    if len(seats) != len(case["households"]) or len(set(seats)) != len(seats):
        raise InputError(f"{master_path}: every load must be single-phase and alone on its bus "
                         "and phase to read its shape from the node injections")
    rows, phases = (np.array(x) for x in zip(*seats))
    return -p_kw[:, rows, phases], -q_kvar[:, rows, phases]


def ieee_scenario(master_path, *, day: str = "2016-01-20", load_scale: float = 1.0,
                  params: ScenarioParameters | None = None, devices: DevicePlan | None = None,
                  limits: dict | None = None, hp_phase: str = "abc",
                  shape_grid: str = DEFAULT_GRID, cache_dir=None) -> tuple[Scenario, dict]:
    """(scenario, phased case dict) of the feeder at ``master_path`` (see the module doc).
    ``limits``: v_min_pu, v_max_pu, loading_max_percent (default 0.9 / 1.1 / 100 %)."""
    from dercoord import _core
    from dercoord.importers.opendss import from_opendss
    from dercoord.importers.simbench import load_simbench

    if hp_phase not in ("abc", "single"):
        raise InputError(f"hp_phase must be 'abc' or 'single', got {hp_phase!r}")
    if not (np.isfinite(load_scale) and load_scale >= 0):
        raise InputError(f"load_scale must be finite and >= 0, got {load_scale!r}")
    params = params or ScenarioParameters()
    phased = from_opendss(master_path, name=f"IEEE EU LV ({Path(master_path).parent.name})")
    p_min_kw, q_min_kvar = household_load_shapes(master_path, phased)
    base_p_kw = load_scale * quarter_hour_means(p_min_kw)
    base_q_kvar = load_scale * quarter_hour_means(q_min_kvar)
    time_index = pd.date_range(pd.Timestamp(day).normalize(), periods=len(base_p_kw),
                               freq=f"{MINUTES_PER_STEP}min")
    if len(base_p_kw) != STEPS_PER_DAY:
        raise InputError(f"{master_path}: expected one day of load shapes, got "
                         f"{len(base_p_kw)} quarter hours")
    shapes_of = household_net(load_simbench(shape_grid, cache_dir=cache_dir))
    households = phased["households"]
    rng = np.random.default_rng(params.seed)
    pv_names, hp_names = _household_profile_names(shapes_of)
    pv_chosen, pv_shape = _pick_columns(shapes_of.profiles["renewables"], pv_names,
                                        len(households), rng)
    hp_chosen, hp_shape = _pick_columns(shapes_of.profiles["load"], hp_names, len(households),
                                        rng)
    ids = [h["id"] for h in households]
    sizes = _device_sizes(devices or DevicePlan(), params, ids, scale_hp_shape_kw(hp_shape, params))
    pv_shape = _shape_on(time_index, pv_shape)
    sizes["hp_profile_kw"] = _shape_on(time_index, sizes["hp_profile_kw"])
    phased["limits"] = dict(limits or _core.defaults()["limits"])
    _add_devices(phased, params, sizes, pv_chosen, hp_chosen)
    for household in households:
        if "hp" in household and hp_phase == "abc":
            household["hp"]["phase"] = "abc"
    balanced = copy.deepcopy(phased)
    balanced["phase_model"] = "balanced"
    scenario = scenario_of("IEEE European LV feeder", None, Case.from_dict(balanced), params,
                           time_index, base_p_kw, base_q_kvar, pv_shape, sizes, pv_chosen,
                           hp_chosen)
    phased["meta"]["phasing"] = {"method": "opendss", "pv": "single", "ev": "single",
                                 "hp": hp_phase, "devices": "household",
                                 "counts": phase_counts(phased)}
    return scenario, phased
