#pragma once
// Input checks and result sizing shared by the Newton engine and the dispatch. The messages are
// the sweep's own (power_flow.cpp), so a caller sees the same error whichever engine runs.
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "dercoord/errors.hpp"
#include "dercoord/power_flow.hpp"

namespace dercoord::detail {

inline void validate_power_flow_options(const PowerFlowOptions& opt) {
  if (!std::isfinite(opt.tol_pu) || opt.tol_pu <= 0.0)
    throw InputError("power_flow.tol_pu", "must be finite and > 0");
  if (opt.max_iter < 1) throw InputError("power_flow.max_iter", "must be >= 1");
}

template <typename Vec>
void require_finite_injections(const Network& net, const Vec& p, const Vec& q) {
  if (p.size() != net.n_nodes())
    throw InputError("p_inj_kw", "has " + std::to_string(p.size()) + " entries, expected " +
                                     std::to_string(net.n_nodes()) + " (one per node)");
  if (q.size() != net.n_nodes())
    throw InputError("q_inj_kvar", "has " + std::to_string(q.size()) + " entries, expected " +
                                       std::to_string(net.n_nodes()) + " (one per node)");
  for (Index i = 0; i < net.n_nodes(); ++i) {
    if (!std::isfinite(p[i]))
      throw InputError("p_inj_kw[" + std::to_string(i) + "]",
                       "is not finite (node id " + std::to_string(net.data().nodes[i].id) + ")");
    if (!std::isfinite(q[i]))
      throw InputError("q_inj_kvar[" + std::to_string(i) + "]",
                       "is not finite (node id " + std::to_string(net.data().nodes[i].id) + ")");
  }
}

/// Memory of one step of a batch result (docs/bad_input.md, "Python API"): vm, va per node,
/// five arrays per branch, losses, slack power and the verify |dV| (8 bytes each), iterations,
/// status and method; a batch above kMaxBatchResultBytes is refused before it allocates.
inline double batch_result_bytes_per_step(const Network& net) {
  return 8.0 * (2.0 * static_cast<double>(net.n_nodes()) + 5.0 * static_cast<double>(net.n_branches()) + 3.0) + 6.0;
}
inline constexpr std::size_t kMaxBatchResultBytes = std::size_t{4} << 30;  // 4 GiB

inline void require_batch_shapes(const Network& net, const Eigen::Ref<const RowMatrixXd>& p,
                                 const Eigen::Ref<const RowMatrixXd>& q) {
  const Index n = net.n_nodes();
  if (p.cols() != n || q.cols() != n || p.rows() != q.rows())
    throw InputError("p_inj_kw", "shapes must be (steps, " + std::to_string(n) +
                                     ") for both p and q; got (" + std::to_string(p.rows()) +
                                     ", " + std::to_string(p.cols()) + ") and (" +
                                     std::to_string(q.rows()) + ", " + std::to_string(q.cols()) +
                                     ")");
  const double bytes = batch_result_bytes_per_step(net) * static_cast<double>(p.rows());
  if (bytes > static_cast<double>(kMaxBatchResultBytes))
    throw InputError("p_inj_kw", std::to_string(p.rows()) + " steps of " + std::to_string(n) +
                                     " nodes and " + std::to_string(net.n_branches()) +
                                     " branches need " + std::to_string(static_cast<long long>(bytes / (1 << 20))) +
                                     " MiB of results, above the batch limit of " +
                                     std::to_string(kMaxBatchResultBytes >> 20) +
                                     " MiB: solve the steps in chunks");
  if (!p.allFinite()) throw InputError("p_inj_kw", "contains NaN or inf");
  if (!q.allFinite()) throw InputError("q_inj_kvar", "contains NaN or inf");
}

/// Every array of a batch result sized for `steps`; verify_max_dv_pu NaN (not run).
inline PowerFlowBatchResult sized_batch_result(const Network& net, Eigen::Index steps) {
  PowerFlowBatchResult r;
  const Index n = net.n_nodes(), nb = net.n_branches();
  r.status.resize(steps);
  r.iterations.resize(steps);
  r.vm_pu.resize(steps, n);
  r.va_deg.resize(steps, n);
  for (RowMatrixXd* m : {&r.loading_percent, &r.i_from_a, &r.i_to_a, &r.p_from_kw, &r.q_from_kvar})
    m->resize(steps, nb);
  r.losses_kw.resize(steps);
  r.p_slack_kw.resize(steps);
  r.verify_max_dv_pu = VectorXd::Constant(steps, std::numeric_limits<double>::quiet_NaN());
  return r;
}

/// A step that did not converge: NaN rows (its numbers are not a result), counted.
inline void mark_step_not_converged(Eigen::Index t, PowerFlowBatchResult& r) {
  ++r.n_not_converged;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (RowMatrixXd* m : {&r.vm_pu, &r.va_deg, &r.loading_percent, &r.i_from_a, &r.i_to_a,
                         &r.p_from_kw, &r.q_from_kvar})
    m->row(t).setConstant(nan);
  r.losses_kw[t] = r.p_slack_kw[t] = nan;
}

/// No engine returns `converged` with a number that is not finite: a result whose voltages,
/// flows, losses or slack power hold NaN / inf (a per-unit system that overflowed, e.g. a
/// 1e-300 tap ratio built in code) is `diverged` instead.
inline bool all_finite(const PowerFlowResult& r) {
  for (const VectorXd* v : {&r.vm_pu, &r.va_deg, &r.i_from_a, &r.i_to_a, &r.loading_percent,
                            &r.p_from_kw, &r.q_from_kvar, &r.p_to_kw, &r.q_to_kvar})
    if (!v->allFinite()) return false;
  return std::isfinite(r.losses_kw) && std::isfinite(r.losses_kvar) &&
         std::isfinite(r.p_slack_kw) && std::isfinite(r.q_slack_kvar);
}

inline void demote_if_not_finite(PowerFlowResult& r) {
  if (r.converged() && !all_finite(r)) r.status = PowerFlowStatus::Diverged;
}

/// Row t of a batch: a converged step with a non-finite number becomes a diverged one (NaN row).
inline void demote_row_if_not_finite(Eigen::Index t, PowerFlowBatchResult& r) {
  if (r.status[t] != PowerFlowStatus::Converged) return;
  bool ok = std::isfinite(r.losses_kw[t]) && std::isfinite(r.p_slack_kw[t]);
  for (const RowMatrixXd* m : {&r.vm_pu, &r.va_deg, &r.loading_percent, &r.i_from_a, &r.i_to_a,
                               &r.p_from_kw, &r.q_from_kvar})
    ok = ok && m->row(t).allFinite();
  if (ok) return;
  r.status[t] = PowerFlowStatus::Diverged;
  mark_step_not_converged(t, r);
}

/// One branch at a solution, in the element's own orientation (from_node / hv_node first).
struct BranchEnds {
  double i_from_a, i_to_a, loading_percent;
  Complex s_from_pu, s_to_pu;  // power into the branch at each end
};

/// A branch's ends from its terminal voltages and the currents flowing into it at each end
/// (pu, in BranchPu's from -> to orientation), turned to the element's own orientation.
inline BranchEnds branch_ends(const BranchPu& br, Complex v_from, Complex v_to,
                              Complex i_into_from, Complex i_into_to) {
  const double i_near_a = std::sqrt(std::norm(i_into_from)) * br.i_base_from_a;
  const double i_far_a = std::sqrt(std::norm(i_into_to)) * br.i_base_to_a;
  const double loading = 100.0 * std::max(i_near_a / br.i_max_from_a, i_far_a / br.i_max_to_a);
  const Complex s_near = v_from * std::conj(i_into_from), s_far = v_to * std::conj(i_into_to);
  if (br.reversed) return {i_far_a, i_near_a, loading, s_far, s_near};
  return {i_near_a, i_far_a, loading, s_near, s_far};
}

inline void store_branch(PowerFlowResult& r, Index e, const BranchEnds& f) {
  r.i_from_a[e] = f.i_from_a;
  r.i_to_a[e] = f.i_to_a;
  r.loading_percent[e] = f.loading_percent;
  r.p_from_kw[e] = f.s_from_pu.real() * 1000.0 * kBaseMva;
  r.q_from_kvar[e] = f.s_from_pu.imag() * 1000.0 * kBaseMva;
  r.p_to_kw[e] = f.s_to_pu.real() * 1000.0 * kBaseMva;
  r.q_to_kvar[e] = f.s_to_pu.imag() * 1000.0 * kBaseMva;
}

inline void store_branch(PowerFlowBatchResult& r, Eigen::Index t, Index e, const BranchEnds& f) {
  r.loading_percent(t, e) = f.loading_percent;
  r.i_from_a(t, e) = f.i_from_a;
  r.i_to_a(t, e) = f.i_to_a;
  r.p_from_kw(t, e) = f.s_from_pu.real() * 1000.0 * kBaseMva;
  r.q_from_kvar(t, e) = f.s_from_pu.imag() * 1000.0 * kBaseMva;
}

/// Every branch array of a single result sized for `nb` branches.
inline void size_branch_arrays(PowerFlowResult& r, Index nb) {
  for (VectorXd* v : {&r.i_from_a, &r.i_to_a, &r.loading_percent, &r.p_from_kw, &r.q_from_kvar,
                      &r.p_to_kw, &r.q_to_kvar})
    v->resize(nb);
}

}  // namespace dercoord::detail
