"""Forecasts that differ from what happens: the closed loop decides on the forecast and
implements on the actual (model.md section 7).

A :class:`ForecastModel` turns the actual per-household series of a scenario (base load p / q,
PV available power, heat-pump demand profile; steps x households) into the forecasts the
coordination sees:

- ``perfect``: forecast = actual (the paper's assumption; the default);
- ``noisy``: forecast = actual x (1 + error x N(0, 1)), one independent draw per household,
  step and series (seeded); PV and heat-pump forecasts are kept >= 0;
- ``persistence``: the forecast of step t is the actual of step t - 1 (the first step's own).

With ``error = 0`` the noisy forecast equals the actual exactly (x (1 + 0) is exact), so such
a run is the forecast-only run, bit for bit.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from dercoord.errors import input_error

#: The scenario's per-household series a forecast replaces: name -> kept >= 0.
SERIES = {"base_p_kw": False, "base_q_kvar": False, "pv_p_fore_kw": True,
          "hp_p_profile_kw": True}
METHODS = ("perfect", "noisy", "persistence")


@dataclass(frozen=True)
class ForecastModel:
    """How the forecasts the coordination decides on are made from the actual series."""

    method: str = "perfect"
    error: float = 0.0   # noisy: relative standard deviation (0.1 = 10 %)
    seed: int = 0

    def __post_init__(self):
        if self.method not in METHODS:
            raise input_error("forecast.method", f"must be one of {', '.join(METHODS)}, "
                                                f"got {self.method!r}")
        if not (np.isfinite(self.error) and self.error >= 0.0):
            raise input_error("forecast.error", f"must be finite and >= 0, got {self.error!r}")

    @property
    def is_perfect(self) -> bool:
        return self.method == "perfect"

    def forecast(self, name: str, actual: np.ndarray) -> np.ndarray:
        """The forecast of series ``name`` (one of SERIES) from its actual (steps x H)."""
        actual = np.asarray(actual, dtype=float)
        if self.method == "perfect":
            return actual
        if self.method == "persistence":
            out = np.empty_like(actual)
            out[1:], out[:1] = actual[:-1], actual[:1]
            return out
        index = list(SERIES).index(name)
        rng = np.random.default_rng([self.seed, 7, index])
        out = actual * (1.0 + self.error * rng.standard_normal(actual.shape))
        return np.maximum(out, 0.0) if SERIES[name] else out


def with_forecasts(scenario, model: ForecastModel):
    """The scenario deciding on ``model``'s forecasts of its series, which become its actuals
    (``scenario.actual``). A perfect model returns the scenario unchanged."""
    if model.is_perfect:
        return scenario
    actual = {name: getattr(scenario, name) for name in SERIES}
    forecasts = {name: model.forecast(name, values) for name, values in actual.items()}
    return dataclasses.replace(scenario, actual=actual, forecast_model=model, **forecasts)
