#include "dercoord/phase_network.hpp"

#include <cmath>

#include <Eigen/Dense>

#include "dercoord/errors.hpp"
#include "sweep_core.hpp"

namespace dercoord {
namespace {

constexpr double kPi = 3.14159265358979323846;
const Complex kA = std::polar(1.0, 2.0 * kPi / 3.0);  // a = exp(j 120 deg)

Matrix3c sequence_to_phase() {
  Matrix3c a;
  a << 1.0, 1.0, 1.0, 1.0, kA * kA, kA, 1.0, kA, kA * kA;
  return a;
}

Matrix3c phase_to_sequence() {
  Matrix3c a;
  a << 1.0, 1.0, 1.0, 1.0, kA, kA * kA, 1.0, kA * kA, kA;
  return a / 3.0;
}

/// Series impedance of a line in the phase frame (ohm): given, or a transposed line from Z0, Z1.
Matrix3c line_series_ohm(const Line& l) {
  if (l.r_abc_ohm && l.x_abc_ohm)
    return l.r_abc_ohm->cast<Complex>() + Complex(0.0, 1.0) * l.x_abc_ohm->cast<Complex>();
  const Complex z1(l.r_ohm, l.x_ohm);
  const Complex z0(l.r0_ohm.value_or(l.r_ohm), l.x0_ohm.value_or(l.x_ohm));
  return phase_from_sequence(z0, z1, z1);
}

/// Total shunt admittance of a line in the phase frame (microsiemens). With b_abc_us the
/// susceptance is given and the conductance still comes from the sequence data.
Matrix3c line_shunt_us(const Line& l) {
  const double g0 = l.g0_us.value_or(l.g_us), b0 = l.b0_us.value_or(l.b_us);
  if (l.b_abc_us)
    return phase_from_sequence(g0, l.g_us, l.g_us) + Complex(0.0, 1.0) * l.b_abc_us->cast<Complex>();
  const Complex y1(l.g_us, l.b_us);
  return phase_from_sequence(Complex(g0, b0), y1, y1);
}

PhaseBranch line_blocks(const Line& l, double vn_kv) {
  const double z_base_ohm = vn_kv * vn_kv / kBaseMva;
  const Matrix3c y_series = (line_series_ohm(l) / z_base_ohm).inverse();
  const Matrix3c y_half = 0.5 * line_shunt_us(l) * 1e-6 * z_base_ohm;
  // A line is symmetric: its orientation in the tree does not change the blocks.
  return {y_series + y_half, -y_series, -y_series, y_series + y_half};
}

/// The transformer's zero-sequence two-port (pu): Dyn grounds the LV side through the
/// zero-sequence pi whose HV terminal the delta short-circuits and passes nothing to the HV
/// side; YNyn passes the zero sequence through that pi.
TwoPort zero_sequence_two_port(const Transformer& t, double vn_hv_kv, double vn_lv_kv) {
  Transformer zero = t;
  zero.vk_percent = t.vk0_percent.value_or(t.vk_percent);
  zero.vkr_percent = t.vkr0_percent.value_or(t.vkr_percent);
  BranchPu br;
  detail::transformer_pu(zero, vn_hv_kv, vn_lv_kv, br);
  if (t.vector_group == VectorGroup::YNyn)
    return pi_two_port(br.z_pf_pu, br.y_from_pu, br.y_to_pu, br.ratio);
  const Complex zero_c(0.0, 0.0);
  return {zero_c, zero_c, zero_c, 1.0 / br.z_pf_pu + br.y_to_pu};
}

PhaseBranch transformer_blocks(const Transformer& t, const BranchPu& br, double vn_hv_kv,
                               double vn_lv_kv) {
  const TwoPort pos = pi_two_port(br.z_pf_pu, br.y_from_pu, br.y_to_pu, br.ratio);
  const TwoPort neg = pi_two_port(br.z_pf_pu, br.y_from_pu, br.y_to_pu, std::conj(br.ratio));
  const TwoPort zero = zero_sequence_two_port(t, vn_hv_kv, vn_lv_kv);
  return {phase_from_sequence(zero.ff, pos.ff, neg.ff), phase_from_sequence(zero.ft, pos.ft, neg.ft),
          phase_from_sequence(zero.tf, pos.tf, neg.tf), phase_from_sequence(zero.tt, pos.tt, neg.tt)};
}

/// Phase p's angle offset from phase a in a positive-sequence set (rad): 0, -120, +120 deg.
double phase_offset_rad(int p) { return p == 0 ? 0.0 : (p == 1 ? -2.0 * kPi / 3.0 : 2.0 * kPi / 3.0); }

}  // namespace

Matrix3c phase_from_sequence(Complex zero, Complex positive, Complex negative) {
  static const Matrix3c a = sequence_to_phase(), a_inv = phase_to_sequence();
  return a * Eigen::DiagonalMatrix<Complex, 3>(zero, positive, negative) * a_inv;
}

Complex positive_sequence(const Vector3c& v) { return (v[0] + kA * v[1] + kA * kA * v[2]) / 3.0; }
Complex negative_sequence(const Vector3c& v) { return (v[0] + kA * kA * v[1] + kA * v[2]) / 3.0; }

PhaseNetwork::PhaseNetwork(const Network& network) : net_(network) {
  const Network& net = net_;
  const NetworkData& d = net.data();
  const auto& order = net.order();
  branches_.reserve(net.branches().size());
  for (const BranchPu& br : net.branches()) {
    const double vn_from_kv = d.nodes[order[br.from]].vn_kv, vn_to_kv = d.nodes[order[br.to]].vn_kv;
    if (br.kind == BranchKind::Line)
      branches_.push_back(line_blocks(d.lines[br.source], vn_from_kv));
    else
      branches_.push_back(transformer_blocks(d.transformers[br.source], br, vn_from_kv, vn_to_kv));
  }
  auto sweep = std::make_shared<detail::SweepBranches<Matrix3c>>();
  for (std::size_t b = 0; b < branches_.size(); ++b) {
    const PhaseBranch& y = branches_[b];
    detail::add_sweep_branch(*sweep, net.branches()[b].from, y.ff, y.ft, y.tf, y.tt);
  }
  sweep_ = std::move(sweep);
  const VectorXc balanced = flat_start_voltages(net);
  const Index n = net.n_nodes();
  flat_pu_.resize(3 * n);
  flat_angle_rad_.resize(3 * n);
  // The balanced flat start's angles come from arg(), which wraps; carry the unwrapped angle
  // the way the sweep does (slack angle minus the shifts on the path).
  VectorXd node_angle(n);
  node_angle[0] = d.slack.va_deg * kPi / 180.0;
  std::vector<char> reached(n, 0);
  reached[0] = 1;
  for (int pass = 0; pass < n; ++pass) {  // breadth-first order: one pass suffices when radial
    bool changed = false;
    for (const BranchPu& br : net.branches()) {
      if (reached[br.from] && !reached[br.to]) {
        node_angle[br.to] = node_angle[br.from] - std::arg(br.ratio);
        reached[br.to] = 1;
        changed = true;
      } else if (reached[br.to] && !reached[br.from]) {
        node_angle[br.from] = node_angle[br.to] + std::arg(br.ratio);
        reached[br.from] = 1;
        changed = true;
      }
    }
    if (!changed) break;
  }
  for (Index k = 0; k < n; ++k)
    for (int p = 0; p < 3; ++p) {
      flat_angle_rad_[3 * k + p] = node_angle[k] + phase_offset_rad(p);
      flat_pu_[3 * k + p] = std::polar(std::abs(balanced[k]), flat_angle_rad_[3 * k + p]);
    }
}

SparseMatrixXc PhaseNetwork::admittance_matrix() const {
  std::vector<Eigen::Triplet<Complex, int>> entries;
  entries.reserve(36 * branches_.size());
  const auto add = [&entries](Index row_node, Index col_node, const Matrix3c& block) {
    for (int i = 0; i < 3; ++i)
      for (int k = 0; k < 3; ++k)
        if (block(i, k) != Complex(0.0, 0.0))
          entries.emplace_back(3 * row_node + i, 3 * col_node + k, block(i, k));
  };
  for (std::size_t b = 0; b < branches_.size(); ++b) {
    const BranchPu& br = net_.branches()[b];
    const PhaseBranch& y = branches_[b];
    add(br.from, br.from, y.ff);
    add(br.from, br.to, y.ft);
    add(br.to, br.from, y.tf);
    add(br.to, br.to, y.tt);
  }
  const int n3 = 3 * net_.n_nodes();
  SparseMatrixXc y(n3, n3);
  y.setFromTriplets(entries.begin(), entries.end());
  // Every diagonal entry present: the Newton Jacobian's pattern needs it even where the
  // admittance cancels (a Dyn HV node's zero sequence).
  for (int i = 0; i < n3; ++i) y.coeffRef(i, i) += Complex(0.0, 0.0);
  y.makeCompressed();
  return y;
}

namespace {

/// Adds (p, q) on `phase` of row `pos`: all of it on one phase, a third on each for "abc".
void add_on_phase(RowMatrixXd& p_kw, RowMatrixXd& q_kvar, Index pos, Phase phase, double p,
                  double q) {
  if (phase == Phase::ABC) {
    for (int k = 0; k < 3; ++k) {
      p_kw(pos, k) += p / 3.0;
      q_kvar(pos, k) += q / 3.0;
    }
    return;
  }
  const int k = static_cast<int>(phase);
  p_kw(pos, k) += p;
  q_kvar(pos, k) += q;
}

}  // namespace

void phase_node_injections(const Network& net, const std::vector<Household>& households,
                           const std::vector<HouseholdSetpoint>& setpoints, RowMatrixXd& p_kw,
                           RowMatrixXd& q_kvar) {
  if (setpoints.size() != households.size())
    throw InputError("setpoints", "has " + std::to_string(setpoints.size()) +
                                      " entries, expected one per household (" +
                                      std::to_string(households.size()) + ")");
  p_kw = RowMatrixXd::Zero(net.n_nodes(), 3);
  q_kvar = RowMatrixXd::Zero(net.n_nodes(), 3);
  for (std::size_t k = 0; k < households.size(); ++k) {
    const Household& h = households[k];
    const HouseholdSetpoint& sp = setpoints[k];
    const Index pos = net.node_position(h.node, "households[" + std::to_string(k) + "].node");
    // Signs of household_injection: generation positive.
    add_on_phase(p_kw, q_kvar, pos, h.phase, -h.p_load_kw, -h.q_load_kvar);
    // A set-point of a device the household lacks sits on the household's phase, so that the
    // phases always sum to household_injection.
    const Phase pv = h.pv ? h.pv->phase.value_or(h.phase) : h.phase;
    const Phase ev = h.ev ? h.ev->phase.value_or(h.phase) : h.phase;
    const Phase hp = h.hp ? h.hp->phase.value_or(h.phase) : h.phase;
    add_on_phase(p_kw, q_kvar, pos, pv, sp.p_pv_kw, sp.q_pv_kvar);
    add_on_phase(p_kw, q_kvar, pos, ev, -sp.p_ev_kw, sp.q_ev_kvar);
    add_on_phase(p_kw, q_kvar, pos, hp, -sp.p_hp_kw, -sp.q_hp_kvar);
  }
}

}  // namespace dercoord
