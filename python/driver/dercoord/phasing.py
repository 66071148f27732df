"""Phase assignment: a balanced case (SimBench, the pandapower importer, ``build_scenario``)
made three-phase by connecting each household and its devices to phases.

SimBench and most LV grid data give no phase for a household; the unbalanced power flow needs
one. ``assign_phases(case, method=..., seed=...)`` returns a copy of the case dict with
``"phase_model": "unbalanced"`` and ``phase`` set on every household and device
(docs/case_format.md, "Three-phase (unbalanced) cases"):

- the household's **base load** gets ``"a"``, ``"b"`` or ``"c"``: ``"round_robin"`` deals the
  phases a, b, c, a, ... to the households in case order (starting at ``start``), so the counts
  differ by at most one; ``"random"`` draws each phase uniformly and independently with ``seed``
  (``numpy.random.default_rng``);
- **single-phase devices** (PV, EV unless three-phase) are on the household's phase
  (``devices="household"``, a single-phase house connection), or get phases of their own
  (``devices="independent"``: a separate round robin, or separate draws, per device kind, so that
  the EVs among themselves are spread evenly);
- **EV chargers** are single-phase by default (``ev="single"``, 3.7 kW) or three-phase
  (``ev="abc"``, 11 kW wallboxes); **heat pumps** are three-phase by default (``hp="abc"``) or
  single-phase (``hp="single"``); **PV** single-phase (``pv="single"``) or three-phase
  (``pv="abc"``).

The choices are recorded in ``case["meta"]["phasing"]`` (method, seed, counts per phase of base
loads and devices). Phases already in the case are replaced.
"""
from __future__ import annotations

import copy
import json

import numpy as np

from dercoord.errors import InputError

__all__ = ["METHODS", "assign_phases", "phase_counts"]

METHODS = ("round_robin", "random")
_PHASES = ("a", "b", "c")
_DEVICES = ("pv", "ev", "hp")


def _as_dict(case) -> dict:
    if isinstance(case, dict):
        return copy.deepcopy(case)
    to_json = getattr(case, "to_json", None)
    if to_json is None:
        raise TypeError(f"assign_phases: expected a case dict or a dercoord.Case, got "
                        f"{type(case).__name__}")
    return json.loads(to_json())


def _choice(name: str, value, allowed: tuple) -> str:
    if value not in allowed:
        raise InputError(f"assign_phases: {name} must be one of "
                         f"{', '.join(repr(a) for a in allowed)}, got {value!r}")
    return value


class _Dealer:
    """Phases one after the other: round robin from ``start``, or uniform draws."""

    def __init__(self, method: str, rng: np.random.Generator, start: int):
        self.method, self.rng, self.next = method, rng, start

    def __call__(self) -> str:
        if self.method == "random":
            return _PHASES[int(self.rng.integers(0, 3))]
        phase = _PHASES[self.next % 3]
        self.next += 1
        return phase


def assign_phases(case, *, method: str = "round_robin", seed: int | None = 0,
                  start: str = "a", devices: str = "household", pv: str = "single",
                  ev: str = "single", hp: str = "abc") -> dict:
    """Connect every household and device of ``case`` to phases (see the module docstring).

    Parameters
    ----------
    case : dict or dercoord.Case
        A case (balanced or not); it is not modified.
    method : {"round_robin", "random"}
    seed : int, optional
        Seed of the random draws (``method="random"``); the same seed gives the same phases.
    start : {"a", "b", "c"}
        The first phase of the round robin.
    devices : {"household", "independent"}
        Single-phase devices on their household's phase, or dealt phases of their own.
    pv, ev : {"single", "abc"}
        Single-phase (default) or three-phase PV systems / EV chargers.
    hp : {"abc", "single"}
        Three-phase (default) or single-phase heat pumps.

    Returns
    -------
    dict
        The case dict with ``"phase_model": "unbalanced"`` and the phases.
    """
    _choice("method", method, METHODS)
    _choice("start", start, _PHASES)
    _choice("devices", devices, ("household", "independent"))
    kinds = {"pv": _choice("pv", pv, ("single", "abc")), "ev": _choice("ev", ev, ("single", "abc")),
             "hp": _choice("hp", hp, ("abc", "single"))}
    if method == "random" and (seed is None or isinstance(seed, bool)
                               or not isinstance(seed, (int, np.integer))):
        raise InputError(f"assign_phases: seed must be an integer for method 'random' (the same "
                         f"seed gives the same phases), got {seed!r}")
    data = _as_dict(case)
    households = data.get("households", [])
    rng = np.random.default_rng(seed)
    first = _PHASES.index(start)
    base = _Dealer(method, rng, first)
    own = {kind: _Dealer(method, rng, first) for kind in _DEVICES}
    for household in households:
        phase = base()
        household["phase"] = phase
        for kind in _DEVICES:
            if kind not in household:
                continue
            if kinds[kind] == "abc":
                household[kind]["phase"] = "abc"
            elif devices == "household":
                household[kind]["phase"] = phase
            else:
                household[kind]["phase"] = own[kind]()
    data["phase_model"] = "unbalanced"
    meta = data.setdefault("meta", {})
    meta["phasing"] = {"method": method, "seed": None if method == "round_robin" else int(seed),
                       "start": start, "devices": devices, "pv": pv, "ev": ev, "hp": hp,
                       "counts": phase_counts(data)}
    return data


def phase_counts(case) -> dict:
    """{"load" | "pv" | "ev" | "hp": {"a": n, "b": n, "c": n, "abc": n}}: how many base loads
    and devices are on each phase (the format's defaults applied)."""
    data = case if isinstance(case, dict) else _as_dict(case)
    counts = {kind: {p: 0 for p in _PHASES + ("abc",)} for kind in ("load",) + _DEVICES}
    for household in data.get("households", []):
        phase = household.get("phase", "abc")
        counts["load"][phase] += 1
        for kind in _DEVICES:
            if kind in household:
                counts[kind][household[kind].get("phase", phase)] += 1
    return counts
