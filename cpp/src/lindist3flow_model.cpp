#include "dercoord/lindist3flow_model.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include <Eigen/LU>

#include "dercoord/errors.hpp"

namespace dercoord {

namespace {

constexpr double kW_per_pu = 1000.0;  // system base 1 MVA (a device's MW)
constexpr double kPhasePuPerMw = 3.0;  // a phase's power base is 1/3 MVA

const Complex kA = std::polar(1.0, 2.0 * M_PI / 3.0);

/// gamma_pq = alpha_p / alpha_q with alpha = (1, a^2, a): the balanced phase pattern.
Matrix3c gamma_matrix() {
  const Vector3c alpha(1.0, kA * kA, kA);
  return alpha * alpha.adjoint();
}

/// Pi = I - 1 1^T / 3 removes the zero sequence.
Matrix3c zero_sequence_projection() {
  return Matrix3c::Identity() - Matrix3c::Constant(Complex(1.0 / 3.0, 0.0));
}

/// Squared rating in pu of the series current (the tighter end, as the balanced model).
double rating_sq_pu(const BranchPu& b) {
  const double from = b.i_max_from_a / b.i_base_from_a * std::abs(b.ratio);
  const double to = b.i_max_to_a / b.i_base_to_a;
  const double r = std::min(from, to);
  return r * r;
}

/// A Dyn transformer from its phase-frame blocks: in the sequence frame its LV block is
/// diag(1 / z0_pi + y0, 1 / z1 + y1, 1 / z1 + y1) (the delta shorts the zero-sequence pi's HV
/// terminal); with the positive-sequence shunt y1 on every sequence the rest is the series.
Lin3Branch dyn_branch(const PhaseBranch& pb, const BranchPu& br) {
  // tt = A diag(t0, t1, t1) A^-1 maps 1 1 1 (the zero sequence) to t0 (1 1 1): every row sums
  // to t0
  const Complex t0 = pb.tt.sum() / 3.0;
  const Complex z0_series = 1.0 / (t0 - br.y_to_pu);
  Lin3Branch out;
  out.z = phase_from_sequence(z0_series, br.z_pf_pu, br.z_pf_pu);
  out.y_to = br.y_to_pu * Matrix3c::Identity();
  const Matrix3c pi = zero_sequence_projection();
  out.y_from = pi * (br.y_from_pu * Matrix3c::Identity()) * pi;
  out.a = 1.0 / std::norm(br.ratio);
  return out;
}

/// A line from its blocks: ft = -Z^-1, the shunts are what ff and tt add to Z^-1.
Lin3Branch line_branch(const PhaseBranch& pb) {
  Lin3Branch out;
  out.z = -pb.ft.inverse();
  out.y_from = pb.ff + pb.ft;
  out.y_to = pb.tt + pb.tf;
  return out;
}

/// (phase, weight) of a device on `ph`: weight in per-phase pu per MW of the device.
int phase_parts(Phase ph, int* phases, double* weights) {
  if (ph == Phase::ABC) {
    for (int p = 0; p < 3; ++p) {
      phases[p] = p;
      weights[p] = 1.0;
    }
    return 3;
  }
  phases[0] = static_cast<int>(ph);
  weights[0] = kPhasePuPerMw;
  return 1;
}

}  // namespace

std::vector<Lin3Branch> lin3_branches(const PhaseNetwork& pnet) {
  const Network& net = pnet.network();
  std::vector<Lin3Branch> out(net.n_branches());
  for (Index b = 0; b < net.n_branches(); ++b) {
    const BranchPu& br = net.branches()[b];
    if (br.kind == BranchKind::Line) {
      out[b] = line_branch(pnet.branches()[b]);
    } else {
      const Transformer& t = net.data().transformers[br.source];
      if (t.vector_group != VectorGroup::Dyn) {
        throw InputError("transformers[" + std::to_string(br.source) + "].vector_group",
                         "the three-phase coordination model handles Dyn transformers only, got " +
                             to_string(t.vector_group));
      }
      out[b] = dyn_branch(pnet.branches()[b], br);
    }
    out[b].rating_sq_pu = rating_sq_pu(br);
  }
  // The HV side of a Dyn carries no zero sequence: written in the LV frame, its branches act
  // on the positive and negative sequence of the LV currents only.
  const Matrix3c pi = zero_sequence_projection();
  for (Index b = 0; b < net.n_branches(); ++b) {
    if (net.branches()[b].kind != BranchKind::Transformer) continue;
    for (Index node = net.branches()[b].from; node != 0; node = net.branches()[node - 1].from) {
      Lin3Branch& up = out[node - 1];
      up.z = pi * up.z * pi;
      up.y_from = pi * up.y_from * pi;
      up.y_to = pi * up.y_to * pi;
    }
  }
  return out;
}

namespace {

void add_variables(QcqpBuilder& sb, Lin3Structure& s, const Network& net, const Case& c) {
  const Index n = net.n_nodes(), nb = net.n_branches();
  s.households.resize(c.households.size());
  for (std::size_t k = 0; k < c.households.size(); ++k) {
    const std::string path = "households[" + std::to_string(k) + "].node";
    s.households[k].node = net.internal_of_node()[net.node_position(c.households[k].node, path)];
    add_household_variables(sb, c.households[k], s.households[k]);
  }
  s.var_P.resize(3 * nb);
  s.var_Q.resize(3 * nb);
  for (Index k = 0; k < 3 * nb; ++k) {
    s.var_P[k] = sb.variable();
    s.var_Q[k] = sb.variable();
  }
  s.var_w.resize(3 * n);
  for (Index k = 0; k < 3 * n; ++k) s.var_w[k] = sb.variable();
  s.var_loss.resize(nb);
  for (Index b = 0; b < nb; ++b) s.var_loss[b] = sb.variable();
  s.var_s_lo.assign(3 * n, -1);
  s.var_s_hi.assign(3 * n, -1);
  for (Index k = 3; k < 3 * n; ++k) {
    s.var_s_lo[k] = sb.variable();
    s.var_s_hi[k] = sb.variable();
  }
  s.var_s_l.resize(3 * nb);
  for (Index k = 0; k < 3 * nb; ++k) s.var_s_l[k] = sb.variable();
}

/// The power a shunt y (3x3) draws at node i, sum_q conj(y_pq) gamma_pq (w_p + w_q) / 2 on
/// phase p (exact on the diagonal, linearised around equal magnitudes off it), times `a`.
void add_shunt_terms(QcqpBuilder& sb, const Lin3Structure& s, const Matrix3c& y, double a,
                     Index i) {
  const Matrix3c g = gamma_matrix();
  for (int p = 0; p < 3; ++p) {
    for (int q = 0; q < 3; ++q) {
      const Complex c = std::conj(y(p, q)) * g(p, q) * (a / 2.0);
      if (c == Complex(0.0, 0.0)) continue;
      for (Index w : {s.var_w[3 * i + p], s.var_w[3 * i + q]}) {
        sb.linear(s.row_balance_p[3 * i + p], w, c.real());
        sb.linear(s.row_balance_q[3 * i + p], w, c.imag());
      }
    }
  }
}

/// Device terms with the balanced model's signs (out - in + consumption = fixed injection).
void add_device_terms(QcqpBuilder& sb, const Lin3Structure& s, const Household& h,
                      const HouseholdVariables& hv) {
  int ph[3];
  double wt[3];
  auto rows = [&](int p, Index& rp, Index& rq) {
    rp = s.row_balance_p[3 * hv.node + p];
    rq = s.row_balance_q[3 * hv.node + p];
  };
  if (hv.p_ev >= 0) {
    for (int k = 0, m = phase_parts(h.ev->phase.value_or(h.phase), ph, wt); k < m; ++k) {
      Index rp, rq;
      rows(ph[k], rp, rq);
      sb.linear(rp, hv.p_ev, wt[k]);
      sb.linear(rq, hv.q_ev, -wt[k]);
    }
  }
  if (hv.p_pv >= 0) {
    for (int k = 0, m = phase_parts(h.pv->phase.value_or(h.phase), ph, wt); k < m; ++k) {
      Index rp, rq;
      rows(ph[k], rp, rq);
      sb.linear(rp, hv.p_pv, -wt[k]);
      sb.linear(rq, hv.q_pv, -wt[k]);
    }
  }
  if (hv.p_hp_up >= 0) {
    for (int k = 0, m = phase_parts(h.hp->phase.value_or(h.phase), ph, wt); k < m; ++k) {
      Index rp, rq;
      rows(ph[k], rp, rq);
      sb.linear(rp, hv.p_hp_up, wt[k]);
      sb.linear(rq, hv.p_hp_up, wt[k] * hv.tan_hp);
      sb.linear(rp, hv.p_hp_dn, -wt[k]);
      sb.linear(rq, hv.p_hp_dn, -wt[k] * hv.tan_hp);
    }
  }
}

/// Lossless balances per non-slack node and phase: out - in + shunt draw + consumption.
void add_balance_rows(QcqpBuilder& sb, Lin3Structure& s, const Network& net, const Case& c) {
  const Index n = net.n_nodes();
  s.row_balance_p.assign(3 * n, -1);
  s.row_balance_q.assign(3 * n, -1);
  for (Index k = 3; k < 3 * n; ++k) {
    s.row_balance_p[k] = sb.row();
    s.row_balance_q[k] = sb.row();
  }
  for (Index j = 1; j < n; ++j) {
    const Index parent = j - 1;
    for (int p = 0; p < 3; ++p) {
      sb.linear(s.row_balance_p[3 * j + p], s.var_P[3 * parent + p], -1.0);
      sb.linear(s.row_balance_q[3 * j + p], s.var_Q[3 * parent + p], -1.0);
      for (Index child : net.children()[j]) {
        sb.linear(s.row_balance_p[3 * j + p], s.var_P[3 * child + p], 1.0);
        sb.linear(s.row_balance_q[3 * j + p], s.var_Q[3 * child + p], 1.0);
      }
    }
    add_shunt_terms(sb, s, s.branches[parent].y_to, 1.0, j);
    for (Index child : net.children()[j]) {
      add_shunt_terms(sb, s, s.branches[child].y_from, s.branches[child].a, j);
    }
  }
  for (std::size_t k = 0; k < c.households.size(); ++k) {
    if (s.households[k].node == 0) continue;  // the slack absorbs what is connected to it
    add_device_terms(sb, s, c.households[k], s.households[k]);
  }
}

/// w_to - a w_from + M_P P + M_Q Q = 0 per phase, M_P = 2 Re(gamma o conj Z),
/// M_Q = -2 Im(gamma o conj Z); the current rows at both ends; the loss row.
void add_branch_rows(QcqpBuilder& sb, Lin3Structure& s, const BranchPu& br, Index b) {
  const Lin3Branch& lb = s.branches[b];
  const Matrix3c g = gamma_matrix().cwiseProduct(lb.z.conjugate());
  for (int p = 0; p < 3; ++p) {
    const Index r = s.row_drop[3 * b + p] = sb.row();
    sb.linear(r, s.var_w[3 * br.to + p], 1.0);
    sb.linear(r, s.var_w[3 * br.from + p], -lb.a);
    for (int q = 0; q < 3; ++q) {
      if (g(p, q).real() != 0.0) sb.linear(r, s.var_P[3 * b + q], 2.0 * g(p, q).real());
      if (g(p, q).imag() != 0.0) sb.linear(r, s.var_Q[3 * b + q], -2.0 * g(p, q).imag());
    }
  }
  // |s_p|^2 / w at each end over the squared rating, minus the shared slack (convex for w > 0)
  for (int p = 0; p < 3; ++p) {
    const Index k = 3 * b + p;
    const Index rf = s.row_current_from[k] = sb.row();
    const double cf = 1.0 / (lb.a * lb.rating_sq_pu);
    sb.quad_over_linear(rf, s.var_P[k], s.var_w[3 * br.from + p], cf);
    sb.quad_over_linear(rf, s.var_Q[k], s.var_w[3 * br.from + p], cf);
    sb.linear(rf, s.var_s_l[k], -1.0);
    const Index rt = s.row_current_to[k] = sb.row();
    const double ct = 1.0 / lb.rating_sq_pu;
    sb.quad_over_linear(rt, s.var_P[k], s.var_w[3 * br.to + p], ct);
    sb.quad_over_linear(rt, s.var_Q[k], s.var_w[3 * br.to + p], ct);
    sb.linear(rt, s.var_s_l[k], -1.0);
  }
  // losses s^H (R o gamma) s = [P; Q]^T [[Re K, -Im K], [Im K, Re K]] [P; Q] - L <= 0
  const Matrix3c k = lb.z.real().cast<Complex>().cwiseProduct(gamma_matrix());
  Eigen::Matrix<double, 6, 6> h;
  h << k.real(), -k.imag(), k.imag(), k.real();
  Index vars[6];
  for (int p = 0; p < 3; ++p) {
    vars[p] = s.var_P[3 * b + p];
    vars[3 + p] = s.var_Q[3 * b + p];
  }
  const Index rl = s.row_loss[b] = sb.row();
  for (int i = 0; i < 6; ++i) {
    for (int j = i; j < 6; ++j) {
      const double coef = i == j ? h(i, i) : h(i, j) + h(j, i);
      if (coef != 0.0) sb.product(rl, vars[i], vars[j], coef);
    }
  }
  sb.linear(rl, s.var_loss[b], -1.0);
}

void add_band_rows(QcqpBuilder& sb, Lin3Structure& s, Index n) {
  s.row_band.assign(3 * n, -1);
  for (Index k = 3; k < 3 * n; ++k) {
    const Index r = s.row_band[k] = sb.row();
    sb.linear(r, s.var_w[k], 1.0);
    sb.linear(r, s.var_s_lo[k], 1.0);
    sb.linear(r, s.var_s_hi[k], -1.0);
  }
}

/// The linearised VUF rows (lindist3flow_model.hpp): three defining rows and the cone.
void add_vuf_rows(QcqpBuilder& sb, Lin3Structure& s, Index n, double k) {
  s.vuf_max = k;
  for (auto* v : {&s.var_vuf_re, &s.var_vuf_im, &s.var_vuf_d, &s.var_s_vuf, &s.row_vuf_re,
                  &s.row_vuf_im, &s.row_vuf_d, &s.row_vuf}) {
    v->assign(n, -1);
  }
  const double re[3] = {1.0 / 6.0, -1.0 / 12.0, -1.0 / 12.0};
  const double im[3] = {0.0, std::sqrt(3.0) / 12.0, -std::sqrt(3.0) / 12.0};
  for (Index i = 1; i < n; ++i) {
    const Index ure = s.var_vuf_re[i] = sb.variable(), uim = s.var_vuf_im[i] = sb.variable();
    const Index d = s.var_vuf_d[i] = sb.variable(), sv = s.var_s_vuf[i] = sb.variable();
    const Index rre = s.row_vuf_re[i] = sb.row(), rim = s.row_vuf_im[i] = sb.row();
    const Index rd = s.row_vuf_d[i] = sb.row();  // d - k sum w / 6 - s_vuf = k / 2
    sb.linear(rre, ure, 1.0);
    sb.linear(rim, uim, 1.0);
    sb.linear(rd, d, 1.0);
    sb.linear(rd, sv, -1.0);
    for (int p = 0; p < 3; ++p) {
      sb.linear(rre, s.var_w[3 * i + p], -re[p]);
      if (im[p] != 0.0) sb.linear(rim, s.var_w[3 * i + p], -im[p]);
      sb.linear(rd, s.var_w[3 * i + p], -k / 6.0);
    }
    const Index r = s.row_vuf[i] = sb.row();
    sb.quad_over_linear(r, ure, d, 1.0);
    sb.quad_over_linear(r, uim, d, 1.0);
    sb.linear(r, d, -1.0);
  }
}

}  // namespace

Lin3Structure build_lin3_structure(const PhaseNetwork& pnet, const Case& c) {
  const Network& net = pnet.network();
  net.require_radial("the three-phase coordination model (a branch-flow model of radial networks)");
  Lin3Structure s;
  s.branches = lin3_branches(pnet);
  QcqpBuilder sb(s);
  add_variables(sb, s, net, c);
  add_balance_rows(sb, s, net, c);
  const Index nb = net.n_branches();
  s.row_drop.resize(3 * nb);
  s.row_current_from.resize(3 * nb);
  s.row_current_to.resize(3 * nb);
  s.row_loss.resize(nb);
  for (Index b = 0; b < nb; ++b) add_branch_rows(sb, s, net.branches()[b], b);
  add_band_rows(sb, s, net.n_nodes());
  if (c.limits.vuf_max_percent) add_vuf_rows(sb, s, net.n_nodes(), *c.limits.vuf_max_percent / 100.0);
  for (std::size_t k = 0; k < c.households.size(); ++k) {
    add_household_rows(sb, c.households[k], s.households[k]);
  }
  sb.finish_patterns();
  return s;
}

Lin3Limits lin3_limits_from(const PhaseNetwork& pnet, const Limits& limits) {
  Lin3Limits l;
  l.vm_min_pu.assign(3 * pnet.n_nodes(), limits.v_min_pu);
  l.vm_max_pu.assign(3 * pnet.n_nodes(), limits.v_max_pu);
  l.loading_max_percent.assign(3 * pnet.network().n_branches(), limits.loading_max_percent);
  return l;
}

namespace {

void set_bounds(QcqpStepData& d, bool row, Index k, double lo, double hi) {
  (row ? d.g_lo : d.x_lo)[k] = lo;
  (row ? d.g_hi : d.x_hi)[k] = hi;
}

/// The base loads and the scheduled HP power (fixed) per internal node and phase, per-phase pu,
/// as consumption.
void fixed_loads(const Lin3Structure& s, const Case& c, Index n, std::vector<double>& p,
                 std::vector<double>& q) {
  p.assign(3 * n, 0.0);
  q.assign(3 * n, 0.0);
  int ph[3];
  double wt[3];
  for (std::size_t k = 0; k < c.households.size(); ++k) {
    const Household& h = c.households[k];
    const Index i = s.households[k].node;
    for (int m = 0, e = phase_parts(h.phase, ph, wt); m < e; ++m) {
      p[3 * i + ph[m]] += wt[m] * h.p_load_kw / kW_per_pu;
      q[3 * i + ph[m]] += wt[m] * h.q_load_kvar / kW_per_pu;
    }
    if (!h.hp) continue;
    for (int m = 0, e = phase_parts(h.hp->phase.value_or(h.phase), ph, wt); m < e; ++m) {
      p[3 * i + ph[m]] += wt[m] * h.hp->p_set_kw / kW_per_pu;
      q[3 * i + ph[m]] += wt[m] * s.households[k].tan_hp * h.hp->p_set_kw / kW_per_pu;
    }
  }
}

/// VUF rows: the defining rows are equalities (0, and k / 2 for d), the cone <= 0; d starts at
/// k V1 of the flat start (> 0, where the cone's terms are defined).
void fill_vuf(QcqpStepData& d, const Lin3Structure& s, Index n, double penalty, double w_slack) {
  if (s.vuf_max <= 0.0) return;
  for (Index i = 1; i < n; ++i) {
    set_bounds(d, true, s.row_vuf_d[i], s.vuf_max / 2.0, s.vuf_max / 2.0);
    set_bounds(d, true, s.row_vuf[i], -kSocpInfinity, 0.0);
    set_bounds(d, false, s.var_vuf_d[i], 0.0, kSocpInfinity);
    set_bounds(d, false, s.var_s_vuf[i], 0.0, kSocpInfinity);
    d.objective_coef[s.var_s_vuf[i]] = penalty;
    d.x_start[s.var_vuf_d[i]] = s.vuf_max * (3.0 + 3.0 * w_slack) / 6.0;
  }
}

}  // namespace

QcqpStepData build_lin3_step_data(const Lin3Structure& s, const PhaseNetwork& pnet, const Case& c,
                                  const std::vector<HouseholdCosts>& costs,
                                  const Lin3Limits& limits, double slack_penalty) {
  const Network& net = pnet.network();
  const Index n = net.n_nodes(), nb = net.n_branches();
  QcqpStepData d;
  d.x_lo.assign(s.n_vars, -kSocpInfinity);
  d.x_hi.assign(s.n_vars, kSocpInfinity);
  d.g_lo.assign(s.n_cons, 0.0);
  d.g_hi.assign(s.n_cons, 0.0);
  d.objective_coef.assign(s.n_vars, 0.0);
  d.x_start.assign(s.n_vars, 0.0);
  for (std::size_t k = 0; k < c.households.size(); ++k) {
    fill_household_step_data(d, c.households[k], s.households[k], costs[k]);
  }
  fill_inverter_rows(d, s.households);
  std::vector<double> p_load, q_load;
  fixed_loads(s, c, n, p_load, q_load);
  const double c_max = cost_scale_eur_per_mwh(costs, c.costs);
  const double penalty = std::min(slack_penalty * c_max, kMaxPenaltyEurPerMwh);
  const double w_slack = c.network.slack.vm_pu * c.network.slack.vm_pu;
  for (int p = 0; p < 3; ++p) set_bounds(d, false, s.var_w[p], w_slack, w_slack);
  for (Index k = 3; k < 3 * n; ++k) {
    set_bounds(d, true, s.row_balance_p[k], -p_load[k], -p_load[k]);
    set_bounds(d, true, s.row_balance_q[k], -q_load[k], -q_load[k]);
    set_bounds(d, false, s.var_w[k], 0.0, kSocpInfinity);
    for (Index v : {s.var_s_lo[k], s.var_s_hi[k]}) {
      set_bounds(d, false, v, 0.0, kSocpInfinity);
      d.objective_coef[v] = penalty;
    }
    set_bounds(d, true, s.row_band[k], limits.vm_min_pu[k] * limits.vm_min_pu[k],
               limits.vm_max_pu[k] * limits.vm_max_pu[k]);
  }
  for (Index k = 0; k < 3 * n; ++k) d.x_start[s.var_w[k]] = w_slack;
  for (Index b = 0; b < nb; ++b) {
    set_bounds(d, false, s.var_loss[b], 0.0, kSocpInfinity);
    d.objective_coef[s.var_loss[b]] = c.costs.c_loss / kPhasePuPerMw;  // per-phase pu -> MW
    set_bounds(d, true, s.row_loss[b], -kSocpInfinity, 0.0);
    for (int p = 0; p < 3; ++p) {
      const Index k = 3 * b + p;
      const double frac = limits.loading_max_percent[k] / 100.0;
      set_bounds(d, true, s.row_current_from[k], -kSocpInfinity, frac * frac);
      set_bounds(d, true, s.row_current_to[k], -kSocpInfinity, frac * frac);
      set_bounds(d, false, s.var_s_l[k], 0.0, kSocpInfinity);
      d.objective_coef[s.var_s_l[k]] = penalty;
    }
  }
  fill_vuf(d, s, n, penalty, w_slack);
  d.objective_scale = 1.0 / c_max;  // as the balanced model: tol is relative cost accuracy
  return d;
}

RowMatrixXd lin3_vm_pu(const Lin3Structure& s, const PhaseNetwork& pnet,
                       const std::vector<double>& x) {
  const Network& net = pnet.network();
  RowMatrixXd vm(net.n_nodes(), 3);
  for (Index pos = 0; pos < net.n_nodes(); ++pos) {
    const Index i = net.internal_of_node()[pos];
    for (int p = 0; p < 3; ++p) vm(pos, p) = std::sqrt(std::max(0.0, x[s.var_w[3 * i + p]]));
  }
  return vm;
}

namespace {

/// Consumption per internal node and phase (per-phase pu, P + j Q) of households at set-points.
std::vector<Complex> consumption_at(const Network& net, const Case& c,
                                    const std::vector<HouseholdSetpoint>& setpoints) {
  RowMatrixXd p_kw, q_kvar;
  phase_node_injections(net, c.households, setpoints, p_kw, q_kvar);  // generation positive
  std::vector<Complex> out(3 * net.n_nodes());
  for (Index i = 0; i < net.n_nodes(); ++i) {
    const Index pos = net.order()[i];
    for (int p = 0; p < 3; ++p)
      out[3 * i + p] = -kPhasePuPerMw / kW_per_pu * Complex(p_kw(pos, p), q_kvar(pos, p));
  }
  return out;
}

/// What shunt y (times a) draws at node i per phase, as in the balance rows.
void add_shunt_draw(const Matrix3c& y, double a, Index i, const std::vector<double>& w,
                    Complex* draw) {
  const Matrix3c g = gamma_matrix();
  for (int p = 0; p < 3; ++p)
    for (int q = 0; q < 3; ++q)
      draw[p] += std::conj(y(p, q)) * g(p, q) * (a / 2.0) * (w[3 * i + p] + w[3 * i + q]);
}

}  // namespace

Lin3State lin3_state_at(const Lin3Structure& s, const PhaseNetwork& pnet, const Case& c,
                        const std::vector<HouseholdSetpoint>& setpoints) {
  const Network& net = pnet.network();
  const Index n = net.n_nodes(), nb = net.n_branches();
  const std::vector<Complex> load = consumption_at(net, c, setpoints);
  const double w_slack = c.network.slack.vm_pu * c.network.slack.vm_pu;
  Lin3State st{std::vector<double>(3 * n, w_slack), std::vector<Complex>(3 * nb)};
  const Matrix3c gamma = gamma_matrix();
  // The shunts' draw depends on w, w on the flows: three passes settle it (the shunts of an LV
  // grid move w by ~1e-4, their change between passes by far less).
  for (int pass = 0; pass < 3; ++pass) {
    for (Index j = n - 1; j >= 1; --j) {  // internal order is breadth first: children later
      Complex in[3] = {load[3 * j], load[3 * j + 1], load[3 * j + 2]};
      add_shunt_draw(s.branches[j - 1].y_to, 1.0, j, st.w, in);
      for (Index child : net.children()[j]) {
        add_shunt_draw(s.branches[child].y_from, s.branches[child].a, j, st.w, in);
        for (int p = 0; p < 3; ++p) in[p] += st.s[3 * child + p];
      }
      for (int p = 0; p < 3; ++p) st.s[3 * (j - 1) + p] = in[p];
    }
    for (Index b = 0; b < nb; ++b) {  // parents first
      const BranchPu& br = net.branches()[b];
      const Matrix3c g = gamma.cwiseProduct(s.branches[b].z.conjugate());
      for (int p = 0; p < 3; ++p) {
        double drop = 0.0;
        for (int q = 0; q < 3; ++q) {
          drop += 2.0 * g(p, q).real() * st.s[3 * b + q].real() -
                  2.0 * g(p, q).imag() * st.s[3 * b + q].imag();
        }
        st.w[3 * br.to + p] = s.branches[b].a * st.w[3 * br.from + p] - drop;
      }
    }
  }
  return st;
}

bool lin3_structure_fits(const Lin3Structure& s, const std::vector<Household>& households) {
  return household_layout_fits(s.households, households);
}

Lin3Model::Lin3Model(const PhaseNetwork& pnet, const Case& c, const Lin3Structure& s,
                     const CoordinationOptions& opt)
    : pnet_(pnet),
      c_(c),
      s_(s),
      opt_(opt),
      costs_(household_costs(c.households, c.costs, c.step)),
      lim_(lin3_limits_from(pnet, c.limits)) {}

QcqpStepData Lin3Model::step_data() const {
  return build_lin3_step_data(s_, pnet_, c_, costs_, lim_, opt_.slack_penalty);
}

std::vector<HouseholdSetpoint> Lin3Model::setpoints(const std::vector<double>& x) const {
  return setpoints_from(s_.households, c_.households, x);
}

ObjectiveParts Lin3Model::objective(const QcqpStepData& d, const std::vector<double>& x) const {
  ObjectiveParts o;
  // The loss epigraph L_b equals its quadratic wherever losses cost something.
  for (Index v : s_.var_loss) o.loss_eur_per_h += d.objective_coef[v] * x[v];
  add_household_objective_parts(s_.households, c_.households, costs_, x, o);
  for (const auto* slacks : {&s_.var_s_lo, &s_.var_s_hi, &s_.var_s_l, &s_.var_s_vuf}) {
    for (Index k : *slacks) {
      if (k >= 0) o.slack_penalty_eur_per_h += d.objective_coef[k] * x[k];
    }
  }
  o.total_eur_per_h = o.loss_eur_per_h + o.ev_eur_per_h + o.pv_eur_per_h + o.hp_up_eur_per_h +
                      o.hp_dn_eur_per_h + o.slack_penalty_eur_per_h;
  return o;
}

double Lin3Model::loading_fraction_sq(Index b, double s2, double w_from, double w_to) const {
  const Lin3Branch& lb = s_.branches[b];
  return std::max(s2 / (lb.a * std::max(w_from, 1e-12)), s2 / std::max(w_to, 1e-12)) /
         lb.rating_sq_pu;
}

double Lin3Model::loading_fraction_sq(Index b, int p, const std::vector<double>& x) const {
  const Index k = 3 * b + p;
  const BranchPu& br = pnet_.network().branches()[b];
  const double s2 = x[s_.var_P[k]] * x[s_.var_P[k]] + x[s_.var_Q[k]] * x[s_.var_Q[k]];
  return loading_fraction_sq(b, s2, x[s_.var_w[3 * br.from + p]], x[s_.var_w[3 * br.to + p]]);
}

void Lin3Model::correct_bias(const PowerFlowResult3& pf) {
  if (!pf.converged()) return;
  const Network& net = pnet_.network();
  std::vector<HouseholdSetpoint> sched;
  sched.reserve(c_.households.size());
  for (const Household& h : c_.households) sched.push_back(scheduled_setpoint(h));
  const Lin3State m = lin3_state_at(s_, pnet_, c_, sched);
  for (Index i = 1; i < net.n_nodes(); ++i) {
    const Index pos = net.order()[i];
    for (int p = 0; p < 3; ++p) {
      const double vm = pf.vm_pu(pos, p);
      const double error = vm - std::sqrt(std::max(m.w[3 * i + p], 0.0));
      if (vm < c_.limits.v_min_pu) lim_.vm_min_pu[3 * i + p] -= error;
      if (vm > c_.limits.v_max_pu) lim_.vm_max_pu[3 * i + p] -= error;
    }
  }
  for (Index b = 0; b < net.n_branches(); ++b) {
    const BranchPu& br = net.branches()[b];
    const Index e = net.element_of_branch(b);
    for (int p = 0; p < 3; ++p) {
      const double model = 100.0 * std::sqrt(loading_fraction_sq(
          b, std::norm(m.s[3 * b + p]), m.w[3 * br.from + p], m.w[3 * br.to + p]));
      const double exact = pf.loading_percent(e, p);
      if (exact > c_.limits.loading_max_percent && model > 1.0)
        lim_.loading_max_percent[3 * b + p] *= model / exact;
    }
  }
}

double Lin3Model::vuf_percent(Index i, const std::vector<double>& x) const {
  const double v1 = x[s_.var_vuf_d[i]] / s_.vuf_max;  // d = k V1 + s_vuf, s_vuf ~ 0 where met
  return 100.0 * std::hypot(x[s_.var_vuf_re[i]], x[s_.var_vuf_im[i]]) / std::max(v1, 1e-12);
}

std::vector<UnmetLimit> Lin3Model::unmet(const std::vector<double>& x) const {
  const Network& net = pnet_.network();
  const double tol = opt_.unmet_slack_tol;
  std::vector<UnmetLimit> out;
  for (Index i = 1; i < net.n_nodes(); ++i) {
    const Index pos = net.order()[i];
    const Id id = net.data().nodes[pos].id;
    for (int p = 0; p < 3; ++p) {
      const Index k = 3 * i + p;
      const double vm = std::sqrt(std::max(0.0, x[s_.var_w[k]]));
      if (x[s_.var_s_lo[k]] > tol)
        out.push_back({ViolationKind::UnderVoltage, pos, id, vm, lim_.vm_min_pu[k], p});
      if (x[s_.var_s_hi[k]] > tol)
        out.push_back({ViolationKind::OverVoltage, pos, id, vm, lim_.vm_max_pu[k], p});
    }
    if (s_.vuf_max > 0.0 && x[s_.var_s_vuf[i]] > tol) {
      out.push_back({ViolationKind::Unbalance, pos, id, vuf_percent(i, x),
                     100.0 * s_.vuf_max, -1});
    }
  }
  for (Index b = 0; b < net.n_branches(); ++b) {
    const Index e = net.element_of_branch(b);
    const Id id = net.element_id(e);
    for (int p = 0; p < 3; ++p) {
      if (x[s_.var_s_l[3 * b + p]] <= tol) continue;
      out.push_back({ViolationKind::Overloading, e, id,
                     100.0 * std::sqrt(loading_fraction_sq(b, p, x)),
                     lim_.loading_max_percent[3 * b + p], p});
    }
  }
  return out;
}

void Lin3Model::state(const std::vector<double>& x, VectorXd& vm_pu,
                      VectorXd& loading_percent) const {
  const Network& net = pnet_.network();
  const RowMatrixXd vm = lin3_vm_pu(s_, pnet_, x);
  vm_pu = Eigen::Map<const VectorXd>(vm.data(), vm.size());
  loading_percent.resize(3 * net.n_branches());
  for (Index b = 0; b < net.n_branches(); ++b) {
    const Index e = net.element_of_branch(b);
    for (int p = 0; p < 3; ++p)
      loading_percent[3 * e + p] = 100.0 * std::sqrt(loading_fraction_sq(b, p, x));
  }
}

void Lin3Model::tighten(const std::vector<Violation>& violations) {
  const Network& net = pnet_.network();
  for (const Violation& v : violations) {
    if (v.phase < 0) continue;  // unbalance: its limit is in the structure (see the header)
    switch (v.kind) {
      case ViolationKind::UnderVoltage:
        lim_.vm_min_pu[3 * net.internal_of_node()[v.element] + v.phase] +=
            (v.limit - v.value) + opt_.tighten_margin_vm_pu;
        break;
      case ViolationKind::OverVoltage:
        lim_.vm_max_pu[3 * net.internal_of_node()[v.element] + v.phase] -=
            (v.value - v.limit) + opt_.tighten_margin_vm_pu;
        break;
      case ViolationKind::Overloading: {
        double& l = lim_.loading_max_percent[3 * net.branch_of_element()[v.element] + v.phase];
        l = l * v.limit / v.value - opt_.tighten_margin_loading_percent;
        break;
      }
      case ViolationKind::Unbalance: break;
    }
  }
}

}  // namespace dercoord
