"""An independent implementation of the coordination SOCP (model.md section 3) in CVXPY.

Test-only reference for ``dercoord.run_step``: it reads the case dict (case format v1) and does
its own per-unit conversion, tree orientation, cost terms and model, sharing no code with the
C++ engine. Solved with Clarabel as a conic program (the cone P^2 + Q^2 <= l v as a rotated
second-order cone), so it checks the Ipopt NLP formulation from the other side.

Per-unit: 1 MVA; node base = its ``vn_kv``; ``l`` is the squared current through the series
impedance; transformers follow pandapower (impedance referred to the LV node, ratio
``t = tap_ratio (vn_hv/vn_hv_node)/(vn_lv/vn_lv_node)`` entering as ``v_from / t^2``).
Shunts: line charging (``g_us``, ``b_us``, half at each end) and the transformer's magnetising
branch (pandapower's T model, reduced here to its pi equivalent by Kron reduction) draw
``conj(y) |V|^2`` in the node balances, and the loading limits act on both terminal currents.
Soft limits and objective scaling mirror ``socp_model.hpp`` (penalty = slack_penalty x the
largest cost, objective divided by the largest cost).

The problem is built with parameters (DPP), so ``ReferenceSocp.solve(case)`` can re-solve a
new step of the same grid without canonicalising again.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

S_BASE_MVA = 1.0


# ---------------------------------------------------------------- network, per unit
@dataclass
class Branch:
    kind: str          # "line" | "transformer"
    id: int
    frm: int           # node position (slack side)
    to: int
    r_pu: float        # series impedance of the pi equivalent
    x_pu: float
    a: float           # 1 / |t|^2 on v_from
    l_rating: float    # squared rating in pu of the series current
    y_from: complex = 0j  # pi shunts (pu); y_from sits behind the ideal ratio (voltage^2 a v_from)
    y_to: complex = 0j
    rating_from_sq: float = 0.0  # squared rated current at each terminal, series-current base
    rating_to_sq: float = 0.0


def _i_base_a(vn_kv: float) -> float:
    return S_BASE_MVA * 1000.0 / (math.sqrt(3.0) * vn_kv)


def _line_branch(line: dict, frm: int, to: int, vn_kv: float) -> Branch:
    z_base = vn_kv ** 2 / S_BASE_MVA
    rating = line["i_max_a"] / _i_base_a(vn_kv)
    y_half = complex(line.get("g_us", 0.0), line.get("b_us", 0.0)) * 1e-6 * z_base / 2
    return Branch("line", line["id"], frm, to, line["r_ohm"] / z_base, line["x_ohm"] / z_base,
                  1.0, rating ** 2, y_half, y_half, rating ** 2, rating ** 2)


def _t_to_pi(z: complex, y_m: complex) -> tuple[complex, complex, complex]:
    """Pi equivalent (series z, shunt at HV end, shunt at LV end) of the T model z/2 - y_m - z/2
    by Kron-reducing the middle node of its 3x3 admittance matrix."""
    if y_m == 0:
        return z, 0j, 0j
    ya = yb = 2.0 / z
    d = ya + yb + y_m
    y11, y12, y22 = ya - ya * ya / d, -ya * yb / d, yb - yb * yb / d
    return 1.0 / -y12, y11 + y12, y22 + y12


def _trafo_branch(t: dict, frm: int, to: int, vn_hv_node: float, vn_lv_node: float) -> Branch:
    sn_kva = t["sn_kva"]
    scale = (t["vn_lv_kv"] / vn_lv_node) ** 2
    z = t["vk_percent"] / 100.0 * (S_BASE_MVA * 1000.0 / sn_kva) * scale
    r = t["vkr_percent"] / 100.0 * (S_BASE_MVA * 1000.0 / sn_kva) * scale
    x = math.sqrt(max(0.0, z * z - r * r))
    g_m = t.get("pfe_kw", 0.0) / 1000.0 / S_BASE_MVA / scale
    y_abs = t.get("i0_percent", 0.0) / 100.0 * (sn_kva / 1000.0) / S_BASE_MVA / scale
    z_pi, y_from, y_to = _t_to_pi(complex(r, x), complex(g_m, -math.sqrt(max(0.0, y_abs ** 2 - g_m ** 2))))
    ratio = t.get("tap_ratio", 1.0) * (t["vn_hv_kv"] / vn_hv_node) / (t["vn_lv_kv"] / vn_lv_node)
    i_rated_hv = sn_kva / (math.sqrt(3.0) * t["vn_hv_kv"])
    i_rated_lv = sn_kva / (math.sqrt(3.0) * t["vn_lv_kv"])
    r_hv = i_rated_hv / _i_base_a(vn_hv_node) * ratio
    r_lv = i_rated_lv / _i_base_a(vn_lv_node)
    return Branch("transformer", t["id"], frm, to, z_pi.real, z_pi.imag, 1.0 / ratio ** 2,
                  min(r_hv, r_lv) ** 2, y_from, y_to, r_hv ** 2, r_lv ** 2)


def oriented_branches(case: dict) -> tuple[list[Branch], dict[int, int], int]:
    """Branches oriented away from the slack (breadth first), node position by id, slack pos."""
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
    seen = {slack}
    queue = deque([slack])
    branches = []
    while queue:
        i = queue.popleft()
        for j, kind, el in adj[i]:
            if j in seen:
                continue
            seen.add(j)
            queue.append(j)
            if kind == "line":
                branches.append(_line_branch(el, i, j, vn[i]))
            else:
                branches.append(_trafo_branch(el, i, j, vn[i], vn[j]))
    return branches, pos, slack


# ---------------------------------------------------------------- cost terms (paper Table)
def cost_ev(soc: float, t: int, t_max: int, c0: float) -> float:
    return c0 * (1.0 - min(1.0, max(0.0, soc))) / max(1, t_max - t + 1)


def cost_hp(dev: float, band: float, c_min: float, slope: float) -> tuple[float, float]:
    d = min(1.0, max(-1.0, dev / band))
    return max(c_min, slope * d), max(c_min, -slope * d)


def _tan(pf: float) -> float:
    return math.sqrt(max(0.0, 1.0 - pf * pf)) / pf


# ---------------------------------------------------------------- the model
class ReferenceSocp:
    """The SOCP of one grid and household set; parameters carry the step's data."""

    def __init__(self, case: dict, slack_penalty: float = 1e5):
        self.slack_penalty = slack_penalty
        self.branches, self.pos, self.slack = oriented_branches(case)
        self.n_nodes = len(case["nodes"])
        hh = case.get("households", [])
        self.hh_ids = [h["id"] for h in hh]
        self.ev_idx = [k for k, h in enumerate(hh) if "ev" in h]
        self.pv_idx = [k for k, h in enumerate(hh) if "pv" in h]
        self.hp_idx = [k for k, h in enumerate(hh) if "hp" in h]
        self._build(case)

    # incidence of household devices -> node rows (non-slack nodes only)
    def _node_matrix(self, hh_nodes: list[int], idx: list[int]) -> sp.csr_matrix:
        rows = [self.pos[hh_nodes[k]] for k in idx]
        return sp.csr_matrix((np.ones(len(idx)), (rows, range(len(idx)))),
                             shape=(self.n_nodes, len(idx)))

    def _build(self, case: dict) -> None:
        hh = case.get("households", [])
        br = self.branches
        nb, nn = len(br), self.n_nodes
        r = np.array([b.r_pu for b in br])
        x = np.array([b.x_pu for b in br])
        a = np.array([b.a for b in br])
        self.l_rating = np.array([b.l_rating for b in br])
        frm = np.array([b.frm for b in br])
        to = np.array([b.to for b in br])
        # C[j, b] = 1 if branch b leaves node j; T[j, b] = 1 if b enters j
        C = sp.csr_matrix((np.ones(nb), (frm, range(nb))), shape=(nn, nb))
        T = sp.csr_matrix((np.ones(nb), (to, range(nb))), shape=(nn, nb))
        nodes = [h["node"] for h in hh]
        E, PV, HP = (self._node_matrix(nodes, self.ev_idx), self._node_matrix(nodes, self.pv_idx),
                     self._node_matrix(nodes, self.hp_idx))
        ne, npv, nh = len(self.ev_idx), len(self.pv_idx), len(self.hp_idx)
        s_ev = np.array([hh[k]["ev"].get("s_kva", 3.68) / 1000 for k in self.ev_idx])
        s_pv = np.array([hh[k]["pv"].get("s_kva", 4.5) / 1000 for k in self.pv_idx])
        tan_ev = np.array([_tan(hh[k]["ev"].get("pf_min", 0.9)) for k in self.ev_idx])
        tan_pv = np.array([_tan(hh[k]["pv"].get("pf_min", 0.9)) for k in self.pv_idx])
        tan_hp = np.array([_tan(hh[k]["hp"].get("pf", 0.95)) for k in self.hp_idx])
        p_hp_max = np.array([hh[k]["hp"]["p_max_kw"] / 1000 for k in self.hp_idx])
        keep = np.array([j for j in range(nn) if j != self.slack])  # non-slack positions

        self.P, self.Q, self.l = cp.Variable(nb), cp.Variable(nb), cp.Variable(nb, nonneg=True)
        self.v = cp.Variable(nn, nonneg=True)
        self.p_ev, self.q_ev = cp.Variable(ne, nonneg=True), cp.Variable(ne)
        self.p_pv, self.q_pv = cp.Variable(npv, nonneg=True), cp.Variable(npv)
        self.p_hp = cp.Variable(nh, nonneg=True)
        self.up, self.dn = cp.Variable(nh, nonneg=True), cp.Variable(nh, nonneg=True)
        self.s_lo, self.s_hi = cp.Variable(nn, nonneg=True), cp.Variable(nn, nonneg=True)
        self.s_l = cp.Variable(nb, nonneg=True)

        par = cp.Parameter
        self.p_load, self.q_load = par(nn), par(nn)
        self.p_sched, self.p_fore, self.p_set = par(ne, nonneg=True), par(npv, nonneg=True), par(nh, nonneg=True)
        self.c_ev, self.c_pv = par(ne, nonneg=True), par(npv, nonneg=True)
        self.c_up, self.c_dn = par(nh, nonneg=True), par(nh, nonneg=True)
        self.c_loss = par(nonneg=True)
        self.obj_const = par()
        self.penalty = par(nonneg=True)
        self.v_min_sq, self.v_max_sq = par(nn, nonneg=True), par(nn, nonneg=True)
        self.l_max_frac_sq = par(nb, nonneg=True)
        self.v_slack = par(nonneg=True)

        inj_p = PV @ self.p_pv - E @ self.p_ev - HP @ self.p_hp - self.p_load
        inj_q = PV @ self.q_pv + E @ self.q_ev - HP @ cp.multiply(tan_hp, self.p_hp) - self.q_load
        w = cp.multiply(a, self.v[frm])
        y_from = np.array([b.y_from for b in br])
        y_to = np.array([b.y_to for b in br])
        rf2 = np.array([b.rating_from_sq for b in br])
        rt2 = np.array([b.rating_to_sq for b in br])
        # power drawn by the pi shunts: conj(y) |V|^2 at each end
        shunt_p = C @ cp.multiply(y_from.real, w) + T @ cp.multiply(y_to.real, self.v[to])
        shunt_q = -(C @ cp.multiply(y_from.imag, w) + T @ cp.multiply(y_to.imag, self.v[to]))
        # (17) at both terminals, as a fraction of the rating squared: |I_s + y_f V_from'|^2 and
        # |I_s - y_t V_to|^2 expanded with l = |I_s|^2 and the series end powers S and S - z l
        self.load_from = cp.multiply(1.0 / rf2, self.l + 2 * (cp.multiply(y_from.real, self.P)
                                                              - cp.multiply(y_from.imag, self.Q))
                                     + cp.multiply(np.abs(y_from) ** 2, w))
        self.load_to = cp.multiply(1.0 / rt2, self.l - 2 * (
            cp.multiply(y_to.real, self.P - cp.multiply(r, self.l))
            - cp.multiply(y_to.imag, self.Q - cp.multiply(x, self.l)))
            + cp.multiply(np.abs(y_to) ** 2, self.v[to]))
        cons = [
            # (12)/(13): injection = out - (in - losses) + shunts
            (inj_p - (C @ self.P - T @ (self.P - cp.multiply(r, self.l))) - shunt_p)[keep] == 0,
            (inj_q - (C @ self.Q - T @ (self.Q - cp.multiply(x, self.l))) - shunt_q)[keep] == 0,
            # (14)
            self.v[to] == w - 2 * (cp.multiply(r, self.P) + cp.multiply(x, self.Q))
            + cp.multiply(r ** 2 + x ** 2, self.l),
            # (15) rotated cone P^2 + Q^2 <= l w
            cp.SOC(self.l + w, cp.vstack([2 * self.P, 2 * self.Q, self.l - w]), axis=0),
            self.v[self.slack] == self.v_slack,
            (self.v + self.s_lo)[keep] >= self.v_min_sq[keep],
            (self.v - self.s_hi)[keep] <= self.v_max_sq[keep],
            # (17) at both terminals: |I_s + y_f V_from'|^2 and |I_s - y_t V_to|^2 expanded with
            # l = |I_s|^2 and the series end powers S and S - z l
            self.load_from - self.s_l <= self.l_max_frac_sq,
            self.load_to - self.s_l <= self.l_max_frac_sq,
            self.p_ev <= self.p_sched, self.p_pv <= self.p_fore, self.p_hp <= p_hp_max,
            self.up >= self.p_hp - self.p_set, self.dn >= self.p_set - self.p_hp,
        ]
        if ne:
            cons += [cp.SOC(s_ev, cp.vstack([self.p_ev, self.q_ev]), axis=0),
                     cp.abs(self.q_ev) <= cp.multiply(tan_ev, self.p_ev)]
        if npv:
            cons += [cp.SOC(s_pv, cp.vstack([self.p_pv, self.q_pv]), axis=0),
                     cp.abs(self.q_pv) <= cp.multiply(tan_pv, self.p_pv)]
        self.r = r
        # Linear objective with the schedule terms as one constant parameter, every cost already
        # divided by the largest one (the scaling; keeps the problem DPP).
        objective = (self.c_loss * (r @ self.l) - self.c_ev @ self.p_ev - self.c_pv @ self.p_pv
                     + self.c_up @ self.up + self.c_dn @ self.dn + self.obj_const
                     + self.penalty * (cp.sum(self.s_lo[keep]) + cp.sum(self.s_hi[keep])
                                       + cp.sum(self.s_l)))
        self.problem = cp.Problem(cp.Minimize(objective), cons)
        self.keep = keep

    def set_step(self, case: dict) -> None:
        """Parameter values of one step (same grid and households as at construction)."""
        hh = case.get("households", [])
        costs = {"c_loss": 32.0, "c_pv": 200.0, "c0_ev": 1440.0, "c_hp_min": 10.0,
                 "c_hp_slope": 150.0, **case.get("costs", {})}
        step = {"t": 1, "t_max": 96, **case.get("step", {})}
        lim = {"v_min_pu": 0.9, "v_max_pu": 1.1, "loading_max_percent": 100.0,
               **case.get("limits", {})}
        p_load, q_load = np.zeros(self.n_nodes), np.zeros(self.n_nodes)
        for h in hh:
            p_load[self.pos[h["node"]]] += h.get("p_load_kw", 0.0) / 1000
            q_load[self.pos[h["node"]]] += h.get("q_load_kvar", 0.0) / 1000
        self.p_load.value, self.q_load.value = p_load, q_load
        p_sched = np.array([hh[k]["ev"].get("p_sched_kw", 0.0) / 1000 for k in self.ev_idx])
        p_fore = np.array([hh[k]["pv"].get("p_fore_kw", 0.0) / 1000 for k in self.pv_idx])
        p_set = np.array([hh[k]["hp"].get("p_set_kw", 0.0) / 1000 for k in self.hp_idx])
        c_ev = np.array([cost_ev(hh[k]["ev"].get("soc", 0.0), step["t"], step["t_max"],
                                 costs["c0_ev"]) for k in self.ev_idx])
        c_pv = np.full(len(self.pv_idx), costs["c_pv"])
        c_hp = [cost_hp(hh[k]["hp"].get("temp_dev_degc", 0.0), hh[k]["hp"].get("temp_band_degc", 5.0),
                        costs["c_hp_min"], costs["c_hp_slope"]) for k in self.hp_idx]
        c_up = np.array([c[0] for c in c_hp])
        c_dn = np.array([c[1] for c in c_hp])
        self.p_sched.value, self.p_fore.value, self.p_set.value = p_sched, p_fore, p_set
        c_max = max([costs["c_loss"], *c_ev, *c_pv, *c_up, *c_dn])
        self.c_max = c_max
        self.c_ev.value, self.c_pv.value = c_ev / c_max, c_pv / c_max
        self.c_up.value, self.c_dn.value = c_up / c_max, c_dn / c_max
        self.c_loss.value = costs["c_loss"] / c_max
        self.obj_const.value = float(c_ev @ p_sched + c_pv @ p_fore) / c_max
        self.penalty.value = self.slack_penalty  # x c_max after unscaling
        self.v_min_sq.value = np.full(self.n_nodes, lim["v_min_pu"] ** 2)
        self.v_max_sq.value = np.full(self.n_nodes, lim["v_max_pu"] ** 2)
        self.l_max_frac_sq.value = np.full(len(self.branches), (lim["loading_max_percent"] / 100) ** 2)
        self.v_slack.value = case["slack"].get("vm_pu", 1.0) ** 2

    def solve(self, case: dict, **solver_options) -> dict:
        """Solve one step; returns objective (EUR/h), per-household set-points (kW, kvar, by
        household id), node net injections (kW, kvar, by node id), SOCP vm / loading."""
        self.set_step(case)
        # Tighter than Clarabel's defaults, whose objective is ~5e-6 relative off on a summer
        # snapshot; at 1e-12 it may report "optimal_inaccurate" with the objective still right.
        # Its equilibration made it stall 5e-4 relative above the optimum on a small random
        # feeder (tests/python/test_properties.py), so it is off.
        opts = {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12,
                "equilibrate_enable": False, **solver_options}
        self.problem.solve(solver=cp.CLARABEL, **opts)
        return self.result(case)

    def result(self, case: dict) -> dict:
        hh = case.get("households", [])
        out = {h["id"]: {} for h in hh}
        for j, k in enumerate(self.ev_idx):
            out[hh[k]["id"]].update(p_ev_kw=1000 * self.p_ev.value[j], q_ev_kvar=1000 * self.q_ev.value[j])
        for j, k in enumerate(self.pv_idx):
            out[hh[k]["id"]].update(p_pv_kw=1000 * self.p_pv.value[j], q_pv_kvar=1000 * self.q_pv.value[j])
        for j, k in enumerate(self.hp_idx):
            out[hh[k]["id"]].update(p_hp_kw=1000 * self.p_hp.value[j])
        node_ids = [n["id"] for n in case["nodes"]]
        v = np.maximum(self.v.value, 0.0)
        frac_sq = np.maximum(self.load_from.value, self.load_to.value)
        loading = {(b.kind, b.id): 100 * math.sqrt(max(0.0, frac_sq[k]))
                   for k, b in enumerate(self.branches)}
        slack_sum = (self.s_lo.value[self.keep].sum() + self.s_hi.value[self.keep].sum()
                     + self.s_l.value.sum())
        return {
            "status": self.problem.status,
            "objective_eur_per_h": self.problem.value * self.c_max,
            "households": out,
            "vm_pu": dict(zip(node_ids, np.sqrt(v))),
            "loading_percent": loading,
            "slack_sum": slack_sum,
            # the slack node has no voltage limit (its slack variables are not in the model)
            "s_lo": {node_ids[k]: self.s_lo.value[k] for k in self.keep},
            "s_hi": {node_ids[k]: self.s_hi.value[k] for k in self.keep},
            "s_l": {(b.kind, b.id): self.s_l.value[k] for k, b in enumerate(self.branches)},
        }
