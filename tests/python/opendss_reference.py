"""OpenDSS reference solutions of an OpenDSS model (test-only; the IEEE European LV feeder).

``solve_opendss(master, minute)`` compiles the model with the OpenDSS engine
(``opendssdirect.py``), sets every load to its load shape's value at the 0-based point ``minute``
and solves one snapshot; it returns, per bus, the phase-to-ground voltage magnitudes of nodes 1,
2, 3 in pu of the bus's ``kVBase`` (OpenDSS's phase base, line-to-line base / sqrt(3)).

Two ways to set the time, which the tests check against each other:

- ``how="multipliers"`` (default): each load's kW/kvar are set to multiplier x kW/kvar in
  snapshot mode;
- ``how="yearly"``: OpenDSS's own time stepping: ``mode=yearly stepsize=1m number=1`` from
  ``minute`` minutes, which solves at point ``minute`` (OpenDSS increments the time before it
  solves, and its load shapes index point ``round(t / interval)`` with t in hours, 1-based).

``wide_load_limits=True`` sets every load's ``Vminpu``=0.5, ``Vlowpu``=0.1 and ``Vmaxpu``=1.5,
so that OpenDSS's constant-PQ load (model 1) stays constant power (with the defaults 0.95 / 1.05
of the load's ``kV`` it becomes a constant impedance, which dercoord's loads never do).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import opendssdirect as dss

#: The official IEEE European LV test feeder (OpenDSS files, BSD-3-Clause), shipped in examples/.
IEEE_EU_LV = str(Path(__file__).resolve().parents[2] / "examples" / "ieee_eu_lv_opendss"
                 / "Master.dss")


def compile_model(master: str = IEEE_EU_LV) -> None:
    dss.Text.Command("clear")
    dss.Text.Command(f'redirect "{master}"')


def solve_opendss(minute: int | None, master: str = IEEE_EU_LV, *, wide_load_limits: bool = True,
                  how: str = "multipliers", tolerance: float = 1e-10,
                  edits: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """{bus name (lower case): array([|V_a|, |V_b|, |V_c|]) in pu of the bus's kVBase}; NaN for
    a phase the bus lacks. ``minute`` None: the loads' own kW."""
    compile_model(master)
    dss.Text.Command(f"set tolerance={tolerance} maxiterations=100")
    for command in edits:  # e.g. "edit Transformer.tr1 ppm_antifloat=0"
        dss.Text.Command(command)
    if wide_load_limits:
        for name in dss.Loads.AllNames():
            dss.Text.Command(f"edit Load.{name} Vminpu=0.5 Vlowpu=0.1 Vmaxpu=1.5")
    if minute is not None and how == "multipliers":
        shapes = {}
        for name in dss.LoadShape.AllNames():
            dss.LoadShape.Name(name)
            shapes[name.lower()] = np.asarray(dss.LoadShape.PMult())
        for name in dss.Loads.AllNames():
            dss.Loads.Name(name)
            shape = dss.Loads.Yearly() or dss.Loads.Daily()
            mult = shapes[shape.lower()][minute]
            kw, kvar = dss.Loads.kW(), dss.Loads.kvar()
            dss.Loads.kW(kw * mult)
            dss.Loads.kvar(kvar * mult)
        dss.Text.Command("set mode=snapshot")
        dss.Text.Command("solve")
    elif minute is not None and how == "yearly":
        dss.Text.Command(f"set mode=yearly stepsize=1m number=1 hour=0 sec={60 * minute}")
        dss.Text.Command("solve")
    elif minute is not None:
        raise ValueError(how)
    else:
        dss.Text.Command("solve")
    assert dss.Solution.Converged()
    return bus_voltages_pu()


def bus_voltages_pu() -> dict[str, np.ndarray]:
    """{bus name (lower case): |V| per phase a, b, c in pu of the bus's kVBase} of the last
    solution; NaN for a phase the bus lacks."""
    return _per_phase(0)


def bus_angles_deg() -> dict[str, np.ndarray]:
    """Like ``bus_voltages_pu`` for the angles (deg) of the last solution."""
    return _per_phase(1)


def _per_phase(part: int) -> dict[str, np.ndarray]:
    """Magnitude (part 0) or angle (part 1) of ``Bus.puVmagAngle`` per phase of every bus."""
    out = {}
    for bus in dss.Circuit.AllBusNames():
        dss.Circuit.SetActiveBus(bus)
        values = np.full(3, np.nan)
        mag_ang = dss.Bus.puVmagAngle()
        for k, node in enumerate(dss.Bus.Nodes()):
            if 1 <= node <= 3:
                values[node - 1] = mag_ang[2 * k + part]
        out[bus.lower()] = values
    return out
