"""The paper's 100 % EV / heat-pump / PV scenario on an open grid (model.md sections 5 and 8).

:func:`build_scenario` takes a SimBench LV grid (or any pandapower net with SimBench-style
profiles) and gives every household (every pandapower load that is not itself a device) a PV
system, an EV and a heat pump with a hot-water tank. SimBench's own device elements (heat-pump
and EV loads, PV sgens, storages) are taken out of service: the scenario replaces them.

Profiles (one row per 15-minute step of the profile year, one column per household):

- base load: the load's own SimBench profile (``simbench.get_absolute_values``), kW / kvar;
- PV: a SimBench PV shape (PV1 ... PV8, per unit of installed power) times ``pv_kw``;
- heat pump: a SimBench shape (``Air_*`` / ``Soil_*``, per unit, peak 1) scaled so that its
  yearly heat is ``hp_annual_heat_kwh`` at ``hp_cop`` (see docs/scenario.md for the numbers);
- EV: :func:`ev_sessions` draws one session per day of a simulated window (arrival ~ Normal,
  truncated so that an uncontrolled charge fits before the common departure).

Every parameter is a field of :class:`ScenarioParameters`, the paper's values as defaults.
"""
from __future__ import annotations

import copy
import functools
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from dercoord.case import Case
from dercoord.importers.pandapower import from_pandapower

#: Profile-name prefixes of SimBench loads that are devices, not households.
DEVICE_LOAD_PREFIXES = ("Air", "Soil", "HLS", "APLS")
#: Energy to heat one litre of water by one kelvin (kJ / (L K)).
RHO_C_KJ_PER_L_K = 4.186
#: The default grid of the case study (see docs/scenario.md for the choice).
DEFAULT_GRID = "1-LV-rural2--2-sw"
#: Steps per day at 15 minutes.
STEPS_PER_DAY = 96


def dutch_heat_demand_kwh(gas_m3_per_year: float = 1200.0, heating_share: float = 0.7,
                          gas_kwh_per_m3: float = 8.79, boiler_efficiency: float = 0.9) -> float:
    """Yearly heat (kWh_th) of a Dutch household from its gas use, as the paper derives it
    (70 % of the gas for heating, Groningen gas 31.65 MJ/m3 = 8.79 kWh/m3, boiler 90 %)."""
    return gas_m3_per_year * heating_share * gas_kwh_per_m3 * boiler_efficiency


@dataclass
class ScenarioParameters:
    """Every number of the scenario; defaults are the paper's values (model.md section 5)."""

    pv_kw: float = 4.5                   # installed PV per household (kWp)
    pv_s_kva: float = 4.5                # PV inverter rating
    pv_pf_min: float = 0.9
    ev_s_kva: float = 3.68               # 230 V x 16 A
    ev_efficiency: float = 0.9           # battery energy = 0.9 x grid energy
    ev_need_kwh_per_day: float = 7.5     # grid-side energy per day
    ev_pf_min: float = 0.9
    ev_arrival_mean_h: float = 18.6      # ElaadNL home charging (ev2gym data)
    ev_arrival_std_h: float = 3.6
    hp_annual_heat_kwh: float = field(default_factory=dutch_heat_demand_kwh)  # 6,645 kWh_th
    hp_cop: float = 3.0
    hp_oversize: float = 1.2             # rated electrical power / peak of the yearly schedule
    hp_pf: float = 0.95
    tank_volume_base_l: float = 1000.0   # up to tank_base_heat_kw of heating power
    tank_base_heat_kw: float = 5.0
    tank_volume_l_per_kw_above: float = 200.0
    tank_band_degc: float = 5.0
    step_h: float = 0.25
    seed: int = 0


@dataclass
class Scenario:
    """A grid with its households' devices and yearly profiles (steps x households arrays)."""

    grid: str
    net: object                    # the pandapower net, device elements out of service
    case: Case                     # households with their static device data
    params: ScenarioParameters
    time_index: pd.DatetimeIndex
    household_ids: np.ndarray      # (H,)
    node_position: np.ndarray      # (H,) position of each household's node in the node arrays
    base_p_kw: np.ndarray          # (steps, H)
    base_q_kvar: np.ndarray
    pv_p_fore_kw: np.ndarray       # (steps, H)
    hp_p_profile_kw: np.ndarray    # (steps, H) the heat pump's own schedule
    hp_p_max_kw: np.ndarray        # (H,)
    hp_heat_rated_kw: np.ndarray   # (H,) rated heating power = p_max x COP
    tank_volume_l: np.ndarray      # (H,)
    pv_profile_name: list
    hp_profile_name: list
    #: What actually happens, where it differs from the series above (which are then the
    #: forecasts the coordination decides on): name -> (steps, H), names as the fields above.
    #: None: the forecasts are perfect.
    actual: dict | None = None
    forecast_model: object = None  # the dercoord.forecast.ForecastModel that made them
    #: The user's EV sessions (dercoord.sessions); None: the Monte Carlo of ev_sessions().
    ev_session_table: object = None

    def actual_of(self, name: str) -> np.ndarray:
        """The actual series ``name`` (steps x H): the forecast itself where it is perfect."""
        return getattr(self, name) if self.actual is None else self.actual[name]

    @property
    def n_households(self) -> int:
        return len(self.household_ids)

    @property
    def n_steps(self) -> int:
        return len(self.time_index)

    @functools.cached_property
    def ratings(self) -> dict:
        """Device ratings per household (H,), as the case holds them: ``pv_s_kva``,
        ``ev_s_kva`` (kVA), ``hp_p_max_kw`` (kW)."""
        households = self.case.data["households"]

        def column(device: str, key: str) -> np.ndarray:
            return np.array([h[device][key] if device in h else 0.0 for h in households], float)

        return {"pv_s_kva": column("pv", "s_kva"), "ev_s_kva": column("ev", "s_kva"),
                "hp_p_max_kw": column("hp", "p_max_kw")}

    def node_matrix(self, per_household: np.ndarray) -> np.ndarray:
        """Sum (steps x H) or (H,) household values into (steps x nodes) or (nodes,)."""
        values = np.asarray(per_household, dtype=float)
        out = np.zeros(values.shape[:-1] + (self.case.handle.n_nodes,))
        np.add.at(out, (..., self.node_position), values)
        return out


@dataclass
class EvSessions:
    """Charging sessions of a window, as rows x households (steps relative to the window).

    Each row holds at most one session per household, rows in time order per household, so a
    household's sessions never overlap. The scenario's Monte Carlo draws one row per day (every
    EV leaves at the day-window's end); a session table (``dercoord.sessions``) gives any number
    of sessions per EV and day, each with its own departure. ``exists`` marks real sessions
    (False: padding of a household with fewer sessions than rows).
    """

    arrival_step: np.ndarray       # (rows, H) first step the EV is plugged in
    departure_step: np.ndarray     # (rows, H) first step it is gone
    day_start_step: np.ndarray     # (rows,) first step of each row's day (Monte Carlo rows)
    need_kwh: np.ndarray           # (rows, H) grid-side energy to deliver
    s_kva: float | np.ndarray      # charger rating (kVA), scalar or (H,)
    efficiency: float
    exists: np.ndarray | None = None   # (rows, H) bool; None: every entry is a session
    #: State of charge at arrival and battery size (kWh) per session: where both are given,
    #: SoC = soc_at_arrival + efficiency x delivered / battery; else SoC = delivered / need.
    soc_at_arrival: np.ndarray | None = None
    battery_kwh: np.ndarray | None = None

    def __post_init__(self):
        if self.exists is None:
            self.exists = np.ones(np.shape(self.need_kwh), dtype=bool)

    @property
    def n_days(self) -> int:
        return len(self.day_start_step)

    @property
    def n_sessions(self) -> int:
        return int(self.exists.sum())


def is_device_load(profile_name) -> bool:
    """Whether a SimBench load profile belongs to a device (heat pump, EV) and not a household."""
    return isinstance(profile_name, str) and profile_name.startswith(DEVICE_LOAD_PREFIXES)


def household_net(net):
    """A copy of ``net`` with SimBench's device loads, sgens and storages out of service."""
    net = copy.deepcopy(net)
    if "profile" in net.load:
        net.load.loc[net.load["profile"].map(is_device_load), "in_service"] = False
    for table in ("sgen", "storage"):
        if table in net and len(net[table]):
            net[table]["in_service"] = False
    return net


def tank_volume_l(heat_rated_kw: np.ndarray, params: ScenarioParameters) -> np.ndarray:
    """1000 L up to 5 kW of heating power, plus 200 L per kW above (model.md section 5)."""
    above_kw = np.maximum(0.0, np.asarray(heat_rated_kw) - params.tank_base_heat_kw)
    return params.tank_volume_base_l + params.tank_volume_l_per_kw_above * above_kw


def tank_heat_capacity_kwh_per_degc(volume_l: np.ndarray) -> np.ndarray:
    """rho c V in kWh per kelvin (4.186 kJ/(L K) / 3600 s/h)."""
    return RHO_C_KJ_PER_L_K * np.asarray(volume_l, dtype=float) / 3600.0


def scale_hp_shape_kw(shape: np.ndarray, params: ScenarioParameters) -> np.ndarray:
    """Per-unit heat-pump shape -> electrical schedule (kW): yearly heat / COP over the year."""
    annual_elec_kwh = params.hp_annual_heat_kwh / params.hp_cop
    shape_kwh_per_unit = shape.sum(axis=0) * params.step_h
    return shape * (annual_elec_kwh / np.where(shape_kwh_per_unit > 0, shape_kwh_per_unit, 1.0))


def _pick_columns(frame: pd.DataFrame, names: list[str], n: int, rng: np.random.Generator):
    chosen = [names[i] for i in rng.integers(0, len(names), size=n)]
    return chosen, frame[chosen].to_numpy(float)


def _shape_names(net, table: str, prefixes: tuple[str, ...], suffix: str = "") -> list[str]:
    columns = [c for c in net.profiles[table].columns if c.startswith(prefixes)
               and c.endswith(suffix)]
    if not columns:
        raise ValueError(f"net.profiles['{table}'] has no {prefixes} profile")
    return sorted(columns)


def _household_profile_names(net) -> tuple[list[str], list[str]]:
    """The PV and heat-pump shapes the grid's SimBench data offers (all SimBench LV grids carry
    PV shapes; heat-pump shapes come with the scenario-1/2 grids)."""
    pv = _shape_names(net, "renewables", ("PV",))
    hp = _shape_names(net, "load", ("Air_", "Soil_"), "_pload")
    return pv, hp


@dataclass
class DevicePlan:
    """Which households get which device, and their sizes.

    ``pv``, ``ev``, ``hp``: the share of households with that device (0..1; the households are
    drawn with the scenario's seed), each sized by ScenarioParameters. ``table``: the user's
    own devices instead, one row per household id (the pandapower load index) with columns
    ``pv_kwp``, ``pv_kva``, ``ev_kw``, ``hp_kw``, ``tank_l`` (0 or missing: no such device;
    ``pv_kva`` defaults to ``pv_kwp``, ``tank_l`` to the sizing rule, ``hp_kw`` 0 means none);
    households not in the table have none.
    """

    pv: float = 1.0
    ev: float = 1.0
    hp: float = 1.0
    table: pd.DataFrame | None = None


@dataclass
class HouseholdProfiles:
    """The user's base-load series: steps x households (columns: household ids = pandapower
    load indices), kW and (optionally) kvar, on a regular 15-minute DatetimeIndex."""

    p_kw: pd.DataFrame
    q_kvar: pd.DataFrame | None = None


def build_scenario(grid: str = DEFAULT_GRID, params: ScenarioParameters | None = None, *,
                   net=None, cache_dir=None, limits: dict | None = None,
                   devices: DevicePlan | None = None, costs: dict | None = None,
                   profiles: HouseholdProfiles | None = None, shape_net=None) -> Scenario:
    """The PV / EV / heat-pump scenario on SimBench grid ``grid`` (or on ``net``).

    ``limits`` (v_min_pu, v_max_pu, loading_max_percent) go into the case; default 0.9 / 1.1 /
    100 %; ``costs`` (the case's `costs` object) likewise. ``devices`` chooses who has which
    device (default: every household all three, the paper's 100 % scenario). The PV and
    heat-pump shapes are drawn per household with ``params.seed`` from SimBench's shapes: the
    grid's own for a SimBench net, else those of ``shape_net`` (default: the default grid's),
    and the base loads then come from ``profiles``.
    """
    from dercoord import _core
    from dercoord.importers.simbench import absolute_profiles, load_simbench

    params = params or ScenarioParameters()
    devices = devices or DevicePlan()
    source = load_simbench(grid, cache_dir=cache_dir) if net is None else net
    net = household_net(source)
    data = from_pandapower(net, name=grid)
    data["limits"] = dict(limits or _core.defaults()["limits"])
    if costs:
        data["costs"] = dict(costs)
    loads = [h["id"] for h in data["households"]]
    if profiles is None:
        absolute = absolute_profiles(source)
        scaling = net.load.loc[loads, "scaling"].fillna(1.0).to_numpy(float)
        base_p_kw = 1000.0 * absolute[("load", "p_mw")][loads].to_numpy(float) * scaling
        base_q_kvar = 1000.0 * absolute[("load", "q_mvar")][loads].to_numpy(float) * scaling
        time_index = pd.date_range("2016-01-01", periods=len(base_p_kw), freq="15min")
        shapes_of = net
    else:
        time_index, base_p_kw, base_q_kvar = _user_base_loads(profiles, net, loads)
        shapes_of = household_net(shape_net if shape_net is not None
                                  else load_simbench(DEFAULT_GRID, cache_dir=cache_dir))
    rng = np.random.default_rng(params.seed)
    pv_names, hp_names = _household_profile_names(shapes_of)
    pv_chosen, pv_shape = _pick_columns(shapes_of.profiles["renewables"], pv_names, len(loads), rng)
    hp_chosen, hp_shape = _pick_columns(shapes_of.profiles["load"], hp_names, len(loads), rng)
    # Heat pumps are sized and their schedules scaled on the shape's whole year, then the
    # schedules are taken at the study's times.
    sizes = _device_sizes(devices, params, loads, scale_hp_shape_kw(hp_shape, params))
    if profiles is not None:
        pv_shape = _shape_on(time_index, pv_shape)
        sizes["hp_profile_kw"] = _shape_on(time_index, sizes["hp_profile_kw"])
    _add_devices(data, params, sizes, pv_chosen, hp_chosen)
    return scenario_of(grid, net, Case.from_dict(data), params, time_index, base_p_kw,
                       base_q_kvar, pv_shape, sizes, pv_chosen, hp_chosen)


def scenario_of(grid: str, net, case: Case, params: ScenarioParameters,
                time_index: pd.DatetimeIndex, base_p_kw: np.ndarray, base_q_kvar: np.ndarray,
                pv_shape: np.ndarray, sizes: dict, pv_chosen, hp_chosen) -> Scenario:
    """The scenario of a case with devices: PV forecasts from the per-kWp shapes (steps x
    households, clipped to [0, 1]) times each system's size; heat pumps and tanks from
    ``sizes`` (``_device_sizes``)."""
    return Scenario(
        grid=grid, net=net, case=case, params=params, time_index=time_index,
        household_ids=np.asarray(case.handle.household_ids),
        node_position=np.asarray(case.handle.household_node_positions),
        base_p_kw=base_p_kw, base_q_kvar=base_q_kvar,
        pv_p_fore_kw=np.clip(pv_shape, 0.0, 1.0) * sizes["pv_kwp"],
        hp_p_profile_kw=sizes["hp_profile_kw"], hp_p_max_kw=sizes["hp_p_max_kw"],
        hp_heat_rated_kw=sizes["hp_p_max_kw"] * params.hp_cop, tank_volume_l=sizes["tank_l"],
        pv_profile_name=pv_chosen, hp_profile_name=hp_chosen)


def _device_sizes(devices: DevicePlan, params: ScenarioParameters, loads: list,
                  hp_profile_kw: np.ndarray) -> dict:
    """Per household (H,): PV kWp / kVA, EV kW, HP rated kW, tank litres (0: no device), and
    the HP schedules (steps x H; 0 without a heat pump, never above the rating)."""
    n = len(loads)
    if devices.table is not None:
        sizes = _sizes_from_table(devices.table, loads)
    else:
        rng = np.random.default_rng([params.seed, 2])
        has = {kind: _drawn(getattr(devices, kind), n, rng) for kind in ("pv", "ev", "hp")}
        sizes = {"pv_kwp": np.where(has["pv"], params.pv_kw, 0.0),
                 "pv_kva": np.where(has["pv"], params.pv_s_kva, 0.0),
                 "ev_kw": np.where(has["ev"], params.ev_s_kva, 0.0),
                 "hp_kw": np.where(has["hp"], np.nan, 0.0), "tank_l": np.full(n, np.nan)}
    has_hp = sizes["hp_kw"] != 0.0  # NaN: sized by the rule
    sized_max = params.hp_oversize * hp_profile_kw.max(axis=0)
    p_max = np.where(np.isnan(sizes["hp_kw"]), sized_max, sizes["hp_kw"])
    sizes["hp_p_max_kw"] = np.where(has_hp, p_max, 0.0)
    sizes["hp_profile_kw"] = np.where(has_hp, np.minimum(hp_profile_kw, sizes["hp_p_max_kw"]), 0.0)
    rule_l = tank_volume_l(sizes["hp_p_max_kw"] * params.hp_cop, params)
    sizes["tank_l"] = np.where(np.isnan(sizes["tank_l"]), rule_l, sizes["tank_l"])
    return sizes


def _drawn(share: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n,) bool: round(share n) households drawn without replacement (all for share 1)."""
    if share >= 1.0:
        return np.ones(n, dtype=bool)
    chosen = np.zeros(n, dtype=bool)
    chosen[rng.choice(n, size=int(round(share * n)), replace=False)] = True
    return chosen


def _sizes_from_table(table: pd.DataFrame, loads: list) -> dict:
    from dercoord.errors import input_error

    known = {int(i): j for j, i in enumerate(loads)}
    unknown = [i for i in table.index if int(i) not in known]
    if unknown:
        raise input_error(f"devices.table[{unknown[0]}]",
                         "unknown household id (ids are the grid's load indices)")
    n = len(loads)
    out = {"pv_kwp": np.zeros(n), "pv_kva": np.zeros(n), "ev_kw": np.zeros(n),
           "hp_kw": np.zeros(n), "tank_l": np.full(n, np.nan)}
    for hid, row in table.iterrows():
        j = known[int(hid)]
        for column in ("pv_kwp", "ev_kw", "hp_kw"):
            value = row.get(column, 0.0)
            out[column][j] = 0.0 if pd.isna(value) else float(value)
        kva, tank = row.get("pv_kva", np.nan), row.get("tank_l", np.nan)
        out["pv_kva"][j] = out["pv_kwp"][j] if pd.isna(kva) or kva == 0 else float(kva)
        out["tank_l"][j] = np.nan if pd.isna(tank) or tank == 0 else float(tank)
    return out


def _user_base_loads(profiles: HouseholdProfiles, net, loads: list):
    """(time index, p kW, q kvar) of the user's profiles in household order; q from the load's
    own power factor (its static q_mvar / p_mw) where no kvar series is given."""
    from dercoord.errors import input_error

    p = profiles.p_kw
    missing = [i for i in loads if i not in p.columns]
    if missing:
        raise input_error("profiles.load_p", f"no column for load {missing[0]} (one column per "
                                            "pandapower load index, kW)")
    p_kw = p[loads].to_numpy(float)
    if profiles.q_kvar is not None:
        q_kvar = profiles.q_kvar.reindex(columns=loads).fillna(0.0).to_numpy(float)
    else:
        static = net.load.loc[loads]
        p_mw = static["p_mw"].to_numpy(float)
        ratio = np.divide(static["q_mvar"].to_numpy(float), p_mw, out=np.zeros(len(loads)),
                          where=p_mw != 0)
        q_kvar = p_kw * ratio
    return pd.DatetimeIndex(p.index), p_kw, q_kvar


def _shape_on(time_index: pd.DatetimeIndex, shape: np.ndarray) -> np.ndarray:
    """SimBench's yearly shapes (15-minute rows of 2016) at the user's times: the same
    quarter-hour of the same day of the year."""
    rows = ((time_index.dayofyear.to_numpy() - 1) * 96 + time_index.hour.to_numpy() * 4
            + time_index.minute.to_numpy() // 15) % len(shape)
    return shape[rows]


def _add_devices(data: dict, params: ScenarioParameters, sizes: dict, pv_names: list[str],
                 hp_names: list[str]) -> None:
    for i, household in enumerate(data["households"]):
        if sizes["pv_kwp"][i] > 0:
            household["pv"] = {"s_kva": float(sizes["pv_kva"][i]), "pf_min": params.pv_pf_min}
        if sizes["ev_kw"][i] > 0:
            household["ev"] = {"s_kva": float(sizes["ev_kw"][i]), "pf_min": params.ev_pf_min}
        if sizes["hp_p_max_kw"][i] > 0:
            household["hp"] = {"p_max_kw": round(float(sizes["hp_p_max_kw"][i]), 6),
                               "pf": params.hp_pf, "temp_band_degc": params.tank_band_degc}
        household.setdefault("meta", {})["scenario"] = {
            "pv_profile": pv_names[i], "hp_profile": hp_names[i],
            "tank_volume_l": float(sizes["tank_l"][i])}


# --------------------------------------------------------------------------------- EV sessions


def ev_rng(scenario: Scenario) -> np.random.Generator:
    """The generator of the EV sessions' draws (the year scan and the closed loop share it)."""
    return np.random.default_rng([scenario.params.seed, 1])


def ev_charge_duration_h(params: ScenarioParameters) -> float:
    """Hours of uncontrolled (full-power) charging for the daily need."""
    return params.ev_need_kwh_per_day / params.ev_s_kva


def ev_sessions(params: ScenarioParameters, n_households: int, n_steps: int,
                start_hour: float, rng: np.random.Generator | None = None) -> EvSessions:
    """One session per household per day of a window of ``n_steps`` starting at ``start_hour``.

    Each day-window (96 steps, the last one possibly shorter) ends with the common departure.
    Arrival (clock hour) ~ Normal(mean, std), truncated (by redrawing) to the day-window minus the
    time a full-power charge takes, so that every EV can be full without control. A day-window
    shorter than one full charge delivers what fits at 90 % of the rating.
    """
    rng = np.random.default_rng(params.seed) if rng is None else rng
    day_starts = np.arange(0, n_steps, STEPS_PER_DAY)
    day_ends = np.minimum(day_starts + STEPS_PER_DAY, n_steps)
    charge_steps = math.ceil(ev_charge_duration_h(params) / params.step_h)
    arrival = np.zeros((len(day_starts), n_households), dtype=np.int64)
    need_kwh = np.full(arrival.shape, params.ev_need_kwh_per_day)
    for d, (first, end) in enumerate(zip(day_starts, day_ends)):
        latest_offset = (end - first) - charge_steps
        if latest_offset < 0:
            need_kwh[d] = 0.9 * params.ev_s_kva * (end - first) * params.step_h
            latest_offset = 0
        offsets = _arrival_offsets_steps(params, n_households, start_hour, latest_offset, rng)
        arrival[d] = first + offsets
    departure = np.repeat(day_ends[:, None], n_households, axis=1)
    return EvSessions(arrival, departure, day_starts, need_kwh, params.ev_s_kva,
                      params.ev_efficiency)


def _arrival_offsets_steps(params: ScenarioParameters, n: int, start_hour: float,
                           latest_offset_steps: int, rng: np.random.Generator) -> np.ndarray:
    """Arrival steps after the day-window start, Normal in clock hours, redrawn until they fall
    in [0, latest_offset_steps]."""
    offsets = np.full(n, -1, dtype=np.int64)
    for _ in range(1000):
        todo = (offsets < 0) | (offsets > latest_offset_steps)
        if not todo.any():
            break
        clock_h = rng.normal(params.ev_arrival_mean_h, params.ev_arrival_std_h, todo.sum())
        hours_after_start = np.mod(clock_h - start_hour, 24.0)
        offsets[todo] = np.ceil(hours_after_start / params.step_h - 1e-9).astype(np.int64)
    return np.clip(offsets, 0, latest_offset_steps)


def uncontrolled_ev_kw(sessions: EvSessions, n_steps: int, step_h: float) -> np.ndarray:
    """(steps, H) EV power without control: full power from arrival until the need is met."""
    n_households = sessions.arrival_step.shape[1]
    p_kw = np.zeros((n_steps, n_households))
    s_kva = np.broadcast_to(np.asarray(sessions.s_kva, dtype=float), (n_households,))
    full_steps = sessions.need_kwh / (np.where(s_kva > 0, s_kva, 1.0) * step_h)
    for d in range(sessions.n_days):
        whole = np.floor(full_steps[d] + 1e-12).astype(np.int64)
        rest_kw = (full_steps[d] - whole) * s_kva
        for j in range(n_households):
            a = sessions.arrival_step[d, j]
            stop = min(a + whole[j], sessions.departure_step[d, j])
            p_kw[a:stop, j] = s_kva[j]
            if stop < sessions.departure_step[d, j] and rest_kw[j] > 1e-12:
                p_kw[stop, j] = rest_kw[j]
    return p_kw


# ------------------------------------------------------------------------------- injections


def uncontrolled_injections(scenario: Scenario, rows: slice, ev_p_kw: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Node injections (steps x nodes, generation positive) with every device at its schedule:
    PV at its (actual) available power, EV at ``ev_p_kw``, heat pump at its (actual) profile
    and power factor (the core's sign convention and power-factor arithmetic)."""
    from dercoord import _core

    session = _core.StepSession(scenario.case.handle)
    series = [scenario.actual_of(name)[rows] for name in
              ("base_p_kw", "base_q_kvar", "pv_p_fore_kw")]
    return session.scheduled_injections(*series, ev_p_kw,
                                        scenario.actual_of("hp_p_profile_kw")[rows])


#: The phases of a three-phase case, in the order of the unbalanced engine's arrays.
PHASES = ("a", "b", "c")


def device_phases(case_dict: dict) -> dict[str, np.ndarray]:
    """Per household (case order), the phase of its base load and of each device kind:
    ``{"base" | "pv" | "ev" | "hp": array of "a" | "b" | "c" | "abc"}`` (docs/case_format.md,
    "Three-phase (unbalanced) cases": a device without ``phase`` is on its household's)."""
    households = case_dict.get("households", [])
    base = np.array([h.get("phase", "abc") for h in households], dtype=object)
    out = {"base": base}
    for kind in ("pv", "ev", "hp"):
        out[kind] = np.array([(h.get(kind) or {}).get("phase", b)
                              for h, b in zip(households, base)], dtype=object)
    return out


def uncontrolled_injections_3ph(scenario: Scenario, rows: slice, ev_p_kw: np.ndarray,
                                phased_case: dict) -> tuple[np.ndarray, np.ndarray]:
    """Per-phase node injections (steps x nodes x 3, kW and kvar, generation positive) of
    :func:`uncontrolled_injections` for the phases of ``phased_case`` (the scenario's case dict
    with phase data, e.g. from :func:`dercoord.phasing.assign_phases`). A single-phase device
    puts all of its power on its phase, a three-phase one a third on each. The core's signs and
    power-factor arithmetic: each phase is the core's injection of the devices on it."""
    from dercoord import _core

    session = _core.StepSession(scenario.case.handle)
    phases = device_phases(phased_case)
    series = {"base_p_kw": "base", "base_q_kvar": "base", "pv_p_fore_kw": "pv",
              "ev": "ev", "hp_p_profile_kw": "hp"}
    values = {name: (ev_p_kw if name == "ev" else scenario.actual_of(name)[rows])
              for name in series}

    def injections_on(phase: str) -> tuple[np.ndarray, np.ndarray]:
        masked = [values[name] * (phases[kind] == phase) for name, kind in series.items()]
        return session.scheduled_injections(*masked)

    p_abc, q_abc = injections_on("abc")
    p_kw = np.empty(p_abc.shape + (3,))
    q_kvar = np.empty_like(p_kw)
    for k, phase in enumerate(PHASES):
        p_phase, q_phase = injections_on(phase)
        p_kw[..., k] = p_phase + p_abc / 3.0
        q_kvar[..., k] = q_phase + q_abc / 3.0
    return p_kw, q_kvar
