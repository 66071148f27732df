#include "dercoord/power_flow_3ph.hpp"

#include <cmath>
#include <limits>
#include <memory>

#include "dercoord/errors.hpp"
#include "power_flow_checks.hpp"
#include "sweep_core.hpp"

namespace dercoord {
namespace {

constexpr double kRadToDeg = 57.29577951308232;
/// kW per pu of one phase's power (the phase base is kBaseMva / 3).
constexpr double kKwPerPhasePu = 1000.0 * kBaseMva / 3.0;
const double kNaN = std::numeric_limits<double>::quiet_NaN();

Vector3c phase_triple(const VectorXc& v, Index node) { return v.segment<3>(3 * node); }

/// |z| without hypot's overflow care (std::abs): our values are O(1) pu or O(kA) currents,
/// and hypot was the results' largest cost.
double magnitude(const Complex& z) { return std::sqrt(std::norm(z)); }

// ---------------------------------------------------------------------------------------------
// Inputs.

void require_finite_phase_injections(const PhaseNetwork& net, const Eigen::Ref<const RowMatrixXd>& p,
                                     const Eigen::Ref<const RowMatrixXd>& q) {
  const Index n = net.n_nodes();
  for (const auto& [m, name] : {std::pair{&p, "p_kw"}, std::pair{&q, "q_kvar"}}) {
    if (m->rows() != n || m->cols() != 3)
      throw InputError(name, "shape must be (" + std::to_string(n) + ", 3) (nodes, phases), got (" +
                                 std::to_string(m->rows()) + ", " + std::to_string(m->cols()) + ")");
    for (Index i = 0; i < n; ++i)
      if (!m->row(i).allFinite())
        throw InputError(std::string(name) + "[" + std::to_string(i) + "]",
                         "is not finite (node id " + std::to_string(net.network().data().nodes[i].id) + ")");
  }
}

/// Per-phase injections (pu of the phase base) in the 3 n layout, internal node order, from
/// `kw(pos, phase)` and `kvar(pos, phase)` (NetworkData position).
template <class Kw, class Kvar>
void phase_injections_pu(const Network& net, const Kw& kw, const Kvar& kvar, VectorXc& s_pu) {
  const auto& order = net.order();
  s_pu.resize(3 * net.n_nodes());
  for (Index k = 0; k < net.n_nodes(); ++k)
    for (int ph = 0; ph < 3; ++ph)
      s_pu[3 * k + ph] = Complex(kw(order[k], ph), kvar(order[k], ph)) / kKwPerPhasePu;
}

// ---------------------------------------------------------------------------------------------
// The engines: both leave the solved voltages in a 3 n vector (internal order).

struct EngineOutcome {
  PowerFlowStatus status = PowerFlowStatus::Diverged;
  int iterations = 0;
  double max_mismatch_pu = 0.0;
};

/// The phase-frame sweep on the chain-collapsed tree: its branch matrices once, the reduction
/// rebuilt only when an injection appears on a collapsed node, its state reused across steps.
class PhaseSweep {
 public:
  explicit PhaseSweep(const PhaseNetwork& net)
      : net_(net), collapse_(net.sweep_branches()), s_(net.n_nodes()), loaded_(net.n_nodes(), 0),
        state_(0) {}
  /// Solves for `s_pu` starting from `v_pu` (both 3 n), which receives the result.
  EngineOutcome solve(const VectorXc& s_pu, VectorXc& v_pu, const PowerFlowOptions& opt) {
    const Index n = net_.n_nodes();
    for (Index k = 0; k < n; ++k) {
      s_[k] = phase_triple(s_pu, k);
      loaded_[k] = k > 0 && !s_[k].isZero(0.0);
    }
    if (!collapse_.covers(loaded_)) {
      collapse_.build(loaded_);
      state_ = detail::SweepState<Vector3c>(static_cast<Index>(collapse_.kept().size()));
    }
    const std::vector<Index>& kept = collapse_.kept();
    for (std::size_t r = 0; r < kept.size(); ++r) {
      state_.s[r] = s_[kept[r]];
      state_.loaded[r] = loaded_[kept[r]];
      state_.v[r] = phase_triple(v_pu, kept[r]);
    }
    collapse_.start(n, [&](Index k) { return phase_triple(v_pu, k); });
    const detail::SweepCoreOutcome out =
        detail::run_sweep(collapse_.reduced(), state_, opt, [&](const auto& w, double change, int it) {
          return collapse_.full_change(w, change, it, opt.tol_pu);
        });
    if (out.status != PowerFlowStatus::Converged) collapse_.materialize(state_);
    for (Index k = 0; k < n; ++k) v_pu.segment<3>(3 * k) = collapse_.v()[k];
    return {out.status, out.iterations, out.last_change_pu};
  }

 private:
  const PhaseNetwork& net_;
  detail::ChainCollapse<Matrix3c, Vector3c> collapse_;
  std::vector<Vector3c> s_;
  std::vector<char> loaded_;
  detail::SweepState<Vector3c> state_;
};

/// The balanced Newton machinery on the phase-frame Ybus, the slack's three phases fixed.
class PhaseNewton {
 public:
  explicit PhaseNewton(const PhaseNetwork& net)
      : solver_(net.admittance_matrix(), 3, net.flat_start_pu()) {}
  EngineOutcome solve(const VectorXc& s_pu, VectorXc& v_pu, const PowerFlowOptions& opt) {
    const NewtonOutcome out = solver_.solve(s_pu, v_pu, opt);
    return {out.status, out.iterations, out.max_mismatch_pu};
  }

 private:
  NewtonSolver solver_;
};

// ---------------------------------------------------------------------------------------------
// Results from the voltages, shared by both engines.

struct BranchPhases {
  Vector3c i_from, i_to;  // into the branch, element orientation
  Vector3c s_from, s_to;  // pu of the phase base
  const BranchPu* br;
};

BranchPhases branch_phases(const PhaseNetwork& net, Index b, const VectorXc& v) {
  const BranchPu& br = net.network().branches()[b];
  const PhaseBranch& y = net.branches()[b];
  const Vector3c vf = phase_triple(v, br.from), vt = phase_triple(v, br.to);
  // A plain line (ff = tt = -ft = -tf) carries one current: one product instead of four, and
  // the voltage drop is taken before the product rather than cancelled after it.
  const bool plain = net.sweep_branches().plain[b];
  const Vector3c i_f = plain ? Vector3c(y.ff * (vf - vt)) : Vector3c(y.ff * vf + y.ft * vt);
  const Vector3c i_t = plain ? Vector3c(-i_f) : Vector3c(y.tf * vf + y.tt * vt);
  const Vector3c s_f = vf.cwiseProduct(i_f.conjugate()), s_t = vt.cwiseProduct(i_t.conjugate());
  if (br.reversed) return {i_t, i_f, s_t, s_f, &br};
  return {i_f, i_t, s_f, s_t, &br};
}

/// Current base and rating at the element's own from / to ends.
void end_ratings(const BranchPu& br, double& base_from, double& base_to, double& max_from, double& max_to) {
  base_from = br.reversed ? br.i_base_to_a : br.i_base_from_a;
  base_to = br.reversed ? br.i_base_from_a : br.i_base_to_a;
  max_from = br.reversed ? br.i_max_to_a : br.i_max_from_a;
  max_to = br.reversed ? br.i_max_from_a : br.i_max_to_a;
}

void size_result(PowerFlowResult3& r, Index n, Index nb) {
  r.vm_pu.resize(n, 3);
  r.va_deg.resize(n, 3);
  r.vuf_percent.resize(n);
  for (RowMatrixXd* m : {&r.i_from_a, &r.i_to_a, &r.loading_percent, &r.p_from_kw, &r.q_from_kvar,
                         &r.p_to_kw, &r.q_to_kvar})
    m->resize(nb, 3);
}

void fill_nodes(const PhaseNetwork& net, const VectorXc& v, PowerFlowResult3& r) {
  const auto& order = net.network().order();
  const VectorXc& flat = net.flat_start_pu();
  for (Index k = 0; k < net.n_nodes(); ++k) {
    const Index pos = order[k];
    for (int ph = 0; ph < 3; ++ph) {
      const Eigen::Index i = 3 * k + ph;
      r.vm_pu(pos, ph) = magnitude(v[i]);
      // arg(v conj(flat)) = arg(v / flat): |flat| > 0, and no complex division.
      r.va_deg(pos, ph) = (net.flat_angle_rad()[i] + std::arg(v[i] * std::conj(flat[i]))) * kRadToDeg;
    }
    const Vector3c vk = phase_triple(v, k);
    r.vuf_percent[pos] = 100.0 * magnitude(negative_sequence(vk)) / magnitude(positive_sequence(vk));
  }
}

void fill_branches(const PhaseNetwork& net, const VectorXc& v, PowerFlowResult3& r, Complex& losses) {
  const Network& n = net.network();
  losses = Complex(0.0, 0.0);
  for (Index e = 0; e < n.n_branches(); ++e) {
    const BranchPhases f = branch_phases(net, n.branch_of_element()[e], v);
    double base_from, base_to, max_from, max_to;
    end_ratings(*f.br, base_from, base_to, max_from, max_to);
    for (int ph = 0; ph < 3; ++ph) {
      r.i_from_a(e, ph) = magnitude(f.i_from[ph]) * base_from;
      r.i_to_a(e, ph) = magnitude(f.i_to[ph]) * base_to;
      r.loading_percent(e, ph) = 100.0 * std::max(r.i_from_a(e, ph) / max_from, r.i_to_a(e, ph) / max_to);
      r.p_from_kw(e, ph) = f.s_from[ph].real() * kKwPerPhasePu;
      r.q_from_kvar(e, ph) = f.s_from[ph].imag() * kKwPerPhasePu;
      r.p_to_kw(e, ph) = f.s_to[ph].real() * kKwPerPhasePu;
      r.q_to_kvar(e, ph) = f.s_to[ph].imag() * kKwPerPhasePu;
    }
    losses += (f.s_from + f.s_to).sum();
  }
}

/// What the source supplies (pu of the phase base, all phases): into its branches minus its
/// own injection.
Complex slack_power(const PhaseNetwork& net, const VectorXc& v, const VectorXc& s_pu) {
  const Network& n = net.network();
  Complex out(0.0, 0.0);
  const Vector3c v0 = phase_triple(v, 0);
  for (Index b = 0; b < n.n_branches(); ++b) {
    const BranchPu& br = n.branches()[b];
    const PhaseBranch& y = net.branches()[b];
    if (br.from == 0) out += v0.dot(y.ff * v0 + y.ft * phase_triple(v, br.to));  // dot conjugates v0
    if (br.to == 0) out += v0.dot(y.tf * phase_triple(v, br.from) + y.tt * v0);
  }
  // v0.dot(i) = sum conj(v0) i = conj(sum v0 conj(i)).
  return std::conj(out) - phase_triple(s_pu, 0).sum();
}

bool all_finite(const PowerFlowResult3& r) {
  for (const RowMatrixXd* m : {&r.vm_pu, &r.va_deg, &r.i_from_a, &r.i_to_a, &r.loading_percent,
                               &r.p_from_kw, &r.q_from_kvar, &r.p_to_kw, &r.q_to_kvar})
    if (!m->allFinite()) return false;
  return r.vuf_percent.allFinite() && std::isfinite(r.losses_kw) && std::isfinite(r.p_slack_kw) &&
         std::isfinite(r.q_slack_kvar);
}

/// Every number of `r` from the solved voltages; NaN when not converged (not a result).
void fill_result(const PhaseNetwork& net, const VectorXc& v, const VectorXc& s_pu, PowerFlowResult3& r) {
  size_result(r, net.n_nodes(), net.network().n_branches());
  if (!r.converged()) {
    for (RowMatrixXd* m : {&r.vm_pu, &r.va_deg, &r.i_from_a, &r.i_to_a, &r.loading_percent,
                           &r.p_from_kw, &r.q_from_kvar, &r.p_to_kw, &r.q_to_kvar})
      m->setConstant(kNaN);
    r.vuf_percent.setConstant(kNaN);
    r.losses_kw = r.losses_kvar = r.p_slack_kw = r.q_slack_kvar = kNaN;
    return;
  }
  fill_nodes(net, v, r);
  Complex losses;
  fill_branches(net, v, r, losses);
  const Complex slack = slack_power(net, v, s_pu);
  r.losses_kw = losses.real() * kKwPerPhasePu;
  r.losses_kvar = losses.imag() * kKwPerPhasePu;
  r.p_slack_kw = slack.real() * kKwPerPhasePu;
  r.q_slack_kvar = slack.imag() * kKwPerPhasePu;
  if (!all_finite(r)) {
    r.status = PowerFlowStatus::Diverged;
    fill_result(net, v, s_pu, r);
  }
}

// ---------------------------------------------------------------------------------------------
// Dispatch: which engine, and the auto fallback.

std::string outcome_text(const EngineOutcome& o) {
  return to_string(o.status) + " after " + std::to_string(o.iterations) + " iterations";
}

/// Engines of one solve or one batch, built on first use (Newton's symbolic analysis once).
class Engines {
 public:
  Engines(const PhaseNetwork& net, const PowerFlowOptions& opt) : net_(net), opt_(opt) {
    const Network& n = net.network();
    if (opt.method == PowerFlowMethod::Sweep)
      n.require_radial("the backward-forward sweep (power-flow method \"sweep\")");
    first_ = (opt.method == PowerFlowMethod::Newton || !n.is_radial()) ? PowerFlowMethod::Newton
                                                                        : PowerFlowMethod::Sweep;
    if (opt.method == PowerFlowMethod::Auto)
      reason_ = n.is_radial() ? "auto: sweep, radial network"
                              : "auto: newton, meshed network (" + std::to_string(n.n_loops()) + " loops)";
    else
      reason_ = to_string(opt.method) + ": requested";
  }
  const std::string& reason() const noexcept { return reason_; }

  /// One step from `v_pu` (overwritten): the first engine, a retry from the flat start when
  /// `v_pu` was a warm start, and in auto on a radial network newton when the sweep did not
  /// converge.
  EngineOutcome solve(const VectorXc& s_pu, VectorXc& v_pu, bool warm, PowerFlowMethod& used,
                      std::string& why) {
    used = first_;
    why.clear();
    EngineOutcome out = run(first_, s_pu, v_pu);
    if (out.status != PowerFlowStatus::Converged && warm) {
      v_pu = net_.flat_start_pu();  // a bad warm start must not poison the step
      out = run(first_, s_pu, v_pu);
    }
    if (out.status == PowerFlowStatus::Converged || opt_.method != PowerFlowMethod::Auto ||
        first_ != PowerFlowMethod::Sweep)
      return out;
    why = "auto: newton, the sweep did not converge (" + outcome_text(out) + ")";
    used = PowerFlowMethod::Newton;
    v_pu = net_.flat_start_pu();
    out = run(PowerFlowMethod::Newton, s_pu, v_pu);
    if (out.status != PowerFlowStatus::Converged)
      why += "; newton did not converge either (" + outcome_text(out) + ")";
    return out;
  }

 private:
  EngineOutcome run(PowerFlowMethod m, const VectorXc& s_pu, VectorXc& v_pu) {
    if (m == PowerFlowMethod::Sweep) {
      if (!sweep_) sweep_ = std::make_unique<PhaseSweep>(net_);
      return sweep_->solve(s_pu, v_pu, opt_);
    }
    if (!newton_) newton_ = std::make_unique<PhaseNewton>(net_);
    return newton_->solve(s_pu, v_pu, opt_);
  }

  const PhaseNetwork& net_;
  PowerFlowOptions opt_;
  PowerFlowMethod first_ = PowerFlowMethod::Sweep;
  std::string reason_;
  std::unique_ptr<PhaseSweep> sweep_;
  std::unique_ptr<PhaseNewton> newton_;
};

void require_batch_shapes_3ph(const PhaseNetwork& net, const Eigen::Ref<const RowMatrixXd>& p,
                              const Eigen::Ref<const RowMatrixXd>& q) {
  const Index n3 = 3 * net.n_nodes();
  if (p.cols() != n3 || q.cols() != n3 || p.rows() != q.rows())
    throw InputError("p_kw", "shapes must be (steps, " + std::to_string(n3) +
                                 ") (steps, nodes * 3) for both p and q; got (" +
                                 std::to_string(p.rows()) + ", " + std::to_string(p.cols()) +
                                 ") and (" + std::to_string(q.rows()) + ", " +
                                 std::to_string(q.cols()) + ")");
  const double bytes = 8.0 * static_cast<double>(p.rows()) *
                       (7.0 * net.n_nodes() + 3.0 * net.network().n_branches() + 3.0);
  if (bytes > static_cast<double>(detail::kMaxBatchResultBytes))
    throw InputError("p_kw", std::to_string(p.rows()) + " steps need " +
                                 std::to_string(static_cast<long long>(bytes / (1 << 20))) +
                                 " MiB of results, above the batch limit of " +
                                 std::to_string(detail::kMaxBatchResultBytes >> 20) +
                                 " MiB: solve the steps in chunks");
  if (!p.allFinite()) throw InputError("p_kw", "contains NaN or inf");
  if (!q.allFinite()) throw InputError("q_kvar", "contains NaN or inf");
}

PowerFlowBatchResult3 sized_batch(const PhaseNetwork& net, Eigen::Index steps) {
  PowerFlowBatchResult3 r;
  const Index n = net.n_nodes(), nb = net.network().n_branches();
  r.status.resize(steps);
  r.iterations.resize(steps);
  r.vm_pu.resize(steps, 3 * n);
  r.va_deg.resize(steps, 3 * n);
  r.vuf_percent.resize(steps, n);
  r.loading_percent.resize(steps, 3 * nb);
  r.losses_kw.resize(steps);
  r.p_slack_kw.resize(steps);
  r.method_used.resize(steps);
  return r;
}

void store_row(const PowerFlowResult3& s, Eigen::Index t, PowerFlowBatchResult3& r) {
  r.status[t] = s.status;
  r.iterations[t] = s.iterations;
  r.vm_pu.row(t) = Eigen::Map<const Eigen::RowVectorXd>(s.vm_pu.data(), s.vm_pu.size());
  r.va_deg.row(t) = Eigen::Map<const Eigen::RowVectorXd>(s.va_deg.data(), s.va_deg.size());
  r.vuf_percent.row(t) = s.vuf_percent.transpose();
  r.loading_percent.row(t) =
      Eigen::Map<const Eigen::RowVectorXd>(s.loading_percent.data(), s.loading_percent.size());
  r.losses_kw[t] = s.losses_kw;
  r.p_slack_kw[t] = s.p_slack_kw;
  if (!s.converged()) ++r.n_not_converged;
}

}  // namespace

PowerFlowResult3 solve_power_flow_3ph(const PhaseNetwork& net, const Eigen::Ref<const RowMatrixXd>& p_kw,
                                      const Eigen::Ref<const RowMatrixXd>& q_kvar,
                                      const PowerFlowOptions& opt) {
  detail::validate_power_flow_options(opt);
  require_finite_phase_injections(net, p_kw, q_kvar);
  Engines engines(net, opt);
  VectorXc s_pu;
  phase_injections_pu(net.network(), [&](Index pos, int ph) { return p_kw(pos, ph); },
                      [&](Index pos, int ph) { return q_kvar(pos, ph); }, s_pu);
  VectorXc v_pu = net.flat_start_pu();
  PowerFlowResult3 r;
  std::string why;
  const EngineOutcome out = engines.solve(s_pu, v_pu, false, r.method_used, why);
  r.status = out.status;
  r.iterations = out.iterations;
  r.max_mismatch_pu = out.max_mismatch_pu;
  r.method_reason = why.empty() ? engines.reason() : why;
  fill_result(net, v_pu, s_pu, r);
  return r;
}

PowerFlowBatchResult3 solve_power_flow_3ph_batch(const PhaseNetwork& net,
                                                 const Eigen::Ref<const RowMatrixXd>& p_kw,
                                                 const Eigen::Ref<const RowMatrixXd>& q_kvar,
                                                 const PowerFlowOptions& opt) {
  detail::validate_power_flow_options(opt);
  require_batch_shapes_3ph(net, p_kw, q_kvar);
  Engines engines(net, opt);
  PowerFlowBatchResult3 r = sized_batch(net, p_kw.rows());
  VectorXc s_pu, v_pu = net.flat_start_pu();
  PowerFlowResult3 step;
  std::string why;
  for (Eigen::Index t = 0; t < p_kw.rows(); ++t) {
    phase_injections_pu(net.network(), [&](Index pos, int ph) { return p_kw(t, 3 * pos + ph); },
                        [&](Index pos, int ph) { return q_kvar(t, 3 * pos + ph); }, s_pu);
    step.method_used = PowerFlowMethod::Sweep;
    const EngineOutcome out = engines.solve(s_pu, v_pu, t > 0, step.method_used, why);
    step.status = out.status;
    step.iterations = out.iterations;
    if (!why.empty()) ++r.n_fallbacks;
    fill_result(net, v_pu, s_pu, step);
    store_row(step, t, r);
    r.method_used[t] = step.method_used;
    if (!step.converged()) v_pu = net.flat_start_pu();
  }
  r.method_reason = engines.reason();
  if (r.n_fallbacks > 0)
    r.method_reason += "; " + std::to_string(r.n_fallbacks) +
                       " steps fell back to newton (the sweep did not converge)";
  return r;
}

std::string phase_name(int phase) {
  static const char* names[] = {"a", "b", "c"};
  return phase >= 0 && phase < 3 ? names[phase] : "";
}

std::vector<Violation> check_limits_3ph(const Network& net, const PowerFlowResult3& pf,
                                        const Limits& limits) {
  if (!pf.converged())
    throw Error("check_limits_3ph: the power flow did not converge (" + to_string(pf.status) +
                "); its numbers are not a result");
  std::vector<Violation> out;
  const NetworkData& d = net.data();
  const Index slack = net.order()[0];
  for (Index i = 0; i < net.n_nodes(); ++i) {
    if (i == slack) continue;
    const Id id = d.nodes[i].id;
    for (int ph = 0; ph < 3; ++ph) {
      const double vm = pf.vm_pu(i, ph);
      if (vm < limits.v_min_pu) out.push_back({ViolationKind::UnderVoltage, i, id, vm, limits.v_min_pu, ph});
      else if (vm > limits.v_max_pu) out.push_back({ViolationKind::OverVoltage, i, id, vm, limits.v_max_pu, ph});
    }
    if (limits.vuf_max_percent && pf.vuf_percent[i] > *limits.vuf_max_percent)
      out.push_back({ViolationKind::Unbalance, i, id, pf.vuf_percent[i], *limits.vuf_max_percent, -1});
  }
  for (Index e = 0; e < net.n_branches(); ++e) {
    const Id id = net.element_id(e);
    for (int ph = 0; ph < 3; ++ph)
      if (pf.loading_percent(e, ph) > limits.loading_max_percent)
        out.push_back({ViolationKind::Overloading, e, id, pf.loading_percent(e, ph),
                       limits.loading_max_percent, ph});
  }
  return out;
}

}  // namespace dercoord
