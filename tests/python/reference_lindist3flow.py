"""An independent implementation of the three-phase coordination model (docs/coordination.md,
"Three-phase model (LinDist3Flow)") in CVXPY.

Test-only reference: it reads the case dict (case format v1 with the three-phase fields) and
does its own per-unit conversion, phase-frame impedances, tree orientation, cost terms and
model, sharing no code with the C++ engine. Solved with Clarabel as a conic program.

Per unit: system base 1 MVA; the phase frame has phase voltage base vn_kv / sqrt(3) and a
phase power base of 1/3 MVA, so a per-phase power in pu is 3 x MW and impedances and currents
keep the balanced bases. Device variables are MW / Mvar of the device (as in the balanced
reference), placed on their phases by an incidence with weight 3 (single-phase) or 1 on each
phase ("abc", a third of the device's power per phase). Index k = 3 node + phase and
m = 3 branch + phase flatten the (node, phase) and (branch, phase) pairs.

The model (linear, convex): lossless per-phase balances, w_j = a w_i - M_P P - M_Q Q with the
120-degree pattern gamma = alpha alpha^H, losses c_loss s^H (R o gamma) s / 3 in the objective,
per-conductor current rows |s|^2 <= w I_max^2 (rotated cones, both ends), linearised VUF
|V2| <= k V1 (a cone), soft limits as in the balanced model, objective divided by the largest
cost. Branches on the HV side of a Dyn transformer enter in the LV frame with the zero sequence
projected out (Pi Z Pi, Pi = I - 1 1^T / 3).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

S_BASE_MVA = 1.0
PHASES = ("a", "b", "c")
A_OP = np.exp(2j * np.pi / 3)
ALPHA = np.array([1.0, A_OP ** 2, A_OP])         # balanced phase pattern (a, b, c)
GAMMA = np.outer(ALPHA, ALPHA.conj())            # gamma_pq = alpha_p / alpha_q
A_SEQ = np.array([[1, 1, 1], [1, A_OP ** 2, A_OP], [1, A_OP, A_OP ** 2]])  # V_abc = A V_012
PI_ZERO_SEQ = np.eye(3) - np.ones((3, 3)) / 3.0  # removes the zero sequence


def phase_from_sequence(zero: complex, positive: complex) -> np.ndarray:
    """3x3 phase-frame matrix of a symmetric element, A diag(zero, pos, pos) A^-1."""
    return A_SEQ @ np.diag([zero, positive, positive]) @ np.linalg.inv(A_SEQ)


# ---------------------------------------------------------------- network, per unit
@dataclass
class Branch3:
    kind: str                  # "line" | "transformer"
    id: int
    frm: int                   # node position (slack side)
    to: int
    z: np.ndarray              # 3x3 series impedance (pu, LV frame)
    a: float                   # 1 / |t|^2 on w_from
    rating_sq: float           # squared conductor rating (pu of the series current)
    y_from: np.ndarray = field(default_factory=lambda: np.zeros((3, 3), complex))
    y_to: np.ndarray = field(default_factory=lambda: np.zeros((3, 3), complex))
    dyn: bool = False          # a Dyn transformer (the frames change here)


def _i_base_a(vn_kv: float) -> float:
    return S_BASE_MVA * 1000.0 / (math.sqrt(3.0) * vn_kv)


def _line(line: dict, frm: int, to: int, vn_kv: float) -> Branch3:
    z_base = vn_kv ** 2 / S_BASE_MVA
    if "r_abc_ohm" in line:
        z = (np.array(line["r_abc_ohm"]) + 1j * np.array(line["x_abc_ohm"])) / z_base
    else:
        z1 = complex(line["r_ohm"], line["x_ohm"])
        z0 = complex(line.get("r0_ohm", line["r_ohm"]), line.get("x0_ohm", line["x_ohm"]))
        z = phase_from_sequence(z0, z1) / z_base
    g1, b1 = line.get("g_us", 0.0), line.get("b_us", 0.0)
    g0, b0 = line.get("g0_us", g1), line.get("b0_us", b1)
    if "b_abc_us" in line:
        # the conductance still comes from the sequence data (case format)
        y = phase_from_sequence(g0, g1).real + 1j * np.array(line["b_abc_us"])
    else:
        y = phase_from_sequence(complex(g0, b0), complex(g1, b1))
    y_half = y * 1e-6 * z_base / 2
    rating = line["i_max_a"] / _i_base_a(vn_kv)
    return Branch3("line", line["id"], frm, to, z, 1.0, rating ** 2, y_half, y_half.copy())


def _t_to_pi(z: complex, y_m: complex) -> tuple[complex, complex, complex]:
    """Pi equivalent (series, HV shunt, LV shunt) of the T model z/2 - y_m - z/2 (Kron)."""
    if y_m == 0:
        return z, 0j, 0j
    ya = yb = 2.0 / z
    d = ya + yb + y_m
    y11, y12, y22 = ya - ya * ya / d, -ya * yb / d, yb - yb * yb / d
    return 1.0 / -y12, y11 + y12, y22 + y12


def _short_circuit_pu(vk: float, vkr: float, sn_kva: float, scale: float) -> complex:
    z = vk / 100.0 * (S_BASE_MVA * 1000.0 / sn_kva) * scale
    r = vkr / 100.0 * (S_BASE_MVA * 1000.0 / sn_kva) * scale
    return complex(r, math.sqrt(max(0.0, z * z - r * r)))


def _transformer(t: dict, frm: int, to: int, vn_hv_node: float, vn_lv_node: float) -> Branch3:
    sn_kva = t["sn_kva"]
    scale = (t["vn_lv_kv"] / vn_lv_node) ** 2
    z1 = _short_circuit_pu(t["vk_percent"], t["vkr_percent"], sn_kva, scale)
    z0 = _short_circuit_pu(t.get("vk0_percent", t["vk_percent"]),
                           t.get("vkr0_percent", t["vkr_percent"]), sn_kva, scale)
    g_m = t.get("pfe_kw", 0.0) / 1000.0 / S_BASE_MVA / scale
    y_abs = t.get("i0_percent", 0.0) / 100.0 * (sn_kva / 1000.0) / S_BASE_MVA / scale
    y_m = complex(g_m, -math.sqrt(max(0.0, y_abs ** 2 - g_m ** 2)))
    z1_pi, y_hv, y_lv = _t_to_pi(z1, y_m)
    # zero sequence: the LV terminal sees the zero-sequence pi (z0 and the same magnetising
    # branch) to ground, 1 / z0_pi + y_lv0; with the positive-sequence shunt y_lv on every
    # sequence, the rest is the series element
    z0_pi, _, y_lv0 = _t_to_pi(z0, y_m)
    z0_series = 1.0 / (1.0 / z0_pi + y_lv0 - y_lv)
    ratio = t.get("tap_ratio", 1.0) * (t["vn_hv_kv"] / vn_hv_node) / (t["vn_lv_kv"] / vn_lv_node)
    i_rated_hv = sn_kva / (math.sqrt(3.0) * t["vn_hv_kv"])
    i_rated_lv = sn_kva / (math.sqrt(3.0) * t["vn_lv_kv"])
    rating = min(i_rated_hv / _i_base_a(vn_hv_node) * ratio, i_rated_lv / _i_base_a(vn_lv_node))
    dyn = t.get("vector_group", "Dyn") == "Dyn"
    return Branch3("transformer", t["id"], frm, to, phase_from_sequence(z0_series, z1_pi),
                   1.0 / ratio ** 2, rating ** 2, y_hv * np.eye(3), y_lv * np.eye(3), dyn)


def oriented_branches(case: dict) -> tuple[list[Branch3], dict[int, int], int]:
    """Branches oriented away from the slack (breadth first) in the LV frame, node position by
    id, slack position. Every branch between the slack and a Dyn transformer's HV node (and
    the transformer's HV shunt) is projected onto the positive and negative sequence."""
    pos = {n["id"]: k for k, n in enumerate(case["nodes"])}
    vn = [n["vn_kv"] for n in case["nodes"]]
    adj: dict[int, list] = {k: [] for k in range(len(vn))}
    for ln in case.get("lines", []):
        a, b = pos[ln["from_node"]], pos[ln["to_node"]]
        adj[a].append((b, "line", ln))
        adj[b].append((a, "line", ln))
    for t in case.get("transformers", []):
        a, b = pos[t["hv_node"]], pos[t["lv_node"]]
        adj[a].append((b, "transformer", t))
        adj[b].append((a, "transformer", t))
    slack = pos[case["slack"]["node"]]
    seen, queue, branches = {slack}, deque([slack]), []
    parent: dict[int, int] = {}
    while queue:
        i = queue.popleft()
        for j, kind, el in adj[i]:
            if j in seen:
                continue
            seen.add(j)
            queue.append(j)
            parent[j] = len(branches)
            branches.append(_line(el, i, j, vn[i]) if kind == "line"
                            else _transformer(el, i, j, vn[i], vn[j]))
    for b in [b for b in branches if b.dyn]:
        b.y_from = PI_ZERO_SEQ @ b.y_from @ PI_ZERO_SEQ
        node = b.frm
        while node != slack:
            up = branches[parent[node]]
            up.z = PI_ZERO_SEQ @ up.z @ PI_ZERO_SEQ
            up.y_from = PI_ZERO_SEQ @ up.y_from @ PI_ZERO_SEQ
            up.y_to = PI_ZERO_SEQ @ up.y_to @ PI_ZERO_SEQ
            node = up.frm
    return branches, pos, slack


# ---------------------------------------------------------------- cost terms (paper Table)
def cost_ev(ev: dict, t: int, t_max: int, c0: float) -> float:
    t_dep = ev.get("departure_step", 0) or t_max
    return c0 * (1.0 - min(1.0, max(0.0, ev.get("soc", 0.0)))) / max(1, t_dep - t + 1)


def cost_hp(dev: float, band: float, c_min: float, slope: float) -> tuple[float, float]:
    d = min(1.0, max(-1.0, dev / band))
    return max(c_min, slope * d), max(c_min, -slope * d)


def _tan(pf: float) -> float:
    return math.sqrt(max(0.0, 1.0 - pf * pf)) / pf


def _phase_weights(phase: str) -> list[tuple[int, float]]:
    """(phase index, per-phase pu per MW of the device) of a device on `phase`."""
    if phase == "abc":
        return [(0, 1.0), (1, 1.0), (2, 1.0)]
    return [(PHASES.index(phase), 3.0)]


# ---------------------------------------------------------------- linear model matrices
def drop_matrices(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """M_P, M_Q of w_to = a w_from - M_P P - M_Q Q (120-degree pattern)."""
    g = GAMMA * z.conj()
    return 2.0 * g.real, -2.0 * g.imag


def shunt_matrices(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """G_P, G_Q with the shunt's draw (P, Q per phase) = G w: conj(y_pq) gamma_pq (w_p + w_q)/2."""
    c = y.conj() * GAMMA
    half = np.zeros((3, 3), complex)
    for p in range(3):
        for q in range(3):
            half[p, p] += c[p, q] / 2
            half[p, q] += c[p, q] / 2
    return half.real, half.imag


def loss_matrix(z: np.ndarray) -> np.ndarray:
    """Real 6x6 H with losses (per-phase pu) = [P; Q]^T H [P; Q] = s^H (R o gamma) s."""
    k = z.real * GAMMA
    return np.block([[k.real, -k.imag], [k.imag, k.real]])


class LinearNetwork:
    """The network part of the model as sparse matrices over the flattened indices."""

    def __init__(self, case: dict):
        self.branches, self.pos, self.slack = oriented_branches(case)
        nb, nn = len(self.branches), len(case["nodes"])
        self.nb, self.nn = nb, nn
        mp, mq, gp, gq, cf, ct = ([] for _ in range(6))
        for m, b in enumerate(self.branches):
            dp, dq = drop_matrices(b.z)
            mp.append(dp)
            mq.append(dq)
            for p in range(3):
                cf.append((3 * b.frm + p, 3 * m + p))
                ct.append((3 * b.to + p, 3 * m + p))
        self.M_P, self.M_Q = sp.block_diag(mp, "csr"), sp.block_diag(mq, "csr")
        ones = np.ones(3 * nb)
        self.C_from = sp.csr_matrix((ones, tuple(zip(*cf))), shape=(3 * nn, 3 * nb))
        self.C_to = sp.csr_matrix((ones, tuple(zip(*ct))), shape=(3 * nn, 3 * nb))
        self.a = np.repeat([b.a for b in self.branches], 3)
        # shunt draw at every node-phase, linear in w: G_P w, G_Q w (y_from sits behind the
        # ratio: it sees a w_from)
        GP, GQ = sp.lil_matrix((3 * nn, 3 * nn)), sp.lil_matrix((3 * nn, 3 * nn))
        for b in self.branches:
            for node, y, scale in ((b.frm, b.y_from, b.a), (b.to, b.y_to, 1.0)):
                sp_, sq_ = shunt_matrices(y)
                GP[3 * node:3 * node + 3, 3 * node:3 * node + 3] += scale * sp_
                GQ[3 * node:3 * node + 3, 3 * node:3 * node + 3] += scale * sq_
        self.G_P, self.G_Q = GP.tocsr(), GQ.tocsr()
        self.rating_sq = np.repeat([b.rating_sq for b in self.branches], 3)
        self.keep = np.array([k for k in range(3 * nn) if k // 3 != self.slack])
        self.keep_nodes = np.array([j for j in range(nn) if j != self.slack])
        hs = [loss_matrix(b.z) for b in self.branches]
        # H = L^T L blockwise from the eigen-decomposition (Pi R Pi is only semidefinite)
        ls = []
        for h in hs:
            ev, vec = np.linalg.eigh((h + h.T) / 2)
            ls.append((vec * np.sqrt(np.maximum(ev, 0.0))).T)
        # variables ordered [P of branch m (3), Q of branch m (3)] per block: a permutation
        perm = np.concatenate([np.r_[3 * m:3 * m + 3, 3 * nb + 3 * m:3 * nb + 3 * m + 3]
                               for m in range(nb)])
        self.loss_L = sp.block_diag(ls, "csr") @ sp.csr_matrix(
            (np.ones(6 * nb), (np.arange(6 * nb), perm)), shape=(6 * nb, 6 * nb))


def node_phase_injections_mw(case: dict, pos: dict, setpoints: dict | None = None):
    """Per node-phase (flat, per-phase pu) P and Q of the households at their schedules, or at
    `setpoints` (by household id: p_ev_kw, q_ev_kvar, p_pv_kw, q_pv_kvar, p_hp_kw)."""
    nn = len(case["nodes"])
    p, q = np.zeros(3 * nn), np.zeros(3 * nn)
    for h in case.get("households", []):
        j = pos[h["node"]]
        sets = (setpoints or {}).get(h["id"], {})
        parts = [(h.get("phase", "abc"), -h.get("p_load_kw", 0.0), -h.get("q_load_kvar", 0.0))]
        if "ev" in h:
            ev = h["ev"]
            parts.append((ev.get("phase", h.get("phase", "abc")),
                          -sets.get("p_ev_kw", ev.get("p_sched_kw", 0.0)),
                          sets.get("q_ev_kvar", ev.get("q_sched_kvar", 0.0))))
        if "pv" in h:
            pv = h["pv"]
            parts.append((pv.get("phase", h.get("phase", "abc")),
                          sets.get("p_pv_kw", pv.get("p_fore_kw", 0.0)),
                          sets.get("q_pv_kvar", pv.get("q_sched_kvar", 0.0))))
        if "hp" in h:
            hp = h["hp"]
            p_hp = sets.get("p_hp_kw", hp.get("p_set_kw", 0.0))
            parts.append((hp.get("phase", h.get("phase", "abc")), -p_hp,
                          -p_hp * _tan(hp.get("pf", 0.95))))
        for phase, pk, qk in parts:
            for ph, wgt in _phase_weights(phase):
                p[3 * j + ph] += wgt * pk / 1000
                q[3 * j + ph] += wgt * qk / 1000
    return p, q


def linear_voltages(case: dict, setpoints: dict | None = None) -> np.ndarray:
    """|V| (nodes x 3, pu) of the linear model at fixed injections (no optimisation): the
    square system of balances and drops solved directly."""
    net = LinearNetwork(case)
    nb, nn = net.nb, net.nn
    p_inj, q_inj = node_phase_injections_mw(case, net.pos, setpoints)
    # unknowns x = [P (3 nb), Q (3 nb), w (3 nn)]
    n_x = 6 * nb + 3 * nn
    inc = net.C_to - net.C_from  # inflow - outflow per node-phase
    ws = case["slack"].get("vm_pu", 1.0) ** 2
    Z = lambda r, c: sp.csr_matrix((r, c))
    a_from = sp.diags(net.a) @ net.C_from.T
    rows = [
        sp.hstack([inc, Z(3 * nn, 3 * nb), -net.G_P]),   # P balance
        sp.hstack([Z(3 * nn, 3 * nb), inc, -net.G_Q]),   # Q balance
        sp.hstack([net.M_P, net.M_Q, net.C_to.T - a_from]),  # drop: w_to - a w_from + M s = 0
    ]
    A = sp.vstack(rows).tocsr()
    rhs = np.concatenate([-p_inj, -q_inj, np.zeros(3 * nb)])
    slack_cols = 6 * nb + np.arange(3 * net.slack, 3 * net.slack + 3)
    # balances of the slack are not equations; its w is fixed
    keep_rows = np.concatenate([net.keep, 3 * nn + net.keep, 6 * nn + np.arange(3 * nb)])
    free = np.setdiff1d(np.arange(n_x), slack_cols)
    rhs = rhs - A[:, slack_cols] @ np.full(3, ws)
    A = A[keep_rows][:, free]
    x = np.empty(n_x)
    x[slack_cols] = ws
    x[free] = spla.spsolve(A.tocsc(), rhs[keep_rows])
    return np.sqrt(np.maximum(x[6 * nb:], 0.0)).reshape(nn, 3)


# ---------------------------------------------------------------- the model
class ReferenceLinDist3Flow:
    """The three-phase coordination model of one step, solved with Clarabel."""

    def __init__(self, case: dict, slack_penalty: float = 1e5):
        self.case = case
        self.slack_penalty = slack_penalty
        self.net = LinearNetwork(case)
        hh = case.get("households", [])
        self.hh_ids = [h["id"] for h in hh]
        self.ev_idx = [k for k, h in enumerate(hh) if "ev" in h]
        self.pv_idx = [k for k, h in enumerate(hh) if "pv" in h]
        self.hp_idx = [k for k, h in enumerate(hh) if "hp" in h]
        self._build(case)

    def _device_matrix(self, idx: list[int], kind: str) -> sp.csr_matrix:
        """Incidence node-phase x device (per-phase pu per MW of the device)."""
        hh = self.case["households"]
        rows, cols, vals = [], [], []
        for c, k in enumerate(idx):
            h = hh[k]
            j = self.net.pos[h["node"]]
            for ph, wgt in _phase_weights(h[kind].get("phase", h.get("phase", "abc"))):
                rows.append(3 * j + ph)
                cols.append(c)
                vals.append(wgt)
        return sp.csr_matrix((vals, (rows, cols)), shape=(3 * self.net.nn, len(idx)))

    def _devices(self, hh: list[dict]):
        """The devices of each kind, their node-phase matrices, ratings (MVA) and tan(phi)."""
        ev = [hh[k]["ev"] for k in self.ev_idx]
        pv = [hh[k]["pv"] for k in self.pv_idx]
        hp = [hh[k]["hp"] for k in self.hp_idx]
        E, PV, HP = (self._device_matrix(self.ev_idx, "ev"), self._device_matrix(self.pv_idx, "pv"),
                     self._device_matrix(self.hp_idx, "hp"))
        s_ev = np.array([d.get("s_kva", 3.68) / 1000 for d in ev])
        s_pv = np.array([d.get("s_kva", 4.5) / 1000 for d in pv])
        tan_ev = np.array([_tan(d.get("pf_min", 0.9)) for d in ev])
        tan_pv = np.array([_tan(d.get("pf_min", 0.9)) for d in pv])
        tan_hp = np.array([_tan(d.get("pf", 0.95)) for d in hp])
        return ev, pv, hp, E, PV, HP, s_ev, s_pv, tan_ev, tan_pv, tan_hp

    def _build(self, case: dict) -> None:
        hh = case.get("households", [])
        net = self.net
        nb, nn = net.nb, net.nn
        costs = {"c_loss": 32.0, "c_pv": 200.0, "c0_ev": 1440.0, "c_hp_min": 10.0,
                 "c_hp_slope": 150.0, **case.get("costs", {})}
        step = {"t": 1, "t_max": 96, **case.get("step", {})}
        lim = {"v_min_pu": 0.9, "v_max_pu": 1.1, "loading_max_percent": 100.0,
               **case.get("limits", {})}
        ev, pv, hp, E, PV, HP, s_ev, s_pv, tan_ev, tan_pv, tan_hp = self._devices(hh)
        p_sched = np.array([d.get("p_sched_kw", 0.0) / 1000 for d in ev])
        p_fore = np.array([d.get("p_fore_kw", 0.0) / 1000 for d in pv])
        p_set = np.array([d.get("p_set_kw", 0.0) / 1000 for d in hp])
        p_hp_max = np.array([d["p_max_kw"] / 1000 for d in hp])
        c_ev = np.array([cost_ev(d, step["t"], step["t_max"], costs["c0_ev"]) for d in ev])
        c_pv = np.full(len(pv), costs["c_pv"])
        c_hp = [cost_hp(d.get("temp_dev_degc", 0.0), d.get("temp_band_degc", 5.0),
                        costs["c_hp_min"], costs["c_hp_slope"]) for d in hp]
        c_up, c_dn = np.array([c[0] for c in c_hp]), np.array([c[1] for c in c_hp])
        self.c_max = c_max = max(1e-6, costs["c_loss"], *c_ev, *c_pv, *c_up, *c_dn)
        ne, npv, nh = len(ev), len(pv), len(hp)

        # base loads alone (devices are variables)
        base = {h["id"]: {"p_ev_kw": 0.0, "q_ev_kvar": 0.0, "p_pv_kw": 0.0, "q_pv_kvar": 0.0,
                          "p_hp_kw": 0.0} for h in hh}
        p_base, q_base = node_phase_injections_mw(case, net.pos, base)

        self.P, self.Q = cp.Variable(3 * nb), cp.Variable(3 * nb)
        self.w = cp.Variable(3 * nn)
        self.p_ev, self.q_ev = cp.Variable(ne, nonneg=True), cp.Variable(ne)
        self.p_pv, self.q_pv = cp.Variable(npv, nonneg=True), cp.Variable(npv)
        self.p_hp = cp.Variable(nh, nonneg=True)
        self.up, self.dn = cp.Variable(nh, nonneg=True), cp.Variable(nh, nonneg=True)
        self.s_lo, self.s_hi = cp.Variable(3 * nn, nonneg=True), cp.Variable(3 * nn, nonneg=True)
        # one loading slack per branch and phase for both ends, as in the balanced model
        self.s_l = cp.Variable(3 * nb, nonneg=True)
        vuf = lim.get("vuf_max_percent")
        self.s_vuf = cp.Variable(nn, nonneg=True) if vuf is not None else None

        inj_p = p_base + PV @ self.p_pv - E @ self.p_ev - HP @ self.p_hp
        inj_q = q_base + PV @ self.q_pv + E @ self.q_ev - HP @ cp.multiply(tan_hp, self.p_hp)
        inc = net.C_to - net.C_from
        keep = net.keep
        w_from_eff = cp.multiply(net.a, net.C_from.T @ self.w)
        w_to = net.C_to.T @ self.w
        frac_sq = (lim["loading_max_percent"] / 100) ** 2
        t_from = cp.multiply(net.rating_sq, frac_sq + self.s_l)
        t_to = t_from
        cons = [
            (inc @ self.P + inj_p - net.G_P @ self.w)[keep] == 0,
            (inc @ self.Q + inj_q - net.G_Q @ self.w)[keep] == 0,
            w_to == w_from_eff - net.M_P @ self.P - net.M_Q @ self.Q,
            self.w[3 * net.slack:3 * net.slack + 3] == case["slack"].get("vm_pu", 1.0) ** 2,
            (self.w + self.s_lo)[keep] >= lim["v_min_pu"] ** 2,
            (self.w - self.s_hi)[keep] <= lim["v_max_pu"] ** 2,
            # |s|^2 <= w x rating^2 (frac^2 + slack) at both ends, as rotated cones
            cp.SOC(t_from + w_from_eff, cp.vstack([2 * self.P, 2 * self.Q, t_from - w_from_eff]), axis=0),
            cp.SOC(t_to + w_to, cp.vstack([2 * self.P, 2 * self.Q, t_to - w_to]), axis=0),
            self.p_ev <= p_sched, self.p_pv <= p_fore, self.p_hp <= p_hp_max,
            self.up >= self.p_hp - p_set, self.dn >= p_set - self.p_hp,
        ]
        if ne:
            cons += [cp.SOC(s_ev, cp.vstack([self.p_ev, self.q_ev]), axis=0),
                     cp.abs(self.q_ev) <= cp.multiply(tan_ev, self.p_ev)]
        if npv:
            cons += [cp.SOC(s_pv, cp.vstack([self.p_pv, self.q_pv]), axis=0),
                     cp.abs(self.q_pv) <= cp.multiply(tan_pv, self.p_pv)]
        if vuf is not None:
            kn = net.keep_nodes
            m = [(1 + self.w[3 * kn + p]) / 2 for p in range(3)]   # |V| to first order
            v1 = (m[0] + m[1] + m[2]) / 3
            re_v2 = (m[0] - m[1] / 2 - m[2] / 2) / 3
            im_v2 = (math.sqrt(3) / 2) * (m[1] - m[2]) / 3
            cons.append(cp.SOC(vuf / 100 * v1 + self.s_vuf[kn], cp.vstack([re_v2, im_v2]), axis=0))
        self.loss_pu = cp.sum_squares(net.loss_L @ cp.hstack([self.P, self.Q]))
        slacks = cp.sum(self.s_lo[keep]) + cp.sum(self.s_hi[keep]) + cp.sum(self.s_l)
        if vuf is not None:
            slacks = slacks + cp.sum(self.s_vuf[net.keep_nodes])
        objective = (costs["c_loss"] * self.loss_pu / 3
                     + c_ev @ (p_sched - self.p_ev) + c_pv @ (p_fore - self.p_pv)
                     + c_up @ self.up + c_dn @ self.dn) / c_max + self.slack_penalty * slacks
        self.problem = cp.Problem(cp.Minimize(objective), cons)

    def solve(self, **solver_options) -> dict:
        # tolerances as the balanced reference (Clarabel's defaults are ~5e-6 relative off)
        opts = {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12,
                "equilibrate_enable": False, **solver_options}
        self.problem.solve(solver=cp.CLARABEL, **opts)
        return self.result()

    def result(self) -> dict:
        """Objective (EUR/h), set-points by household id (kW, kvar), model |V| per node and
        phase (pu), slacks by element and phase."""
        case, net = self.case, self.net
        hh = case.get("households", [])
        out = {h["id"]: {} for h in hh}
        for j, k in enumerate(self.ev_idx):
            out[hh[k]["id"]].update(p_ev_kw=1000 * self.p_ev.value[j], q_ev_kvar=1000 * self.q_ev.value[j])
        for j, k in enumerate(self.pv_idx):
            out[hh[k]["id"]].update(p_pv_kw=1000 * self.p_pv.value[j], q_pv_kvar=1000 * self.q_pv.value[j])
        for j, k in enumerate(self.hp_idx):
            out[hh[k]["id"]].update(p_hp_kw=1000 * self.p_hp.value[j])
        node_ids = [n["id"] for n in case["nodes"]]
        keys = [(b.kind, b.id) for b in net.branches]
        s_lo = self.s_lo.value.reshape(-1, 3)
        s_hi = self.s_hi.value.reshape(-1, 3)
        s_l = self.s_l.value.reshape(-1, 3)
        return {
            "status": self.problem.status,
            "objective_eur_per_h": self.problem.value * self.c_max,
            "losses_kw": 1000 * self.loss_pu.value / 3,
            "households": out,
            "vm_pu": {node_ids[j]: np.sqrt(np.maximum(self.w.value[3 * j:3 * j + 3], 0.0))
                      for j in range(net.nn)},
            "s_lo": {node_ids[j]: s_lo[j] for j in net.keep_nodes},
            "s_hi": {node_ids[j]: s_hi[j] for j in net.keep_nodes},
            "s_l": {keys[m]: s_l[m] for m in range(net.nb)},
            "s_vuf": ({node_ids[j]: self.s_vuf.value[j] for j in net.keep_nodes}
                      if self.s_vuf is not None else {}),
        }


def with_setpoints(case: dict, households: dict) -> dict:
    """A copy of the case whose schedules are the set-points (for the exact power flow)."""
    import copy
    out = copy.deepcopy(case)
    for h in out.get("households", []):
        s = households.get(h["id"], {})
        if "ev" in h and "p_ev_kw" in s:
            h["ev"]["p_sched_kw"] = max(0.0, s["p_ev_kw"])
            h["ev"]["q_sched_kvar"] = s["q_ev_kvar"]
        if "pv" in h and "p_pv_kw" in s:
            h["pv"]["p_fore_kw"] = max(0.0, s["p_pv_kw"])
            h["pv"]["q_sched_kvar"] = s["q_pv_kvar"]
        if "hp" in h and "p_hp_kw" in s:
            h["hp"]["p_set_kw"] = min(h["hp"]["p_max_kw"], max(0.0, s["p_hp_kw"]))
    return out


# ---------------------------------------------------------------- parametrised (DPP) variant
class ParametricLinDist3Flow(ReferenceLinDist3Flow):
    """The same model with the step's data as ``cp.Parameter``s (DPP), for timing a re-solve
    that skips CVXPY's canonicalisation: base loads per node-phase, EV schedules, PV forecasts,
    HP set-points, the costs (already divided by the largest one), the voltage bounds per
    node-phase, the loading limit per branch-phase, the VUF limit and the slack voltage. The
    structure (grid, households, device ratings and power factors, which devices exist, whether
    a VUF limit exists) is fixed at construction; ``set_step(case)`` takes the values of any
    case with that structure, ``solve(case)`` sets them and solves.

    The objective is the base model's written DPP-compatibly: c (p_sched - p) becomes
    -c p + (c p_sched, one constant parameter), every cost scaled by the largest before it
    becomes a parameter value. Same optimum and objective as ``ReferenceLinDist3Flow``."""

    def _build(self, case: dict) -> None:
        hh = case.get("households", [])
        net = self.net
        nb, nn = net.nb, net.nn
        ev, pv, hp, E, PV, HP, s_ev, s_pv, tan_ev, tan_pv, tan_hp = self._devices(hh)
        p_hp_max = np.array([d["p_max_kw"] / 1000 for d in hp])
        ne, npv, nh = len(ev), len(pv), len(hp)

        par = cp.Parameter
        self.p_base, self.q_base = par(3 * nn), par(3 * nn)
        self.p_sched, self.p_fore = par(ne, nonneg=True), par(npv, nonneg=True)
        self.p_set = par(nh, nonneg=True)
        self.c_ev, self.c_pv = par(ne, nonneg=True), par(npv, nonneg=True)
        self.c_up, self.c_dn = par(nh, nonneg=True), par(nh, nonneg=True)
        self.c_loss = par(nonneg=True)
        self.obj_const = par()
        self.w_min, self.w_max = par(3 * nn, nonneg=True), par(3 * nn, nonneg=True)
        self.frac_sq = par(3 * nb, nonneg=True)
        self.w_slack = par(nonneg=True)
        self.has_vuf = case.get("limits", {}).get("vuf_max_percent") is not None
        self.vuf_k = par(nonneg=True) if self.has_vuf else None

        self.P, self.Q = cp.Variable(3 * nb), cp.Variable(3 * nb)
        self.w = cp.Variable(3 * nn)
        self.p_ev, self.q_ev = cp.Variable(ne, nonneg=True), cp.Variable(ne)
        self.p_pv, self.q_pv = cp.Variable(npv, nonneg=True), cp.Variable(npv)
        self.p_hp = cp.Variable(nh, nonneg=True)
        self.up, self.dn = cp.Variable(nh, nonneg=True), cp.Variable(nh, nonneg=True)
        self.s_lo, self.s_hi = cp.Variable(3 * nn, nonneg=True), cp.Variable(3 * nn, nonneg=True)
        self.s_l = cp.Variable(3 * nb, nonneg=True)
        self.s_vuf = cp.Variable(nn, nonneg=True) if self.has_vuf else None

        inj_p = self.p_base + PV @ self.p_pv - E @ self.p_ev - HP @ self.p_hp
        inj_q = self.q_base + PV @ self.q_pv + E @ self.q_ev - HP @ cp.multiply(tan_hp, self.p_hp)
        inc = net.C_to - net.C_from
        keep = net.keep
        w_from_eff = cp.multiply(net.a, net.C_from.T @ self.w)
        w_to = net.C_to.T @ self.w
        t_lim = cp.multiply(net.rating_sq, self.frac_sq + self.s_l)
        cons = [
            (inc @ self.P + inj_p - net.G_P @ self.w)[keep] == 0,
            (inc @ self.Q + inj_q - net.G_Q @ self.w)[keep] == 0,
            w_to == w_from_eff - net.M_P @ self.P - net.M_Q @ self.Q,
            self.w[3 * net.slack:3 * net.slack + 3] == self.w_slack,
            (self.w + self.s_lo)[keep] >= self.w_min[keep],
            (self.w - self.s_hi)[keep] <= self.w_max[keep],
            cp.SOC(t_lim + w_from_eff, cp.vstack([2 * self.P, 2 * self.Q, t_lim - w_from_eff]), axis=0),
            cp.SOC(t_lim + w_to, cp.vstack([2 * self.P, 2 * self.Q, t_lim - w_to]), axis=0),
            self.p_ev <= self.p_sched, self.p_pv <= self.p_fore, self.p_hp <= p_hp_max,
            self.up >= self.p_hp - self.p_set, self.dn >= self.p_set - self.p_hp,
        ]
        if ne:
            cons += [cp.SOC(s_ev, cp.vstack([self.p_ev, self.q_ev]), axis=0),
                     cp.abs(self.q_ev) <= cp.multiply(tan_ev, self.p_ev)]
        if npv:
            cons += [cp.SOC(s_pv, cp.vstack([self.p_pv, self.q_pv]), axis=0),
                     cp.abs(self.q_pv) <= cp.multiply(tan_pv, self.p_pv)]
        if self.has_vuf:
            kn = net.keep_nodes
            m = [(1 + self.w[3 * kn + p]) / 2 for p in range(3)]
            v1 = (m[0] + m[1] + m[2]) / 3
            re_v2 = (m[0] - m[1] / 2 - m[2] / 2) / 3
            im_v2 = (math.sqrt(3) / 2) * (m[1] - m[2]) / 3
            cons.append(cp.SOC(self.vuf_k * v1 + self.s_vuf[kn], cp.vstack([re_v2, im_v2]), axis=0))
        self.loss_pu = cp.sum_squares(net.loss_L @ cp.hstack([self.P, self.Q]))
        slacks = cp.sum(self.s_lo[keep]) + cp.sum(self.s_hi[keep]) + cp.sum(self.s_l)
        if self.has_vuf:
            slacks = slacks + cp.sum(self.s_vuf[net.keep_nodes])
        objective = (self.c_loss * self.loss_pu / 3 - self.c_ev @ self.p_ev
                     - self.c_pv @ self.p_pv + self.c_up @ self.up + self.c_dn @ self.dn
                     + self.obj_const + self.slack_penalty * slacks)
        self.problem = cp.Problem(cp.Minimize(objective), cons)
        self.set_step(case)

    def set_step(self, case: dict, *, v_min_pu=None, v_max_pu=None,
                 loading_max_percent=None) -> None:
        """Parameter values from `case` (same structure as at construction). `v_min_pu`,
        `v_max_pu` ((nodes, 3) arrays, case node order) and `loading_max_percent` ((branches,
        3), the reference's branch order) override the case's limits per phase (a tightened
        bound as a re-check round sets it)."""
        self.case = case
        hh = case.get("households", [])
        net = self.net
        costs = {"c_loss": 32.0, "c_pv": 200.0, "c0_ev": 1440.0, "c_hp_min": 10.0,
                 "c_hp_slope": 150.0, **case.get("costs", {})}
        step = {"t": 1, "t_max": 96, **case.get("step", {})}
        lim = {"v_min_pu": 0.9, "v_max_pu": 1.1, "loading_max_percent": 100.0,
               **case.get("limits", {})}
        ev = [hh[k]["ev"] for k in self.ev_idx]
        pv = [hh[k]["pv"] for k in self.pv_idx]
        hp = [hh[k]["hp"] for k in self.hp_idx]
        p_sched = np.array([d.get("p_sched_kw", 0.0) / 1000 for d in ev])
        p_fore = np.array([d.get("p_fore_kw", 0.0) / 1000 for d in pv])
        p_set = np.array([d.get("p_set_kw", 0.0) / 1000 for d in hp])
        c_ev = np.array([cost_ev(d, step["t"], step["t_max"], costs["c0_ev"]) for d in ev])
        c_pv = np.full(len(pv), costs["c_pv"])
        c_hp = [cost_hp(d.get("temp_dev_degc", 0.0), d.get("temp_band_degc", 5.0),
                        costs["c_hp_min"], costs["c_hp_slope"]) for d in hp]
        c_up, c_dn = np.array([c[0] for c in c_hp]), np.array([c[1] for c in c_hp])
        self.c_max = c_max = max(1e-6, costs["c_loss"], *c_ev, *c_pv, *c_up, *c_dn)
        base = {h["id"]: {"p_ev_kw": 0.0, "q_ev_kvar": 0.0, "p_pv_kw": 0.0, "q_pv_kvar": 0.0,
                          "p_hp_kw": 0.0} for h in hh}
        self.p_base.value, self.q_base.value = node_phase_injections_mw(case, net.pos, base)
        self.p_sched.value, self.p_fore.value, self.p_set.value = p_sched, p_fore, p_set
        self.c_ev.value, self.c_pv.value = c_ev / c_max, c_pv / c_max
        self.c_up.value, self.c_dn.value = c_up / c_max, c_dn / c_max
        self.c_loss.value = costs["c_loss"] / c_max
        self.obj_const.value = float(c_ev @ p_sched + c_pv @ p_fore) / c_max
        v_lo = np.full((net.nn, 3), lim["v_min_pu"]) if v_min_pu is None else np.asarray(v_min_pu)
        v_hi = np.full((net.nn, 3), lim["v_max_pu"]) if v_max_pu is None else np.asarray(v_max_pu)
        self.w_min.value = (v_lo ** 2).ravel()
        self.w_max.value = (v_hi ** 2).ravel()
        frac = (np.full((net.nb, 3), lim["loading_max_percent"]) if loading_max_percent is None
                else np.asarray(loading_max_percent)) / 100
        self.frac_sq.value = (frac ** 2).ravel()
        self.w_slack.value = case["slack"].get("vm_pu", 1.0) ** 2
        if self.has_vuf:
            self.vuf_k.value = lim["vuf_max_percent"] / 100

    def solve(self, case: dict | None = None, **solver_options) -> dict:
        if case is not None:
            self.set_step(case)
        return super().solve(**solver_options)


def unmet_limits(result: dict, tol: float = 1e-7) -> set:
    """The limits a solved reference leaves unmet: {(kind, element, id, phase)} with the kind
    and element names of dercoord's violations ("under_voltage" / "over_voltage" of a node,
    "overloading" of a line or transformer, "unbalance" of a node with phase None), every soft
    slack above `tol` (in its own unit: w for the voltages, the squared fraction of the rating
    for the currents, the VUF fraction)."""
    out = set()
    for kind, name in (("s_lo", "under_voltage"), ("s_hi", "over_voltage")):
        for node, s in result[kind].items():
            out |= {(name, "node", node, PHASES[p]) for p in range(3) if s[p] > tol}
    for (element, bid), s in result["s_l"].items():
        out |= {("overloading", element, bid, PHASES[p]) for p in range(3) if s[p] > tol}
    out |= {("unbalance", "node", node, None) for node, s in result["s_vuf"].items() if s > tol}
    return out


def with_setpoints_for_power_flow(case: dict, households: dict) -> dict:
    """``with_setpoints``, with every EV / PV rating raised to its set-point's apparent power
    where the solver left the set-point on the rating circle a rounding error outside it (the
    case format refuses a schedule above the rating; the power flow does not use the
    rating)."""
    out = with_setpoints(case, households)
    for h in out.get("households", []):
        for kind, p_key, default in (("ev", "p_sched_kw", 3.68), ("pv", "p_fore_kw", 4.5)):
            if kind in h:
                d = h[kind]
                s = math.hypot(d.get(p_key, 0.0), d.get("q_sched_kvar", 0.0))
                if s > d.get("s_kva", default):
                    d["s_kva"] = s * (1 + 1e-12) + 1e-12
    return out
