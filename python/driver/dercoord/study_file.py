"""The study file (TOML, read with the standard library's ``tomllib``): docs/study_file.md.

Every key, its type, range, unit and default live in one table (:data:`SPEC`); the reader
refuses unknown keys and bad values with their path (``devices.ev.charger_kw: must be > 0``),
as the case reader does, and the documentation is checked against the same table. Paths in
the file are relative to the file.
"""
from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from dercoord import _core
from dercoord.errors import input_error
from dercoord.scenario import ScenarioParameters


@dataclass(frozen=True)
class Key:
    """One key of the study file."""

    kind: str             # "number", "integer", "string", "bool", "path", "date"
    default: object
    unit: str
    doc: str
    low: float | None = None    # inclusive bounds for numbers
    high: float | None = None
    positive: bool = False      # > 0 (exclusive)
    choices: tuple = ()


N = "number"
#: Defaults come from where they live: the scenario's parameters and the core's options.
_P = ScenarioParameters()
_DEFAULTS = _core.defaults()
_COSTS, _OPTIONS, _LIMITS = (_DEFAULTS["costs"], _DEFAULTS["coordination"],
                             _DEFAULTS["limits"])
SPEC: dict[str, dict[str, Key]] = {
    "": {
        "name": Key("string", "", "-", "the study's name (default: the grid's)"),
        "seed": Key("integer", 0, "-", "seed of every random draw (devices, EV sessions, "
                                       "shapes, forecast errors)", low=0),
    },
    "grid": {
        "simbench": Key("string", None, "-", "a SimBench code, e.g. 1-LV-rural2--2-sw (its own "
                                             "load profiles are used)"),
        "pandapower": Key("path", None, "-", "a pandapower net saved with pp.to_json (radial; "
                                             "its loads are the households)"),
    },
    "time": {
        "day": Key("date", None, "YYYY-MM-DD", "the day to run (default: the worst winter day of "
                                               "the year scan)"),
        "start_hour": Key(N, 8.0, "h", "window start, hour of the day", low=0, high=23.75),
        "steps": Key("integer", 96, "steps", "window length", low=1),
        "step_minutes": Key("integer", 15, "min", "step length (15 only)", low=15, high=15),
    },
    "profiles": {
        "load_p": Key("path", None, "kW", "CSV or Parquet: a time column, then one column per "
                                          "pandapower load index (required with "
                                          "grid.pandapower; with grid.simbench it replaces "
                                          "SimBench's load profiles)"),
        "load_q": Key("path", None, "kvar", "the same for reactive power (default: each load's "
                                            "own power factor)"),
    },
    "devices": {
        "table": Key("path", None, "-", "per-household devices (CSV/Parquet: household, pv_kwp, "
                                        "pv_kva, ev_kw, hp_kw, tank_l); replaces the "
                                        "penetrations"),
    },
    "devices.pv": {
        "penetration": Key(N, 1.0, "share", "households with PV", low=0, high=1),
        "kwp": Key(N, _P.pv_kw, "kWp", "installed PV per household", positive=True),
        "inverter_kva": Key(N, _P.pv_s_kva, "kVA", "inverter rating", positive=True),
        "pf_min": Key(N, _P.pv_pf_min, "-", "minimum power factor", positive=True, high=1),
    },
    "devices.ev": {
        "penetration": Key(N, 1.0, "share", "households with an EV", low=0, high=1),
        "charger_kw": Key(N, _P.ev_s_kva, "kW", "charger rating (230 V x 16 A)", positive=True),
        "pf_min": Key(N, _P.ev_pf_min, "-", "minimum power factor", positive=True, high=1),
        "need_kwh_per_day": Key(N, _P.ev_need_kwh_per_day, "kWh", "grid-side energy per day (Monte Carlo "
                                               "sessions)", low=0),
        "efficiency": Key(N, _P.ev_efficiency, "-", "battery energy / grid energy", positive=True, high=1),
        "arrival_mean_h": Key(N, _P.ev_arrival_mean_h, "h", "mean arrival, hour of the day (Monte Carlo)",
                              low=0, high=24),
        "arrival_std_h": Key(N, _P.ev_arrival_std_h, "h", "its standard deviation", low=0),
    },
    "devices.hp": {
        "penetration": Key(N, 1.0, "share", "households with a heat pump", low=0, high=1),
        "annual_heat_kwh": Key(N, _P.hp_annual_heat_kwh, "kWh_th", "yearly heat per household", positive=True),
        "cop": Key(N, _P.hp_cop, "-", "coefficient of performance", positive=True),
        "oversize": Key(N, _P.hp_oversize, "-", "rated electrical power / peak of its schedule",
                        positive=True),
        "pf": Key(N, _P.hp_pf, "-", "power factor (lagging)", positive=True, high=1),
        "tank_band_degc": Key(N, _P.tank_band_degc, "degC", "allowed tank deviation either way",
                              positive=True),
    },
    "ev_sessions": {
        "table": Key("path", None, "-", "EV sessions (CSV/Parquet: household, arrival, "
                                        "departure, energy_kwh[, soc_at_arrival, battery_kwh]); "
                                        "default: the Monte Carlo of devices.ev"),
    },
    "limits": {
        "v_min_pu": Key(N, _LIMITS["v_min_pu"], "pu", "lower voltage limit", positive=True),
        "v_max_pu": Key(N, _LIMITS["v_max_pu"], "pu", "upper voltage limit", positive=True),
        "loading_max_percent": Key(N, _LIMITS["loading_max_percent"], "%",
                                   "branch loading limit", positive=True),
    },
    "costs": {
        "c_loss": Key(N, _COSTS["c_loss"], "EUR/MWh", "losses", low=0),
        "c_pv": Key(N, _COSTS["c_pv"], "EUR/MWh", "PV curtailment", low=0),
        "c0_ev": Key(N, _COSTS["c0_ev"], "EUR/MWh", "EV curtailment scale c0", low=0),
        "c_hp_min": Key(N, _COSTS["c_hp_min"], "EUR/MWh", "HP regulation floor", low=0),
        "c_hp_slope": Key(N, _COSTS["c_hp_slope"], "EUR/MWh", "HP regulation slope", low=0),
    },
    "coordination": {
        "warm_start": Key("bool", True, "-", "start each solve from the previous coordinated "
                                             "step's solver point"),
        "max_recheck_rounds": Key("integer", _OPTIONS["max_recheck_rounds"], "-", "re-solves after the first", low=0,
                                  high=100),
        "tol": Key(N, _OPTIONS["tol"], "-", "Ipopt tolerance", positive=True),
        "max_iter": Key("integer", _OPTIONS["max_iter"], "-", "Ipopt iteration cap", low=1),
        "linear_solver": Key("string", _OPTIONS["linear_solver"], "-", "ldl or mumps", choices=("ldl", "mumps")),
        "reduce_chains": Key("bool", _OPTIONS["reduce_chains"], "-", "model chains of lines "
                             "without households or line charging as one line (exact; the "
                             "re-check runs on the full grid)"),
        "cone_form": Key("string", _OPTIONS["cone_form"], "-", "product or convex: how the "
                         "relaxation's cone row is written (same optimum)",
                         choices=("product", "convex")),
        "mehrotra": Key("bool", _OPTIONS["mehrotra"], "-", "balanced grids: Ipopt's "
                        "Mehrotra predictor-corrector (a solve it does not finish is repeated "
                        "with the line search); false: the line search only"),
        "linear_bias_correction": Key("bool", _OPTIONS["linear_bias_correction"], "-",
                                      "three-phase grids: correct the bounds the schedules "
                                      "violate by the linear model's error at the schedules "
                                      "before the first solve"),
        "slack_penalty": Key(N, _OPTIONS["slack_penalty"], "-", "soft-limit penalty, multiple of the largest device "
                                          "cost", positive=True),
    },
    "forecast": {
        "method": Key("string", "perfect", "-", "perfect, noisy or persistence",
                      choices=("perfect", "noisy", "persistence")),
        "error": Key(N, 0.0, "share", "noisy: relative standard deviation of the error", low=0),
        "seed": Key("integer", None, "-", "seed of the forecast errors (default: seed)", low=0),
    },
    "margin": {
        "vm_pu": Key(N, 0.0, "pu", "the coordination aims this far inside each voltage limit",
                     low=0),
        "loading_percent": Key(N, 0.0, "%", "and this far below the loading limit", low=0),
    },
    "three_phase": {
        "phasing": Key("string", None, "-", "deal households and devices to phases and study "
                       "the three-phase grid: round_robin (a, b, c, a, ... in case order) or "
                       "random (uniform, seeded); default: the balanced grid",
                       choices=("round_robin", "random")),
        "seed": Key("integer", None, "-", "seed of the random phasing (default: seed)", low=0),
        "decision": Key("string", "unbalanced", "-", "the model the coordination decides on: "
                        "unbalanced, or balanced (its set-points are still judged in three "
                        "phases)", choices=("unbalanced", "balanced")),
        "devices": Key("string", "household", "-", "single-phase devices on their household's "
                       "phase, or independent: dealt phases of their own",
                       choices=("household", "independent")),
        "ev_three_phase": Key("bool", False, "-", "three-phase EV chargers (11 kW wallboxes); "
                              "default single-phase"),
        "pv_three_phase": Key("bool", False, "-", "three-phase PV inverters; default "
                              "single-phase"),
        "hp_three_phase": Key("bool", True, "-", "three-phase heat pumps (false: "
                              "single-phase)"),
    },
    "output": {
        "folder": Key("path", "out/study", "-", "result folder (replaced whole at the end)"),
        "figures": Key("bool", True, "-", "write the PNG figures"),
        "parquet": Key("bool", True, "-", "write Parquet tables beside the CSV ones"),
    },
}


def read_study(path):
    """The Study of study file ``path`` (InputError naming the key for any problem)."""
    from dercoord.study import file_sha256

    path = Path(path)
    if not path.is_file():
        raise input_error(str(path), "no such study file")
    raw = _load_toml(path)
    values = _checked(raw)
    study = _study_of(values, path.parent)
    study.source = {"file": str(path), "sha256": file_sha256(path)}
    return study


def output_options(path) -> dict:
    """The study file's [output] section with its defaults (folder resolved against the file)."""
    path = Path(path)
    values = _checked(_load_toml(path))
    out = values["output"]
    return {"folder": _resolve(out["folder"], path.parent), "figures": out["figures"],
            "parquet": out["parquet"]}


def _load_toml(path: Path) -> dict:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.9 / 3.10
        import tomli as tomllib
    try:
        with path.open("rb") as stream:
            return tomllib.load(stream)
    except tomllib.TOMLDecodeError as exc:
        raise input_error(str(path), f"not a valid TOML file: {exc}") from None
    except UnicodeDecodeError:
        raise input_error(str(path), "not UTF-8 text") from None


def _checked(raw: dict) -> dict:
    """Every section with every key: the file's value (checked) or the default."""
    out = {section: {} for section in SPEC}
    _check_tables(raw, "")
    for section, keys in SPEC.items():
        table = _table_at(raw, section)
        for name, value in table.items():
            sub = _path(section, name)
            if sub in SPEC:
                if not isinstance(value, dict):
                    raise input_error(sub, f"must be a table ([{sub}])")
                continue
            if name not in keys:
                raise input_error(sub, "unknown key")
        for name, key in keys.items():
            out[section][name] = (_value(table[name], key, _path(section, name))
                                  if name in table else key.default)
    grid = out["grid"]
    if (grid["simbench"] is None) == (grid["pandapower"] is None):
        raise input_error("grid", "give exactly one of simbench = \"<code>\" or "
                                 "pandapower = \"<file>\"")
    if grid["pandapower"] is not None and out["profiles"]["load_p"] is None:
        raise input_error("profiles.load_p", "required with grid.pandapower (the households' "
                                            "base loads)")
    if out["limits"]["v_min_pu"] >= out["limits"]["v_max_pu"]:
        raise input_error("limits.v_min_pu", "must be below limits.v_max_pu")
    three = _table_at(raw, "three_phase")
    if three and out["three_phase"]["phasing"] is None:
        raise input_error(f"three_phase.{next(iter(three))}", "needs three_phase.phasing "
                                                             "(round_robin or random)")
    return out


def _check_tables(raw: dict, prefix: str) -> None:
    """Unknown tables (sections) with their path."""
    for name, value in raw.items():
        path = f"{prefix}.{name}" if prefix else name
        if isinstance(value, dict):
            if path not in SPEC:
                raise input_error(path, "unknown section")
            _check_tables(value, path)


def _table_at(raw: dict, section: str) -> dict:
    table = raw
    for part in [p for p in section.split(".") if p]:
        table = table.get(part, {})
        if not isinstance(table, dict):
            raise input_error(section, "must be a table ([section])")
    return table


def _path(section: str, name: str) -> str:
    return f"{section}.{name}" if section else name


def _value(value, key: Key, path: str):
    kind = key.kind
    if kind == "bool":
        if not isinstance(value, bool):
            raise input_error(path, f"must be true or false, got {value!r}")
        return value
    if kind in ("string", "path", "date"):
        if not isinstance(value, str) or not value.strip():
            raise input_error(path, f"must be a non-empty string, got {value!r}")
        if key.choices and value not in key.choices:
            raise input_error(path, f"must be one of {', '.join(key.choices)}, got {value!r}")
        if kind == "date":
            try:
                pd.Timestamp(value)
            except (ValueError, TypeError):
                raise input_error(path, f"not a date (YYYY-MM-DD): {value!r}") from None
        return value
    if kind == "integer" and (isinstance(value, bool) or not isinstance(value, int)):
        raise input_error(path, f"must be an integer, got {value!r}")
    if kind == "number" and (isinstance(value, bool) or not isinstance(value, (int, float))):
        raise input_error(path, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise input_error(path, "must be finite")
    if key.positive and not value > 0:
        raise input_error(path, f"must be > 0 ({key.unit}), got {value!r}")
    if key.low is not None and value < key.low:
        raise input_error(path, f"must be >= {key.low:g} ({key.unit}), got {value!r}")
    if key.high is not None and value > key.high:
        raise input_error(path, f"must be <= {key.high:g} ({key.unit}), got {value!r}")
    return value


def _resolve(value: str | None, base: Path) -> Path | None:
    if value is None:
        return None
    path = Path(value).expanduser()
    return path if path.is_absolute() else Path(os.path.normpath(base / path))


def read_table(path: Path, what: str, index_col=None) -> pd.DataFrame:
    """A CSV or Parquet table (by suffix); InputError naming ``what`` if it cannot be read."""
    if not path.is_file():
        raise input_error(what, f"no such file: {path}")
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            frame = pd.read_parquet(path)
            return frame.set_index(index_col) if index_col else frame
        return pd.read_csv(path, index_col=index_col)
    except (ValueError, OSError, KeyError, pd.errors.ParserError) as exc:
        raise input_error(what, f"cannot read {path}: {exc}") from None


def read_profile(path: Path, what: str) -> pd.DataFrame:
    """A profile table: a time column (the first), then one column per load index."""
    frame = read_table(path, what)
    if frame.shape[1] < 2:
        raise input_error(what, f"{path}: needs a time column and one column per load")
    time_column = frame.columns[0]
    try:
        index = pd.DatetimeIndex(pd.to_datetime(frame[time_column]))
    except (ValueError, TypeError) as exc:
        raise input_error(f"{what}.{time_column}", f"not a time column: {exc}") from None
    if len(index) > 1 and not (index[1:] - index[:-1] == pd.Timedelta(minutes=15)).all():
        raise input_error(f"{what}.{time_column}", "must be regular 15-minute steps")
    values = frame.drop(columns=[time_column])
    try:
        values.columns = [int(c) for c in values.columns]
    except ValueError:
        raise input_error(what, f"{path}: columns after the time must be pandapower load "
                               "indices (integers)") from None
    values = values.apply(pd.to_numeric, errors="coerce")
    bad = ~pd.DataFrame(values).apply(lambda c: c.map(math.isfinite)).to_numpy()
    if bad.any():
        row, col = (int(x[0]) for x in bad.nonzero())
        raise input_error(f"{what}[{row}].{values.columns[col]}", "must be a finite number (kW)")
    values.index = index
    return values


def _study_of(values: dict, base: Path):
    import dataclasses

    from dercoord.forecast import ForecastModel
    from dercoord.scenario import DevicePlan, HouseholdProfiles, ScenarioParameters
    from dercoord.sessions import read_session_table
    from dercoord.study import Study

    seed = values[""]["seed"]
    pv, ev, hp = values["devices.pv"], values["devices.ev"], values["devices.hp"]
    params = dataclasses.replace(
        ScenarioParameters(seed=seed), pv_kw=pv["kwp"], pv_s_kva=pv["inverter_kva"],
        pv_pf_min=pv["pf_min"], ev_s_kva=ev["charger_kw"], ev_pf_min=ev["pf_min"],
        ev_need_kwh_per_day=ev["need_kwh_per_day"], ev_efficiency=ev["efficiency"],
        ev_arrival_mean_h=ev["arrival_mean_h"], ev_arrival_std_h=ev["arrival_std_h"],
        hp_annual_heat_kwh=hp["annual_heat_kwh"], hp_cop=hp["cop"], hp_oversize=hp["oversize"],
        hp_pf=hp["pf"], tank_band_degc=hp["tank_band_degc"])
    table_path = _resolve(values["devices"]["table"], base)
    table = (read_table(table_path, "devices.table", index_col="household")
             if table_path else None)
    devices = DevicePlan(pv=pv["penetration"], ev=ev["penetration"], hp=hp["penetration"],
                         table=table)
    sessions_path = _resolve(values["ev_sessions"]["table"], base)
    sessions = read_session_table(sessions_path) if sessions_path else None
    forecast = values["forecast"]
    model = ForecastModel(forecast["method"], forecast["error"],
                          seed if forecast["seed"] is None else forecast["seed"])
    coordination = {k: v for k, v in values["coordination"].items() if k != "warm_start"}
    time = values["time"]
    common = dict(devices=devices, ev_sessions=sessions, params=params,
                  limits=dict(values["limits"]), costs=dict(values["costs"]),
                  coordination=coordination, forecast=model,
                  margin_vm_pu=values["margin"]["vm_pu"],
                  margin_loading_percent=values["margin"]["loading_percent"],
                  day=time["day"], start_hour=float(time["start_hour"]), n_steps=time["steps"],
                  warm_start=values["coordination"]["warm_start"])
    common["three_phase"] = _three_phase_of(values["three_phase"])
    grid, profile_paths = values["grid"], values["profiles"]
    profiles = None
    if profile_paths["load_p"] is not None:
        load_p = read_profile(_resolve(profile_paths["load_p"], base), "profiles.load_p")
        q_path = _resolve(profile_paths["load_q"], base)
        load_q = read_profile(q_path, "profiles.load_q") if q_path else None
        profiles = HouseholdProfiles(load_p, load_q)
    if grid["simbench"] is not None:
        return Study.from_simbench(grid["simbench"], profiles=profiles, **common)
    net = _read_pandapower(_resolve(grid["pandapower"], base))
    name = values[""]["name"] or Path(grid["pandapower"]).stem
    return Study(grid=name, net=net, profiles=profiles, **common)


def _three_phase_of(values: dict):
    """The study's ThreePhase options ([three_phase]), or None for the balanced grid."""
    from dercoord.study import ThreePhase

    if values["phasing"] is None:
        return None
    return ThreePhase(phasing=values["phasing"], seed=values["seed"],
                      decision=values["decision"], devices=values["devices"],
                      ev="abc" if values["ev_three_phase"] else "single",
                      pv="abc" if values["pv_three_phase"] else "single",
                      hp="abc" if values["hp_three_phase"] else "single")


def _read_pandapower(path: Path):
    import pandapower as pp

    if not path.is_file():
        raise input_error("grid.pandapower", f"no such file: {path}")
    try:
        return pp.from_json(str(path))
    except Exception as exc:  # noqa: BLE001 -- pandapower raises many kinds; name the file
        raise input_error("grid.pandapower", f"cannot read {path} as a pandapower net: "
                                            f"{type(exc).__name__}: {exc}") from None
