"""SimBench grids and their yearly profiles (35,136 quarter-hours of 2016), for dercoord.

- :func:`load_simbench` loads a grid (``simbench.get_simbench_net``, ~4-5 s from the CSV
  data), optionally through a pickle cache directory (~30 ms).
- :func:`absolute_profiles` is ``simbench.get_absolute_values`` (profiles times the elements'
  rated values, MW / Mvar, one column per element index), computed once per net.
- :func:`apply_profiles` writes one time step of them into ``net.load`` / ``net.sgen`` /
  ``net.storage`` (``p_mw``, ``q_mvar`` where a profile exists), as pandapower's time series
  does with ``ConstControl``.
- :func:`profile_injections` turns the profiles into per-node net injections of a case
  imported with :func:`dercoord.importers.pandapower.from_pandapower`, for all steps at once
  (one matrix product per quantity), ready for ``power_flow_batch``.

Signs: the result is the case's node injection (generation positive, kW / kvar):
``sgen - load - storage`` (pandapower's storage is positive when charging), each element's value
times its ``scaling``, exactly as the importer builds households.
"""
from __future__ import annotations

import hashlib
import os
import pickle
from pathlib import Path

import numpy as np
import pandas as pd

#: The 18 SimBench LV grids with switches (scenarios 0: today, 1: 2024, 2: 2034).
LV_GRID_CODES = tuple(f"1-LV-{grid}--{scenario}-sw"
                      for grid in ("rural1", "rural2", "rural3", "semiurb4", "semiurb5", "urban6")
                      for scenario in (0, 1, 2))

#: Element tables whose p / q the profiles drive, and the sign of their injection.
_INJECTION_SIGN = {"load": -1.0, "sgen": 1.0, "storage": -1.0}

def load_simbench(code: str, *, cache_dir: str | Path | None = None):
    """Load the SimBench grid ``code`` (e.g. ``"1-LV-rural1--2-sw"``) with its profiles.

    Parameters
    ----------
    code : str
        SimBench code.
    cache_dir : str or Path, optional
        If given, the net is pickled there on first load (keyed by code and the simbench and
        pandapower versions) and read back on later calls. Default: no cache. Pickles run code
        when read: use a directory only you write to.

    Returns
    -------
    pandapowerNet
    """
    import simbench

    if cache_dir is None:
        return simbench.get_simbench_net(code)
    path = cache_path(Path(cache_dir), code)
    if path.exists():
        with path.open("rb") as stream:
            return pickle.load(stream)
    net = simbench.get_simbench_net(code)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(f".{os.getpid()}.tmp")
    with temporary.open("wb") as stream:
        pickle.dump(net, stream, protocol=pickle.HIGHEST_PROTOCOL)
    temporary.replace(path)
    return net


def cache_path(cache_dir: str | Path, code: str) -> Path:
    """Where :func:`load_simbench` pickles ``code`` in ``cache_dir`` (versions in the name)."""
    import pandapower
    import simbench

    versions = f"{code}|simbench {simbench.__version__}|pandapower {pandapower.__version__}"
    digest = hashlib.sha1(versions.encode()).hexdigest()[:12]
    return Path(cache_dir) / f"{code}-{digest}.pkl"


def absolute_profiles(net) -> dict[tuple[str, str], pd.DataFrame]:
    """``simbench.get_absolute_values(net, True)``: (table, column) -> steps x elements (MW).

    Takes ~0.2 s; compute it once per net and pass it to the functions below.
    """
    import simbench

    return simbench.get_absolute_values(net, profiles_instead_of_study_cases=True)


def apply_profiles(net, step: int, profiles: dict | None = None) -> None:
    """Set ``p_mw`` / ``q_mvar`` of loads, sgens and storages to time step ``step`` (0-based).

    Parameters
    ----------
    net : pandapowerNet
        Modified in place.
    step : int
        Row of the profiles (0 ... 35135 for SimBench).
    profiles : dict, optional
        Output of :func:`absolute_profiles` (default: computed from ``net``).
    """
    profiles = absolute_profiles(net) if profiles is None else profiles
    for (table, column), frame in profiles.items():
        if table not in _INJECTION_SIGN or frame.shape[1] == 0:
            continue
        net[table].loc[frame.columns, column] = frame.iloc[step].to_numpy(float)


def heaviest_step(net, profiles: dict | None = None) -> int:
    """The time step with the largest total absolute load (sum of |p_mw| over all loads)."""
    profiles = absolute_profiles(net) if profiles is None else profiles
    load_p_mw = profiles[("load", "p_mw")].to_numpy(float)
    return int(np.argmax(np.abs(load_p_mw).sum(axis=1)))


def profile_injections(case: dict, net, profiles: dict | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Per-node net injections of every profile step, in the case's node order.

    Parameters
    ----------
    case : dict or dercoord.case.Case
        A case made by ``from_pandapower(net)`` (its ``meta["pandapower"]["node_of_bus"]`` maps
        buses to nodes).
    net : pandapowerNet
        The same net: which elements are in service, their buses, scaling and static q.
    profiles : dict, optional
        Output of :func:`absolute_profiles` (default: computed from ``net``); elements without a
        profile column keep their static value at every step.

    Returns
    -------
    p_kw, q_kvar : ndarray, shape (steps, nodes), C-contiguous float64
        Generation-positive injections (kW, kvar).
    """
    data = case.data if hasattr(case, "data") else case
    profiles = absolute_profiles(net) if profiles is None else profiles
    position_of_bus = _node_position_of_bus(data)
    n_steps, n_nodes = len(profiles[("load", "p_mw")]), len(data["nodes"])
    p_kw, q_kvar = np.zeros((n_steps, n_nodes)), np.zeros((n_steps, n_nodes))
    for table, sign in _INJECTION_SIGN.items():
        elements = _active_elements_at(net, table, position_of_bus)
        if elements.empty:
            continue
        incidence_kw = _incidence_kw_per_mw(elements, position_of_bus, n_nodes, sign)
        for column, out in (("p_mw", p_kw), ("q_mvar", q_kvar)):
            _add_element_values(out, elements, profiles.get((table, column)), column,
                                incidence_kw)
    return p_kw, q_kvar


def _node_position_of_bus(data: dict) -> dict[int, int]:
    position_of_node = {node["id"]: i for i, node in enumerate(data["nodes"])}
    node_of_bus = data["meta"]["pandapower"]["node_of_bus"]
    return {int(bus): position_of_node[node] for bus, node in node_of_bus.items()}


def _active_elements_at(net, table: str, position_of_bus: dict[int, int]) -> pd.DataFrame:
    frame = net.get(table)
    if not isinstance(frame, pd.DataFrame) or frame.empty:
        return pd.DataFrame()
    in_service = frame["in_service"].fillna(False).to_numpy(bool)
    return frame[in_service & frame["bus"].isin(position_of_bus.keys()).to_numpy()]


def _incidence_kw_per_mw(elements: pd.DataFrame, position_of_bus: dict[int, int], n_nodes: int,
                         sign: float) -> np.ndarray:
    """elements x nodes matrix: sign * scaling * 1000 (MW -> kW) where the element sits."""
    positions = np.array([position_of_bus[int(bus)] for bus in elements["bus"]], np.int64)
    scaling = (elements["scaling"].fillna(1.0).to_numpy(float) if "scaling" in elements
               else np.ones(len(elements)))
    incidence = np.zeros((len(elements), n_nodes))
    incidence[np.arange(len(elements)), positions] = sign * 1000.0 * scaling
    return incidence


def _add_element_values(out: np.ndarray, elements: pd.DataFrame, profile: pd.DataFrame | None,
                        column: str, incidence_kw: np.ndarray) -> None:
    """out += values @ incidence: each element's profile series if it has one, else its static
    ``column`` value at every step (one matrix product; steps x elements @ elements x nodes)."""
    has_profile = np.zeros(len(elements), dtype=bool)
    if profile is not None and profile.shape[1] > 0:
        element_of_column = elements.index.get_indexer(profile.columns)
        known = element_of_column >= 0
        has_profile[element_of_column[known]] = True
        out += profile.to_numpy(float)[:, known] @ incidence_kw[element_of_column[known]]
    static_mw = np.where(has_profile, 0.0, elements[column].fillna(0.0).to_numpy(float))
    out += static_mw @ incidence_kw
