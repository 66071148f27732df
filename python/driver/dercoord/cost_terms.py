"""The paper's cost terms (model.md section 4), EUR/MWh.

Thin wrappers over the C++ formulas (``dercoord._core``): one implementation, two entry points
(the engine uses them inside ``run_step``; the driver and the plots use these).
"""
from __future__ import annotations

from dercoord import _core

_DEFAULTS = {**_core.defaults()["costs"], "t_max": _core.defaults()["step"]["t_max"],
             "hp_temp_band_degc": _core.defaults()["heat_pump"]["temp_band_degc"]}
#: The case's defaults (EUR/MWh), read from the core.
C_LOSS_EUR_PER_MWH = _DEFAULTS["c_loss"]
C_PV_EUR_PER_MWH = _DEFAULTS["c_pv"]


def cost_ev(soc: float, t: int, t_max: int = _DEFAULTS["t_max"],
            c0: float = _DEFAULTS["c0_ev"]) -> float:
    """EV curtailment cost ``c0 (1 - soc) / (t_max - t + 1)`` (EUR/MWh).

    ``soc`` is clipped to [0, 1]; the denominator is kept >= 1 (a step at or after departure
    carries the full remaining weight).

    >>> cost_ev(0.25, 1)
    11.25
    """
    return _core.cost_ev(soc, t, t_max, c0)


def cost_hp(temp_dev_degc: float, band_degc: float = _DEFAULTS["hp_temp_band_degc"],
            c_min: float = _DEFAULTS["c_hp_min"],
            slope: float = _DEFAULTS["c_hp_slope"]) -> tuple[float, float]:
    """HP regulation costs ``(up, dn)`` (EUR/MWh).

    ``up = max(c_min, slope dT)``, ``dn = max(c_min, -slope dT)`` with the normalised tank
    deviation ``dT = temp_dev_degc / band_degc`` clipped to [-1, 1].

    >>> cost_hp(2.5)
    (75.0, 10.0)
    """
    return _core.cost_hp(temp_dev_degc, band_degc, c_min, slope)
