"""Importers that turn other tools' networks into dercoord case dicts (case format v1).

- :mod:`dercoord.importers.pandapower`: ``from_pandapower(net) -> dict``; refuses, with
  :class:`dercoord.errors.InputError` naming the table and index, whatever the case format
  cannot represent (a loop or an island with a :class:`dercoord.errors.TopologyError` that is
  also an ``InputError``).
- :mod:`dercoord.importers.opendss`: ``from_opendss(master_path, time_step=None) -> dict``, a
  three-phase case read through the OpenDSS engine (``opendssdirect.py``);
  ``load_shape_injections`` gives every load-shape point as (points, nodes, 3) injections.
- :mod:`dercoord.importers.simbench`: SimBench grids and their yearly profiles
  (``load_simbench``, ``apply_profiles``, ``profile_injections``).

The pandapower importer reads the net's tables with pandas only; ``simbench`` is imported only
by :mod:`dercoord.importers.simbench`.
"""
from dercoord.importers.opendss import from_opendss
from dercoord.importers.pandapower import from_pandapower

__all__ = ["from_opendss", "from_pandapower"]
