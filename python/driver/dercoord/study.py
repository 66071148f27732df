"""Studies: your grid and your data, a year scan and a closed-loop window, with and without
coordination.

A :class:`Study` is a grid (a SimBench code or any radial pandapower net), a time axis and
base-load profiles, devices (PV, EV with sessions, heat pump with tank), limits, costs,
coordination options and a forecast model. :func:`simulate` runs the year scan (uncontrolled,
every profile step in one batched power flow), picks the window (the worst winter day by
default) and runs it in closed loop without and with coordination; :func:`write` writes the
result folder. The command line's ``dercoord simulate --study study.toml`` reads the same study
from a file (``docs/study_file.md``)::

    import dercoord
    study = dercoord.Study.from_simbench("1-LV-rural2--2-sw", costs={"c_pv": 300.0})
    result = dercoord.simulate(study)
    print(result.kpis)                       # KPI x (uncontrolled, controlled)
    result.households("controlled").head()   # one row per step and household
    dercoord.write(result, "out/my-study")
"""
from __future__ import annotations

import dataclasses
import datetime
import hashlib
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from dercoord.errors import input_error
from dercoord.forecast import ForecastModel, with_forecasts
from dercoord.loop import LoopOptions, LoopResult, run_window
from dercoord.scan import YearScan, Window, window_of_day, worst_winter_window, year_scan
from dercoord.scenario import (DEFAULT_GRID, DevicePlan, HouseholdProfiles, Scenario,
                               ScenarioParameters, build_scenario)

log = logging.getLogger("dercoord")

__all__ = ["Study", "StudyResult", "ThreePhase", "simulate", "write"]

#: What a study's grid model holds, in its summary and the command's output: the scan and the
#: closed loop model the study's devices, not the grid data's own.
DEVICE_MODELS = ("devices: the study's PV, EVs and heat pumps (SimBench's own device loads, "
                 "sgens and storages are out of service)")


@dataclass
class ThreePhase:
    """A study on the three-phase grid: households and devices dealt to phases
    (:func:`dercoord.assign_phases`), the year scan and both closed-loop runs judged in the
    unbalanced power flow, the coordination deciding on the unbalanced grid (``decision``
    "unbalanced") or with the balanced model ("balanced")."""

    phasing: str = "round_robin"         # "round_robin" or "random"
    seed: int | None = None              # of "random" (None: the study's seed)
    decision: str = "unbalanced"         # "unbalanced" or "balanced"
    devices: str = "household"           # single-phase devices on the household's phase, or
    #                                      "independent": dealt phases of their own
    ev: str = "single"                   # "single" (3.7 kW) or "abc" (11 kW wallboxes)
    pv: str = "single"                   # "single" or "abc"
    hp: str = "abc"                      # "abc" or "single"

    def phased_case(self, scenario: Scenario) -> dict:
        """The scenario's case dict with the phases."""
        from dercoord.phasing import assign_phases

        seed = scenario.params.seed if self.seed is None else self.seed
        return assign_phases(scenario.case, method=self.phasing, seed=seed,
                             devices=self.devices, ev=self.ev, pv=self.pv, hp=self.hp)


#: ThreePhase's fields, their study-file keys and allowed values.
THREE_PHASE_CHOICES = {"phasing": ("round_robin", "random"), "decision": ("unbalanced", "balanced"),
                       "devices": ("household", "independent"), "ev": ("single", "abc"),
                       "pv": ("single", "abc"), "hp": ("abc", "single")}


@dataclass
class Study:
    """Everything one study needs; every field has a working default (the paper's case study
    on the default SimBench grid). Units: kW, kvar, pu, percent, EUR/MWh, hours."""

    grid: str = DEFAULT_GRID             # a SimBench code, or the name of ``net``
    net: object = None                   # a pandapower net (None: the SimBench grid ``grid``)
    profiles: HouseholdProfiles | None = None  # base loads (None: SimBench's own profiles)
    devices: DevicePlan = field(default_factory=DevicePlan)
    ev_sessions: pd.DataFrame | None = None    # the user's sessions (None: Monte Carlo)
    params: ScenarioParameters = field(default_factory=ScenarioParameters)
    limits: dict | None = None           # v_min_pu, v_max_pu, loading_max_percent
    costs: dict | None = None            # c_loss, c_pv, c0_ev, c_hp_min, c_hp_slope (EUR/MWh)
    coordination: dict = field(default_factory=dict)  # options of the real-time step
    forecast: ForecastModel = field(default_factory=ForecastModel)
    margin_vm_pu: float = 0.0            # the coordination aims this far inside the limits
    margin_loading_percent: float = 0.0
    day: str | None = None               # YYYY-MM-DD (None: the worst winter day of the scan)
    start_hour: float = 8.0              # window start, hour of the day
    n_steps: int = 96                    # window length (15-minute steps)
    warm_start: bool = True              # each coordinated step starts from the previous one
    three_phase: ThreePhase | None = None  # None: the balanced grid
    cache_dir: str | None = None         # pickle cache for SimBench nets
    source: dict = field(default_factory=dict)  # where the study came from (file, sha256)

    @classmethod
    def from_simbench(cls, code: str = DEFAULT_GRID, **fields) -> "Study":
        """The case study on SimBench grid ``code`` (its own profiles), with any field changed."""
        return cls(grid=code, **fields)

    @classmethod
    def from_pandapower(cls, net, load_p_kw: pd.DataFrame, load_q_kvar: pd.DataFrame | None = None,
                        name: str = "pandapower grid", **fields) -> "Study":
        """A study on any radial pandapower net (``pp.from_json`` included) with the user's base
        loads: ``load_p_kw`` is steps x loads (a 15-minute DatetimeIndex; one column per
        pandapower load index, kW), ``load_q_kvar`` likewise (default: each load's own power
        factor). PV and heat-pump shapes come from SimBench (docs/study_file.md)."""
        return cls(grid=name, net=net, profiles=HouseholdProfiles(load_p_kw, load_q_kvar),
                   **fields)

    @classmethod
    def from_toml(cls, path) -> "Study":
        """The study of a study file (docs/study_file.md); paths in it are relative to it."""
        from dercoord.study_file import read_study

        return read_study(path)

    def scenario(self) -> Scenario:
        """The study's scenario: grid, households with their devices, profiles, forecasts."""
        check_study(self)
        scenario = build_scenario(self.grid, self.params, net=self.net, cache_dir=self.cache_dir,
                                  limits=self.limits, devices=self.devices, costs=self.costs,
                                  profiles=self.profiles)
        scenario = with_forecasts(scenario, self.forecast)
        if self.ev_sessions is not None:
            scenario = dataclasses.replace(scenario, ev_session_table=self.ev_sessions)
        return scenario

    def loop_options(self, control: bool, progress: bool, phased_case: dict | None = None
                     ) -> LoopOptions:
        decision = self.three_phase.decision if phased_case is not None else None
        return LoopOptions(control=control, coordination=dict(self.coordination),
                           progress=progress and control, warm_start=self.warm_start,
                           margin_vm_pu=self.margin_vm_pu,
                           margin_loading_percent=self.margin_loading_percent,
                           phased_case=phased_case, decision=decision)


def check_study(study: Study) -> None:
    """Refuse what cannot run, naming the field, before any work starts."""
    if not isinstance(study.n_steps, (int, np.integer)) or study.n_steps < 1:
        raise input_error("time.steps", f"must be an integer >= 1, got {study.n_steps!r}")
    if not (0.0 <= study.start_hour < 24.0):
        raise input_error("time.start_hour", f"must be within [0, 24), got {study.start_hour!r}")
    if study.day is not None:
        try:
            pd.Timestamp(study.day)
        except (ValueError, TypeError):
            raise input_error("time.day", f"not a date (YYYY-MM-DD): {study.day!r}") from None
    for name, value in (("margin.vm_pu", study.margin_vm_pu),
                        ("margin.loading_percent", study.margin_loading_percent)):
        if not (np.isfinite(value) and value >= 0.0):
            raise input_error(name, f"must be finite and >= 0, got {value!r}")
    if study.params.step_h != 0.25:
        raise input_error("time.step_minutes", "only 15-minute steps are supported")
    for share in ("pv", "ev", "hp"):
        value = getattr(study.devices, share)
        if not (0.0 <= value <= 1.0):
            raise input_error(f"devices.{share}.penetration", f"must be within [0, 1], got {value!r}")
    if study.three_phase is not None:
        _check_three_phase(study.three_phase)


def _check_three_phase(options: ThreePhase) -> None:
    for name, allowed in THREE_PHASE_CHOICES.items():
        value = getattr(options, name)
        if value not in allowed:
            raise input_error(f"three_phase.{name}", f"must be one of {', '.join(allowed)}, "
                                                    f"got {value!r}")
    seed = options.seed
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))
                             or seed < 0):
        raise input_error("three_phase.seed", f"must be an integer >= 0, got {seed!r}")


@dataclass
class StudyResult:
    """What :func:`simulate` produced; frames are pandas, units in the column names."""

    study: Study
    scenario: Scenario
    scan: YearScan
    window: Window
    uncontrolled: LoopResult
    controlled: LoopResult
    timings_s: dict
    started_at: str
    finished_at: str
    validation: dict | None = None

    def run(self, which: str) -> LoopResult:
        if which not in ("uncontrolled", "controlled"):
            raise input_error("run", f"must be 'uncontrolled' or 'controlled', got {which!r}")
        return getattr(self, which)

    @property
    def kpis(self) -> pd.DataFrame:
        """The KPI table: one row per KPI, columns uncontrolled / controlled."""
        from dercoord.kpis import kpi_table

        rows = kpi_table(self.uncontrolled, self.controlled)
        return pd.DataFrame([(u, c) for _, u, c in rows], index=[name.strip() for name, _, _ in rows],
                            columns=["uncontrolled", "controlled"])

    @property
    def any_violation(self) -> bool:
        """Whether the uncontrolled window violates a limit at all (else nothing to control)."""
        from dercoord.kpis import grid_kpis

        return grid_kpis(self.uncontrolled)["violating_steps"] > 0

    def steps(self, which: str = "controlled") -> pd.DataFrame:
        """One row per step: statuses, grid state at the schedules and as implemented, timings."""
        return self.run(which).steps

    def households(self, which: str = "controlled") -> pd.DataFrame:
        """One row per step and household: id, name, node, pandapower load index, forecasts,
        actuals, schedules, set-points (kW / kvar, rounded to the solver's accuracy) and states."""
        from dercoord.results import households_frame

        return households_frame(self.run(which))

    def branches(self, which: str = "controlled") -> pd.DataFrame:
        """Loading per step (rows) and branch (columns ``line <id>`` / ``trafo <id>``; on a
        three-phase grid per conductor, ``line <id> a``), percent."""
        from dercoord.results import loading_frame

        return loading_frame(self.run(which))

    def voltages(self, which: str = "controlled") -> pd.DataFrame:
        """Voltage per step (rows) and node id (columns; on a three-phase grid per node and
        phase, ``<id> a``), pu, of the implemented power flow."""
        from dercoord.results import voltage_frame

        return voltage_frame(self.run(which))

    def summary(self) -> dict:
        """summary.json: KPIs of both runs, window, limits, parameters, timings, the year scan,
        the dercoord version, the study file and its sha256, start and end times."""
        from dercoord.results import summary_dict

        return summary_dict(self.uncontrolled, self.controlled, self.summary_extra())

    def summary_extra(self) -> dict:
        from dercoord import __version__

        extra = {"dercoord_version": __version__, "study": self.study.source or None,
                 "started_at": self.started_at, "finished_at": self.finished_at,
                 "any_violation_uncontrolled": self.any_violation,
                 "device_models": DEVICE_MODELS,
                 "forecast": dataclasses.asdict(self.study.forecast),
                 "margin": {"vm_pu": self.study.margin_vm_pu,
                            "loading_percent": self.study.margin_loading_percent},
                 "timings_s": self.timings_s, "year_scan": _scan_summary(self.scan),
                 "three_phase": _three_phase_summary(self.controlled)}
        if self.validation is not None:
            extra["validation_pandapower"] = self.validation
        return extra


def _three_phase_summary(run: LoopResult) -> dict | None:
    """The phasing of a three-phase study (method, seed, counts per phase) and its decision."""
    if not run.three_phase:
        return None
    return {"decision": run.decision, "phasing": run.phased_case["meta"].get("phasing")}


def _scan_summary(scan: YearScan) -> dict:
    steps = scan.steps
    return {"steps": len(steps), "violating_steps": int((steps["n_violations"] > 0).sum()),
            "min_vm_pu": float(steps["min_vm_pu"].min()),
            "max_loading_percent": float(steps["max_loading_percent"].max()),
            "seconds_power_flow": scan.seconds_power_flow, "seconds_total": scan.seconds_total}


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def choose_window(study: Study, scan: YearScan, scenario: Scenario) -> Window:
    """The study's day, or the worst winter day of the scan (the worst day of the profiles when
    they hold no winter day)."""
    if study.day is not None:
        return window_of_day(scenario, study.day, study.start_hour, study.n_steps)
    try:
        window = worst_winter_window(scan, scenario, study.start_hour)
    except ValueError:
        log.info("the profiles hold no full winter day: the worst day of the profiles is used")
        window = worst_winter_window(scan, scenario, study.start_hour,
                                     months=tuple(range(1, 13)))
    return Window(window.start_step, study.n_steps)


def simulate(study: Study | None = None, *, progress: bool = True,
             validate: bool = False) -> StudyResult:
    """Scenario, year scan, the window without and with coordination. ``validate`` re-runs the
    controlled window in pandapower and reports the largest difference."""
    study = study or Study()
    if validate and study.three_phase is not None:
        raise input_error("validate", "the pandapower re-run checks the balanced power flow; "
                                      "a three-phase study has no such re-run")
    started_at, started = _now(), time.perf_counter()
    timings = {}
    log.info("building the scenario on %s", study.grid)
    scenario = study.scenario()
    timings["scenario_s"] = time.perf_counter() - started
    phased = study.three_phase.phased_case(scenario) if study.three_phase else None
    log.info("year scan: %d steps, %d households%s", scenario.n_steps, scenario.n_households,
             ", three-phase" if phased else "")
    scan, _ = year_scan(scenario, study.start_hour, phased_case=phased)
    timings["year_scan_s"], timings["year_scan_power_flow_s"] = (scan.seconds_total,
                                                                 scan.seconds_power_flow)
    window = choose_window(study, scan, scenario)
    if window.start_step + window.n_steps > scenario.n_steps:
        raise input_error("time.steps", f"the window of {window.n_steps} steps from "
                                       f"{scenario.time_index[window.start_step]} runs past "
                                       "the profiles' end")
    log.info("closed loop from %s, %d steps", scenario.time_index[window.start_step],
             window.n_steps)
    uncontrolled = run_window(scenario, window, study.loop_options(False, progress, phased))
    controlled = run_window(scenario, window, study.loop_options(True, progress, phased))
    timings["loop_uncontrolled_s"] = uncontrolled.seconds_total
    timings["loop_controlled_s"] = controlled.seconds_total
    validation = None
    if validate:
        from dercoord.validate import validate_with_pandapower

        validation = validate_with_pandapower(controlled)
    timings["total_s"] = time.perf_counter() - started
    return StudyResult(study, scenario, scan, window, uncontrolled, controlled, timings,
                       started_at, _now(), validation)


def write(result: StudyResult, out_dir, *, figures: bool = True, parquet: bool = True
          ) -> list[Path]:
    """Write the result folder (docs/scenario.md, "Outputs"): CSV and Parquet tables,
    ``summary.json``, figures; all together or not at all (results.write_folder): an existing
    ``out_dir`` is replaced whole, never mixed with an older run, and an interrupted write
    leaves it as it was."""
    from dercoord.results import write_folder

    return write_folder(out_dir, lambda folder: _write_into(result, folder, figures, parquet))


def _write_into(result: StudyResult, folder: Path, figures: bool, parquet: bool) -> list[Path]:
    from dercoord.results import write_results

    written = write_results(result.uncontrolled, result.controlled, folder,
                            extra=result.summary_extra(), parquet=parquet)
    if figures:
        from dercoord.plots import write_figures

        written += write_figures(result.uncontrolled, result.controlled, folder / "figures")
    return written


def file_sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
