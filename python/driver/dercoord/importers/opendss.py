"""OpenDSS circuit -> three-phase dercoord case dict (see docs/three_phase.md).

``from_opendss(master_path)`` lets the OpenDSS engine (``opendssdirect.py``) read the files —
``redirect "<master>"`` — and walks the circuit it built, so every OpenDSS default and unit
conversion is OpenDSS's own. The case it writes (``"phase_model": "unbalanced"``):

- **Nodes**: id 0 is the ideal source node (``name`` ``"<vsource>:ideal"``); the circuit's buses
  follow with ids 1, 2, ... in OpenDSS's bus order, ``name`` = the bus name, ``vn_kv`` = the
  bus's ``kVBase`` times sqrt(3) (``Set voltagebases`` / ``Calcvoltagebases`` must have set it).
- **Source**: the one ``Vsource`` becomes the slack (``vm_pu`` = its ``pu``, ``va_deg`` = its
  ``angle``) on the ideal node, and line id 0 from the ideal node to the source's bus carries its
  sequence impedances (OpenDSS's ``R1``/``X1``/``R0``/``X0``, which it derives from ``ISC3`` /
  ``ISC1`` / ``X1R1`` / ``X0R0`` or ``MVAsc3`` / ``MVAsc1`` or ``Z1`` / ``Z0``), marked
  ``meta.source_impedance = true``.
- **Lines** (ids 1, 2, ... in OpenDSS's order): the whole-line series impedance matrix is
  ``Z = -inv(Y_ft)`` of the line's primitive admittance (OpenDSS's own ``YPrim``, so the length,
  the units and a linecode, a geometry or a matrix definition are all applied by OpenDSS), the
  shunt susceptance ``B = 2 Im(Y_ff + Y_ft)``. A transposed line (equal diagonal, equal
  off-diagonal entries, as sequence data give) is written with ``r_ohm``/``x_ohm``/``b_us``
  (positive sequence) and ``r0_ohm``/``x0_ohm``/``b0_us`` (zero sequence); any other with
  ``r_abc_ohm``/``x_abc_ohm``/``b_abc_us`` (and ``r_ohm``/``x_ohm``/``b_us`` of its transposed
  equivalent, mean self minus mean mutual, for the balanced engines). ``i_max_a`` =
  ``NormAmps``.
- **Transformers**: two-winding, three-phase, ``Conns=[Delta Wye]`` -> ``vector_group``
  ``"Dyn"`` with ``shift_deg`` 30 (OpenDSS's default ``LeadLag=Lag``: the LV side lags, Dyn1) or
  330 (``Lead``/``Euro``: Dyn11); ``[Wye Wye]`` -> ``"YNyn"``. ``vk_percent = |%R1 + %R2 + j
  XHL|``, ``vkr_percent = %R1 + %R2``, ``pfe_kw = %noloadloss kVA / 100``, ``i0_percent =
  |%noloadloss + j %imag|``, ``tap_ratio`` = HV tap / LV tap.
- **Households**: one per load (ids 0, 1, ... in OpenDSS's order, ``name`` = the load's name),
  at the load's bus; ``phase`` ``"a"``/``"b"``/``"c"`` from the node number of a single-phase
  wye load (``34.1`` -> a), ``"abc"`` for a three-phase wye load. ``p_load_kw`` = kW and
  ``q_load_kvar`` = kvar (as OpenDSS computed it from PF or kvar), times the load shape's
  multiplier of ``time_step`` when it is given.

Refused with :class:`dercoord.errors.InputError` naming the element: load models other than 1
(constant P and Q), delta-connected or two-phase loads, load shapes with ``UseActual=yes``,
regulators, capacitors, reactors, generators, PV systems, storage, current sources, any other
enabled circuit element besides meters, monitors and protection devices, several Vsources, three-winding, single-phase or delta-delta / wye-delta transformers, a line with a
phase count other than 3 or with swapped / missing phases. OpenDSS's constant-PQ load (model 1)
turns into a constant impedance outside ``Vminpu`` .. ``Vmaxpu`` (0.95 .. 1.05 of the load's
``kV``); dercoord's loads stay constant power, see docs/three_phase.md for how much that moves the
IEEE European LV feeder.
"""
from __future__ import annotations

import math
import os

import numpy as np

from dercoord.errors import InputError

__all__ = ["from_opendss", "load_shape_injections"]

_PHASE_OF_NODE = {1: "a", 2: "b", 3: "c"}

# Element classes the case format cannot hold (OpenDSS class name, what to say).
_REFUSED_CLASSES = (
    ("RegControl", "voltage regulators (RegControl) cannot be represented"),
    ("Capacitor", "shunt capacitors cannot be represented"),
    ("Reactor", "reactors cannot be represented"),
    ("Generator", "generators cannot be represented (give PV as household devices)"),
    ("PVSystem", "PV systems cannot be represented (give PV as household devices)"),
    ("Storage", "storage elements cannot be represented"),
    ("ISource", "current sources cannot be represented"),
    ("CapControl", "capacitor controls cannot be represented"),
    ("Fault", "fault objects cannot be represented"),
    ("InvControl", "inverter controls cannot be represented"),
    ("SwtControl", "switch controls cannot be represented"),
)


def _dss():
    try:
        import opendssdirect as dss
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise InputError("from_opendss: the OpenDSS engine is not installed "
                         "(pip install 'opendssdirect.py>=0.9')") from exc
    return dss


def from_opendss(master_path, time_step: int | None = None, *, shape: str = "yearly",
                 name: str | None = None) -> dict:
    """Read an OpenDSS model into a three-phase dercoord case dict.

    Parameters
    ----------
    master_path : str or os.PathLike
        The model's master file (``redirect``-ed by the OpenDSS engine; relative ``redirect``s
        inside it resolve from its folder).
    time_step : int, optional
        0-based index into each load's load shape: the load's kW and kvar are multiplied by the
        shape's multiplier at that point (what OpenDSS uses at that step). None: the loads'
        own kW / kvar.
    shape : {"yearly", "daily"}
        Which load shape ``time_step`` indexes. "yearly" takes the load's ``Yearly`` shape and
        falls back to its ``Daily`` one (as OpenDSS's yearly mode does); "daily" takes ``Daily``
        only. A load without such a shape keeps its own kW / kvar.
    name : str, optional
        Case name; default the circuit's name.

    Returns
    -------
    dict
        The case (format v1 with ``"phase_model": "unbalanced"``); ``meta["opendss"]`` holds the
        master path, ``time_step`` and ``shape``.

    Raises
    ------
    dercoord.errors.InputError
        For a file OpenDSS cannot read, a bad ``time_step`` and for anything the case format
        cannot express (the message names the OpenDSS element).
    """
    if shape not in ("yearly", "daily"):
        raise InputError(f"from_opendss: shape must be 'yearly' or 'daily', got {shape!r}")
    if time_step is not None:
        if isinstance(time_step, bool) or not isinstance(time_step, (int, np.integer)) \
                or time_step < 0:
            raise InputError(f"from_opendss: time_step must be an integer >= 0 (a 0-based "
                             f"load-shape index), got {time_step!r}")
        time_step = int(time_step)
    path = os.path.abspath(os.fspath(master_path))
    if not os.path.isfile(path):
        raise InputError(f"{master_path}: cannot open file: No such file")
    dss = _dss()
    _compile(dss, path)
    _refuse_classes(dss)
    nodes, node_of_bus = _nodes(dss)
    source = _source(dss, node_of_bus)
    lines = [source["line"]] + _lines(dss, node_of_bus)
    case = {
        "format": "dercoord-case",
        "version": 1,
        "name": dss.Circuit.Name() if name is None else name,
        "f_hz": float(_property(dss, "Vsource." + source["name"], "basefreq") or 50.0),
        "phase_model": "unbalanced",
        "nodes": [source["node"]] + nodes,
        "slack": source["slack"],
        "lines": lines,
        "transformers": _transformers(dss, node_of_bus),
        "households": _households(dss, node_of_bus, time_step, shape),
        "meta": {"opendss": {"master": path, "time_step": time_step, "shape": shape}},
    }
    return case


def load_shape_injections(master_path, *, shape: str = "yearly") -> tuple[np.ndarray, np.ndarray]:
    """Every point of the loads' load shapes as node injections, for ``power_flow_batch``.

    Returns ``(p_kw, q_kvar)``, each (points, nodes, 3) in the node order of
    ``from_opendss(master_path)`` and phases a, b, c, generation positive (so a load is
    negative): row ``t`` is the net injection of ``from_opendss(master_path, time_step=t)``
    (a three-phase load a third on each phase). Loads without a shape keep their own kW / kvar
    in every row. All shapes must have the same number of points.
    """
    case = from_opendss(master_path, shape=shape)  # the circuit stays compiled
    dss = _dss()
    multipliers = _shape_multipliers(dss)
    lengths = {name: len(p) for name, (p, _, _) in multipliers.items()}
    used = {h["meta"]["opendss"]["shape"].lower() for h in case["households"]
            if h["meta"]["opendss"]["shape"]}
    n_points = {lengths[name] for name in used}
    if len(n_points) > 1:
        listed = ", ".join(f"{name} ({lengths[name]})" for name in sorted(used))
        raise InputError(f"{master_path}: the loads' shapes have different numbers of points "
                         f"({listed}); import single steps with from_opendss(time_step=...)")
    steps = n_points.pop() if n_points else 1
    position = {node["id"]: i for i, node in enumerate(case["nodes"])}
    p_kw = np.zeros((steps, len(position), 3))
    q_kvar = np.zeros((steps, len(position), 3))
    share = {"a": (1.0, 0.0, 0.0), "b": (0.0, 1.0, 0.0), "c": (0.0, 0.0, 1.0),
             "abc": (1 / 3, 1 / 3, 1 / 3)}
    for h in case["households"]:
        name = h["meta"]["opendss"]["shape"]
        if name is None:
            p_mult = q_mult = np.ones(steps)
        else:
            p_mult, q_mult, use_actual = multipliers[name.lower()]
            if use_actual:
                raise InputError(f"OpenDSS {h['meta']['opendss']['element']}: its load shape "
                                 f"{name} has UseActual=yes, which is not supported")
            q_mult = p_mult if q_mult is None else q_mult
        weights = np.asarray(share[h["phase"]])
        row = position[h["node"]]
        p_kw[:, row, :] -= np.outer(p_mult * h["p_load_kw"], weights)
        q_kvar[:, row, :] -= np.outer(q_mult * h["q_load_kvar"], weights)
    return p_kw, q_kvar


# --- reading the circuit ---------------------------------------------------------------------

def _compile(dss, path: str) -> None:
    dss.Text.Command("clear")
    try:
        dss.Text.Command(f'redirect "{path}"')
    except Exception as exc:  # OpenDSS reports every problem as one exception type
        raise InputError(f"{path}: OpenDSS could not read the model: {exc}") from None
    if not dss.Circuit.Name():
        raise InputError(f"{path}: the file defines no circuit (no 'New Circuit.<name>')")


def _property(dss, element: str, prop: str) -> str:
    dss.Text.Command(f"? {element}.{prop}")
    return dss.Text.Result()


def _numbers(text: str) -> list[float]:
    return [float(x) for x in text.replace("[", " ").replace("]", " ").replace(",", " ").split()]


#: Circuit element classes that are read (Vsource, Line, Transformer, Load) or that do not act
#: in a snapshot power flow (meters, monitors, protection).
_READ_OR_PASSIVE = {"vsource", "line", "transformer", "load", "energymeter", "monitor",
                    "sensor", "fuse", "relay", "recloser"}


def _refuse_classes(dss) -> None:
    reasons = {cls.lower(): reason for cls, reason in _REFUSED_CLASSES}
    found: dict[str, list[str]] = {}
    for element in dss.Circuit.AllElementNames():
        cls = element.split(".", 1)[0].lower()
        if cls in _READ_OR_PASSIVE or not _enabled(dss, element):
            continue
        found.setdefault(cls, []).append(element)
    for cls, elements in found.items():
        shown = ", ".join(elements[:5]) + (" ..." if len(elements) > 5 else "")
        reason = reasons.get(cls, f"elements of class {elements[0].split('.', 1)[0]} cannot be "
                                  "represented")
        raise InputError(f"OpenDSS {shown}: {reason} in a dercoord case")


def _enabled(dss, element: str) -> bool:
    dss.Circuit.SetActiveElement(element)
    return bool(dss.CktElement.Enabled())


def _bus_base_kv(dss, bus: str) -> float:
    dss.Circuit.SetActiveBus(bus)
    return float(dss.Bus.kVBase())


def _nodes(dss) -> tuple[list[dict], dict[str, int]]:
    nodes, node_of_bus = [], {}
    for i, bus in enumerate(dss.Circuit.AllBusNames()):
        kv_ln = _bus_base_kv(dss, bus)
        if not kv_ln > 0:
            raise InputError(f"OpenDSS bus {bus}: no voltage base (kVBase = 0); set "
                             "'Set voltagebases=[...]' and 'Calcvoltagebases' in the model")
        node_of_bus[bus.lower()] = i + 1
        nodes.append({"id": i + 1, "vn_kv": kv_ln * math.sqrt(3.0), "name": bus,
                      "meta": {"opendss": {"bus": bus, "kv_base_ln": kv_ln}}})
    return nodes, node_of_bus


def _bus_name(terminal: str) -> tuple[str, list[int]]:
    """'34.1.2' -> ('34', [1, 2]); '34' -> ('34', [])."""
    parts = terminal.split(".")
    nodes = []
    for part in parts[1:]:
        try:
            nodes.append(int(part))
        except ValueError:
            raise InputError(f"OpenDSS bus reference '{terminal}': node '{part}' is not a "
                             "number") from None
    return parts[0].lower(), nodes


def _source(dss, node_of_bus) -> dict:
    names = dss.Vsources.AllNames()
    active = [n for n in names if _enabled(dss, "Vsource." + n)]
    if len(active) != 1:
        raise InputError(f"OpenDSS Vsource: exactly one enabled Vsource is supported, found "
                         f"{len(active)} ({', '.join(active)})")
    name = active[0]
    element = "Vsource." + name
    dss.Vsources.Name(name)
    if int(dss.Vsources.Phases()) != 3:
        raise InputError(f"OpenDSS {element}: phases = {dss.Vsources.Phases()}; only a "
                         "three-phase source is supported")
    bus, bus_nodes = _bus_name(_property(dss, element, "bus1"))
    if bus_nodes not in ([], [1, 2, 3]):
        raise InputError(f"OpenDSS {element}: connected to nodes {bus_nodes} of bus {bus}; "
                         "only nodes 1.2.3 (phases a, b, c) are supported")
    r1, x1 = _numbers(_property(dss, element, "Z1"))
    r0, x0 = _numbers(_property(dss, element, "Z0"))
    base_kv = float(dss.Vsources.BasekV())
    isc3 = float(_property(dss, element, "isc3"))
    line = {"id": 0, "from_node": 0, "to_node": node_of_bus[bus],
            "r_ohm": r1, "x_ohm": x1, "r0_ohm": r0, "x0_ohm": x0,
            "i_max_a": max(isc3, 1.0), "name": f"{name} source impedance",
            "meta": {"source_impedance": True,
                     "opendss": {"element": element, "i_max_a": "the source's ISC3"}}}
    source_kv = _bus_base_kv(dss, bus) * math.sqrt(3.0)
    node = {"id": 0, "vn_kv": source_kv, "name": f"{name}:ideal",
            "meta": {"opendss": {"element": element, "ideal_source": True,
                                 "base_kv": base_kv}}}
    # The Vsource's pu is of its own BasekV; the slack node's base is the bus's kVBase.
    vm_pu = float(dss.Vsources.PU()) * base_kv / source_kv
    slack = {"node": 0, "vm_pu": vm_pu, "va_deg": float(dss.Vsources.AngleDeg()),
             "meta": {"opendss": {"element": element}}}
    return {"name": name, "node": node, "line": line, "slack": slack}


def _lines(dss, node_of_bus) -> list[dict]:
    records = []
    f_hz = None
    for i, name in enumerate(dss.Lines.AllNames()):
        element = "Line." + name
        dss.Lines.Name(name)
        dss.Circuit.SetActiveElement(element)
        if not dss.CktElement.Enabled():
            continue
        if int(dss.Lines.Phases()) != 3:
            raise InputError(f"OpenDSS {element}: phases = {dss.Lines.Phases()}; only "
                             "three-phase lines are supported")
        bus_names = dss.CktElement.BusNames()
        ends = []
        for terminal in bus_names:
            bus, bus_nodes = _bus_name(terminal)
            if bus_nodes not in ([], [1, 2, 3], [1, 2, 3, 0]):
                raise InputError(f"OpenDSS {element}: connected to nodes {bus_nodes} of bus "
                                 f"{bus}; only 1.2.3 (phases a, b, c in order) is supported")
            ends.append(bus)
        y = np.asarray(dss.CktElement.YPrim(), dtype=float)
        n = int(round(math.sqrt(y.size / 2)))
        y = (y[0::2] + 1j * y[1::2]).reshape(n, n)
        if n != 6:
            raise InputError(f"OpenDSS {element}: a {n}x{n} primitive admittance; only "
                             "three-phase lines with the neutral reduced are supported")
        y_ff, y_ft = y[:3, :3], y[:3, 3:]
        if np.abs(y_ft).max() == 0:
            raise InputError(f"OpenDSS {element}: no series admittance (an open line)")
        z = -np.linalg.inv(y_ft)
        z = 0.5 * (z + z.T)
        b_us = 2.0 * (y_ff + y_ft).imag * 1e6
        b_us = 0.5 * (b_us + b_us.T)
        record = {"id": len(records) + 1, "from_node": node_of_bus[ends[0]],
                  "to_node": node_of_bus[ends[1]], "i_max_a": float(dss.Lines.NormAmps()),
                  "name": name, "meta": {"opendss": {"element": element,
                                                     "linecode": dss.Lines.LineCode()}}}
        record.update(_impedance_fields(z, b_us))
        records.append(record)
    return records


def _impedance_fields(z: np.ndarray, b_us: np.ndarray) -> dict:
    """Sequence fields for a transposed line, phase-frame matrices otherwise."""
    diag_z, off_z = np.diag(z), z[~np.eye(3, dtype=bool)]
    diag_b, off_b = np.diag(b_us), b_us[~np.eye(3, dtype=bool)]
    scale_z = np.abs(z).max()
    scale_b = max(np.abs(b_us).max(), 1e-300)
    transposed = (np.abs(diag_z - diag_z[0]).max() <= 1e-12 * scale_z
                  and np.abs(off_z - off_z[0]).max() <= 1e-12 * scale_z
                  and np.abs(diag_b - diag_b[0]).max() <= 1e-12 * scale_b
                  and np.abs(off_b - off_b[0]).max() <= 1e-12 * scale_b)
    if transposed:
        zs, zm = complex(diag_z.mean()), complex(off_z.mean())
        bs, bm = float(diag_b.mean()), float(off_b.mean())
        z1, z0 = zs - zm, zs + 2.0 * zm
        b1, b0 = bs - bm, bs + 2.0 * bm
        return {"r_ohm": z1.real, "x_ohm": z1.imag, "b_us": _clip0(b1),
                "r0_ohm": z0.real, "x0_ohm": z0.imag, "b0_us": _clip0(b0)}
    # r_ohm / x_ohm / b_us are required; they are the positive sequence of the transposed
    # equivalent (mean self minus mean mutual), what the balanced engines use.
    z1 = complex(diag_z.mean() - off_z.mean())
    b1 = float(diag_b.mean() - off_b.mean())
    return {"r_ohm": z1.real, "x_ohm": z1.imag, "b_us": _clip0(b1),
            "r_abc_ohm": z.real.tolist(), "x_abc_ohm": z.imag.tolist(),
            "b_abc_us": b_us.tolist()}


def _clip0(value: float) -> float:
    """Rounding noise of a zero susceptance (1e-20 of -1e-20) as 0."""
    return 0.0 if abs(value) < 1e-9 else float(value)


def _transformers(dss, node_of_bus) -> list[dict]:
    records = []
    for name in dss.Transformers.AllNames():
        element = "Transformer." + name
        dss.Circuit.SetActiveElement(element)
        if not dss.CktElement.Enabled():
            continue
        dss.Transformers.Name(name)
        if int(dss.Transformers.NumWindings()) != 2:
            raise InputError(f"OpenDSS {element}: {dss.Transformers.NumWindings()} windings; "
                             "only two-winding transformers are supported")
        if int(dss.CktElement.NumPhases()) != 3:
            raise InputError(f"OpenDSS {element}: phases = {dss.CktElement.NumPhases()}; only "
                             "three-phase transformers are supported")
        windings = []
        for w in (1, 2):
            dss.Transformers.Wdg(w)
            windings.append({"kv": float(dss.Transformers.kV()),
                             "kva": float(dss.Transformers.kVA()),
                             "r_percent": float(dss.Transformers.R()),
                             "tap": float(dss.Transformers.Tap()),
                             "delta": bool(dss.Transformers.IsDelta()),
                             "rneut_ohm": float(dss.Transformers.Rneut()),
                             "xneut_ohm": float(dss.Transformers.Xneut())})
        buses = []
        for terminal in dss.CktElement.BusNames():
            bus, bus_nodes = _bus_name(terminal)
            if bus_nodes not in ([], [1, 2, 3], [1, 2, 3, 0]):
                raise InputError(f"OpenDSS {element}: connected to nodes {bus_nodes} of bus "
                                 f"{bus}; only 1.2.3 (phases a, b, c in order) is supported")
            buses.append(bus)
        hv, lv = windings
        if hv["kv"] < lv["kv"]:
            raise InputError(f"OpenDSS {element}: winding 1 ({hv['kv']} kV) must be the HV side")
        if hv["kva"] != lv["kva"]:
            raise InputError(f"OpenDSS {element}: winding kVAs {hv['kva']} and {lv['kva']} "
                             "differ; only equal ratings are supported")
        if hv["delta"] and not lv["delta"]:
            vector_group = "Dyn"
            lead = _property(dss, element, "LeadLag").strip().lower()
            shift_deg = 330.0 if lead in ("lead", "euro") else 30.0
        elif not hv["delta"] and not lv["delta"]:
            vector_group, shift_deg = "YNyn", 0.0
        else:
            conns = "Delta Delta" if hv["delta"] else "Wye Delta"
            raise InputError(f"OpenDSS {element}: Conns=[{conns}] cannot be represented (only "
                             "Delta-Wye, as Dyn, and Wye-Wye, as YNyn)")
        for w, winding in enumerate(windings, start=1):
            rneut = winding["rneut_ohm"]
            if not winding["delta"] and (rneut > 0 or winding["xneut_ohm"] > 0):
                raise InputError(f"OpenDSS {element}: winding {w} has a neutral resistance "
                                 f"({rneut} ohm); only solidly grounded neutrals are "
                                 "supported")
        xhl = float(dss.Transformers.Xhl())
        noload = float(_property(dss, element, "%noloadloss"))
        imag = float(_property(dss, element, "%imag"))
        r_percent = hv["r_percent"] + lv["r_percent"]
        records.append({
            "id": len(records), "hv_node": node_of_bus[buses[0]],
            "lv_node": node_of_bus[buses[1]], "sn_kva": hv["kva"],
            "vn_hv_kv": hv["kv"], "vn_lv_kv": lv["kv"],
            "vk_percent": math.hypot(r_percent, xhl), "vkr_percent": r_percent,
            "pfe_kw": noload * hv["kva"] / 100.0, "i0_percent": math.hypot(noload, imag),
            "shift_deg": shift_deg, "tap_ratio": hv["tap"] / lv["tap"],
            "vector_group": vector_group, "name": name,
            "meta": {"opendss": {"element": element, "xhl_percent": xhl,
                                 "r_percent": [hv["r_percent"], lv["r_percent"]]}}})
    return records


def _households(dss, node_of_bus, time_step, shape) -> list[dict]:
    multipliers = _shape_multipliers(dss) if time_step is not None else {}
    records, bad_model = [], []
    for name in dss.Loads.AllNames():
        element = "Load." + name
        dss.Circuit.SetActiveElement(element)
        if not dss.CktElement.Enabled():
            continue
        dss.Loads.Name(name)
        if int(dss.Loads.Model()) != 1:
            bad_model.append(f"{name} (model {dss.Loads.Model()})")
            continue
        terminal = dss.CktElement.BusNames()[0]
        bus, bus_nodes = _bus_name(terminal)
        n_phases = int(dss.Loads.Phases())
        delta = bool(dss.Loads.IsDelta())
        phase = _load_phase(element, terminal, bus_nodes, n_phases, delta)
        p_kw, q_kvar = float(dss.Loads.kW()), float(dss.Loads.kvar())
        shape_name = dss.Loads.Yearly() if shape == "yearly" else ""
        if not shape_name:
            shape_name = dss.Loads.Daily()
        if time_step is not None:
            if shape_name:
                p_mult, q_mult, use_actual = multipliers[shape_name.lower()]
                if use_actual:
                    raise InputError(f"OpenDSS {element}: its load shape {shape_name} has "
                                     "UseActual=yes, which is not supported (give "
                                     "multipliers of the load's kW)")
                if time_step >= len(p_mult):
                    raise InputError(f"OpenDSS {element}: time_step {time_step} is beyond its "
                                     f"load shape {shape_name} ({len(p_mult)} points, "
                                     f"0-based indices 0..{len(p_mult) - 1})")
                p_kw *= float(p_mult[time_step])
                q_kvar *= float((q_mult if q_mult is not None else p_mult)[time_step])
        records.append({"id": len(records), "node": node_of_bus[bus], "name": name,
                        "phase": phase, "p_load_kw": p_kw, "q_load_kvar": q_kvar,
                        "meta": {"opendss": {"element": element, "bus": terminal,
                                             "shape": shape_name or None}}})
    if bad_model:
        raise InputError(f"OpenDSS loads {', '.join(bad_model)}: only model 1 (constant P and "
                         "Q) can be represented")
    return records


def _load_phase(element, terminal, bus_nodes, n_phases, delta) -> str:
    if n_phases == 1:
        if delta:
            raise InputError(f"OpenDSS {element}: a delta-connected (phase to phase) "
                             "single-phase load cannot be represented")
        hot = bus_nodes[:1] if bus_nodes else [1]
        rest = bus_nodes[1:]
        if hot[0] not in _PHASE_OF_NODE or any(node != 0 for node in rest):
            raise InputError(f"OpenDSS {element}: connected as '{terminal}'; a single-phase "
                             "load must be between phase node 1, 2 or 3 and the ground (0)")
        return _PHASE_OF_NODE[hot[0]]
    if n_phases == 3:
        if delta:
            raise InputError(f"OpenDSS {element}: a delta-connected three-phase load cannot "
                             "be represented (only wye, phase to neutral)")
        if bus_nodes not in ([], [1, 2, 3], [1, 2, 3, 0]):
            raise InputError(f"OpenDSS {element}: connected as '{terminal}'; a three-phase "
                             "load must be on nodes 1.2.3")
        return "abc"
    raise InputError(f"OpenDSS {element}: phases = {n_phases}; only single-phase and "
                     "three-phase loads can be represented")


def _shape_multipliers(dss) -> dict[str, tuple]:
    shapes = {}
    for name in dss.LoadShape.AllNames():
        dss.LoadShape.Name(name)
        p = np.asarray(dss.LoadShape.PMult(), dtype=float)
        q = np.asarray(dss.LoadShape.QMult(), dtype=float)
        npts = int(dss.LoadShape.Npts())
        q = q if q.size == npts and npts > 0 and q.size == p.size else None
        shapes[name.lower()] = (p, q, bool(dss.LoadShape.UseActual()))
    return shapes
