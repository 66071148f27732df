"""power-grid-model reference solutions of a three-phase dercoord case dict (test-only).

``solve_pgm(case)`` builds a power-grid-model asymmetric model from the case dict alone and
solves it with ``CalculationType.power_flow, symmetric=False``; nothing of dercoord is used, so
it is an independent check of what a case means (docs/case_format.md, "Three-phase (unbalanced)
cases"):

- ``node``: ``u_rated = vn_kv`` (V); PGM's asymmetric ``u_pu`` is of ``u_rated / sqrt(3)``,
  dercoord's phase base;
- ``line`` with ``r1 = r_ohm``, ``x1 = x_ohm``, ``c1 = b_us / (2 pi f)``, ``tan1 = g/b`` and the
  zero-sequence fields (defaulting to the positive-sequence ones); a line with ``r_abc_ohm`` /
  ``x_abc_ohm`` becomes an ``asym_line`` (``r_aa ... x_cc``, no neutral: already reduced);
- ``transformer``: ``u1 = vn_hv_kv tap_ratio``, ``u2 = vn_lv_kv``, ``sn``, ``uk = vk/100``,
  ``pk = vkr/100 sn``, ``i0``, ``p0 = pfe``; Dyn -> delta / wye_n, YNyn -> wye_n / wye_n,
  ``clock = shift_deg / 30``; zero sequence = positive sequence (PGM has no vk0);
- the slack: a stiff ``source`` (``sk`` = 1e15 VA) at ``u_ref = vm_pu``, ``u_ref_angle = va_deg``;
- one ``asym_load`` (const power) per node with the case's net per-phase injection
  (``phase_injections``): the households' base loads and devices on their phases, ``"abc"`` a
  third per phase, with the sign rules of the format.
"""
from __future__ import annotations

import math

import numpy as np
from power_grid_model import (CalculationMethod, CalculationType, ComponentType, DatasetType,
                              LoadGenType, PowerGridModel, WindingType, initialize_array)

_PHASES = {"a": (1.0, 0.0, 0.0), "b": (0.0, 1.0, 0.0), "c": (0.0, 0.0, 1.0),
           "abc": (1 / 3, 1 / 3, 1 / 3)}


def phase_injections(case: dict) -> tuple[np.ndarray, np.ndarray]:
    """(p_kw, q_kvar), each (nodes, 3) in case node order: net injection per phase, generation
    positive (p = p_pv - p_load - p_ev - p_hp; q = q_pv + q_ev - q_hp - q_load)."""
    position = {node["id"]: i for i, node in enumerate(case["nodes"])}
    p = np.zeros((len(position), 3))
    q = np.zeros((len(position), 3))
    for h in case.get("households", []):
        row = position[h["node"]]
        base = h.get("phase", "abc")
        share = np.array(_PHASES[base])
        p[row] -= share * h.get("p_load_kw", 0.0)
        q[row] -= share * h.get("q_load_kvar", 0.0)
        if "pv" in h:
            s = np.array(_PHASES[h["pv"].get("phase", base)])
            p[row] += s * h["pv"].get("p_fore_kw", 0.0)
            q[row] += s * h["pv"].get("q_sched_kvar", 0.0)
        if "ev" in h:
            s = np.array(_PHASES[h["ev"].get("phase", base)])
            p[row] -= s * h["ev"].get("p_sched_kw", 0.0)
            q[row] += s * h["ev"].get("q_sched_kvar", 0.0)
        if "hp" in h:
            s = np.array(_PHASES[h["hp"].get("phase", base)])
            php = h["hp"].get("p_set_kw", 0.0)
            pf = h["hp"].get("pf", 0.95)
            p[row] -= s * php
            q[row] -= s * php * math.tan(math.acos(pf))
    return p, q


def build_pgm(case: dict, p_kw=None, q_kvar=None, *, sk_va: float = 1e15):
    """The PGM input dataset of ``case`` (node ids kept; branch ids offset past the nodes)."""
    f_hz = float(case.get("f_hz", 50.0))
    nodes = case["nodes"]
    if p_kw is None:
        p_kw, q_kvar = phase_injections(case)
    n_nodes = len(nodes)
    next_id = max(node["id"] for node in nodes) + 1
    node = initialize_array(DatasetType.input, ComponentType.node, n_nodes)
    node["id"] = [n["id"] for n in nodes]
    node["u_rated"] = [n["vn_kv"] * 1e3 for n in nodes]

    seq_lines = [l for l in case.get("lines", []) if "r_abc_ohm" not in l]
    abc_lines = [l for l in case.get("lines", []) if "r_abc_ohm" in l]
    line = initialize_array(DatasetType.input, ComponentType.line, len(seq_lines))
    line_ids = {}
    for k, l in enumerate(seq_lines):
        line_ids[l["id"]] = next_id
        line[k]["id"] = next_id
        next_id += 1
        line[k]["from_node"], line[k]["to_node"] = l["from_node"], l["to_node"]
        line[k]["from_status"] = line[k]["to_status"] = 1
        b1, g1 = l.get("b_us", 0.0), l.get("g_us", 0.0)
        b0, g0 = l.get("b0_us", b1), l.get("g0_us", g1)
        for tag, b, g in (("1", b1, g1), ("0", b0, g0)):
            if g > 0 and b == 0:
                raise NotImplementedError(f"line {l['id']}: shunt g without b")
            line[k]["c" + tag] = b * 1e-6 / (2 * math.pi * f_hz)
            line[k]["tan" + tag] = g / b if b > 0 else 0.0
        line[k]["r1"], line[k]["x1"] = l["r_ohm"], l["x_ohm"]
        line[k]["r0"], line[k]["x0"] = l.get("r0_ohm", l["r_ohm"]), l.get("x0_ohm", l["x_ohm"])
        line[k]["i_n"] = l["i_max_a"]
    asym = initialize_array(DatasetType.input, ComponentType.asym_line, len(abc_lines))
    for k, l in enumerate(abc_lines):
        line_ids[l["id"]] = next_id
        asym[k]["id"] = next_id
        next_id += 1
        asym[k]["from_node"], asym[k]["to_node"] = l["from_node"], l["to_node"]
        asym[k]["from_status"] = asym[k]["to_status"] = 1
        r, x = np.asarray(l["r_abc_ohm"]), np.asarray(l["x_abc_ohm"])
        for i, a in enumerate("abc"):
            for j, b in enumerate("abc"):
                if j <= i:
                    asym[k][f"r_{a}{b}"] = r[i, j]
                    asym[k][f"x_{a}{b}"] = x[i, j]
        bm = np.asarray(l.get("b_abc_us", np.zeros((3, 3))))
        if np.abs(bm).max() > 0:
            raise NotImplementedError(f"line {l['id']}: b_abc_us in the PGM reference")
        asym[k]["c0"] = asym[k]["c1"] = 0.0
        asym[k]["i_n"] = l["i_max_a"]

    trafos = case.get("transformers", [])
    trafo = initialize_array(DatasetType.input, ComponentType.transformer, len(trafos))
    trafo_ids = {}
    for k, t in enumerate(trafos):
        if t.get("vk0_percent", t["vk_percent"]) != t["vk_percent"] or \
                t.get("vkr0_percent", t["vkr_percent"]) != t["vkr_percent"]:
            raise NotImplementedError("PGM has no zero-sequence short-circuit voltage")
        trafo_ids[t["id"]] = next_id
        trafo[k]["id"] = next_id
        next_id += 1
        trafo[k]["from_node"], trafo[k]["to_node"] = t["hv_node"], t["lv_node"]
        trafo[k]["from_status"] = trafo[k]["to_status"] = 1
        sn = t["sn_kva"] * 1e3
        trafo[k]["u1"] = t["vn_hv_kv"] * 1e3 * t.get("tap_ratio", 1.0)
        trafo[k]["u2"] = t["vn_lv_kv"] * 1e3
        trafo[k]["sn"] = sn
        trafo[k]["uk"] = t["vk_percent"] / 100
        trafo[k]["pk"] = t["vkr_percent"] / 100 * sn
        trafo[k]["i0"] = t.get("i0_percent", 0.0) / 100
        trafo[k]["p0"] = t.get("pfe_kw", 0.0) * 1e3
        group = t.get("vector_group", "Dyn")
        trafo[k]["winding_from"] = WindingType.delta if group == "Dyn" else WindingType.wye_n
        trafo[k]["winding_to"] = WindingType.wye_n
        trafo[k]["clock"] = int(round(t.get("shift_deg", 0.0) / 30.0)) % 12
        trafo[k]["tap_side"] = 0
        trafo[k]["tap_pos"] = trafo[k]["tap_min"] = trafo[k]["tap_max"] = 0
        trafo[k]["tap_nom"] = 0
        trafo[k]["tap_size"] = 0.0

    source = initialize_array(DatasetType.input, ComponentType.source, 1)
    source["id"] = next_id
    next_id += 1
    source["node"] = case["slack"]["node"]
    source["status"] = 1
    source["u_ref"] = case["slack"].get("vm_pu", 1.0)
    source["u_ref_angle"] = math.radians(case["slack"].get("va_deg", 0.0))
    source["sk"] = sk_va
    source["rx_ratio"] = 0.1
    source["z01_ratio"] = 1.0

    load = initialize_array(DatasetType.input, ComponentType.asym_load, n_nodes)
    load["id"] = np.arange(next_id, next_id + n_nodes)
    load["node"] = node["id"]
    load["status"] = 1
    load["type"] = LoadGenType.const_power
    load["p_specified"] = -np.asarray(p_kw) * 1e3
    load["q_specified"] = -np.asarray(q_kvar) * 1e3
    data = {ComponentType.node: node, ComponentType.line: line,
            ComponentType.asym_line: asym, ComponentType.transformer: trafo,
            ComponentType.source: source, ComponentType.asym_load: load}
    return data, line_ids, trafo_ids


def solve_pgm(case: dict, p_kw=None, q_kvar=None, *, method: str = "newton_raphson",
              sk_va: float = 1e15):
    """(vm_pu, va_deg), each (nodes, 3) in case node order, of PGM's asymmetric power flow."""
    data, _, _ = build_pgm(case, p_kw, q_kvar, sk_va=sk_va)
    model = PowerGridModel(data, system_frequency=float(case.get("f_hz", 50.0)))
    result = model.calculate_power_flow(
        symmetric=False, error_tolerance=1e-10, max_iterations=100,
        calculation_method=getattr(CalculationMethod, method))
    node = result[ComponentType.node]
    return np.asarray(node["u_pu"]), np.degrees(np.asarray(node["u_angle"]))


def vm_by_name(case: dict, vm_pu: np.ndarray) -> dict[str, np.ndarray]:
    """{node name (lower case): vm per phase}, for comparing with OpenDSS's buses."""
    return {n["name"].lower(): vm_pu[i] for i, n in enumerate(case["nodes"])}
