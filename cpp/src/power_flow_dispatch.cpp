// Method choice (auto | sweep | newton), the auto fallback and the cross-check of the engines.
#include <cstdio>
#include <cmath>
#include <limits>

#include "dercoord/errors.hpp"
#include "dercoord/newton_power_flow.hpp"
#include "dercoord/power_flow.hpp"
#include "power_flow_checks.hpp"

namespace dercoord {
namespace {

/// A |dV| in the reason text: std::to_string would print 1e-13 as 0.000000.
std::string scientific(double x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.2e", x);
  return buf;
}


constexpr double kDegToRad = 0.017453292519943295;
const char* const kSweepNeeds = "the backward-forward sweep (power-flow method \"sweep\")";

/// The engine to run first, why, and whether a failure is retried with Newton.
struct Choice {
  PowerFlowMethod method = PowerFlowMethod::Sweep;
  std::string reason;
  bool fallback = false;
};

Choice choose(const Network& net, const PowerFlowOptions& opt) {
  switch (opt.method) {
    case PowerFlowMethod::Sweep:
      net.require_radial(kSweepNeeds);
      return {PowerFlowMethod::Sweep, "sweep: requested", false};
    case PowerFlowMethod::Newton:
      return {PowerFlowMethod::Newton, "newton: requested", false};
    case PowerFlowMethod::Auto:
      break;
  }
  if (!net.is_radial())
    return {PowerFlowMethod::Newton,
            "auto: newton, the network is meshed (" + std::to_string(net.n_loops()) +
                (net.n_loops() == 1 ? " loop)" : " independent loops)"),
            false};
  return {PowerFlowMethod::Sweep, "auto: sweep, the network is radial", true};
}

std::string outcome_text(PowerFlowStatus status, int iterations) {
  return to_string(status) + " after " + std::to_string(iterations) + " iterations";
}

/// Largest |V_a - V_b| over the nodes (pu), from magnitudes and angles (deg).
template <typename RowA, typename RowB>
double max_dv_pu(const RowA& vm_a, const RowA& va_a, const RowB& vm_b, const RowB& va_b) {
  double worst = 0.0;
  for (Eigen::Index i = 0; i < vm_a.size(); ++i) {
    const Complex a = std::polar(vm_a[i], va_a[i] * kDegToRad);
    const Complex b = std::polar(vm_b[i], va_b[i] * kDegToRad);
    worst = std::max(worst, std::abs(a - b));
  }
  return worst;
}

PowerFlowResult run_engine(PowerFlowMethod method, const Network& net,
                           const Eigen::Ref<const VectorXd>& p, const Eigen::Ref<const VectorXd>& q,
                           const PowerFlowOptions& opt) {
  return method == PowerFlowMethod::Newton ? solve_power_flow_newton(net, p, q, opt)
                                           : solve_power_flow(net, p, q, opt);
}

/// opt.verify: solve with the engine that did not produce `r` and record the largest |dV|.
void cross_check(const Network& net, const Eigen::Ref<const VectorXd>& p,
                 const Eigen::Ref<const VectorXd>& q, const PowerFlowOptions& opt,
                 PowerFlowResult& r) {
  if (!net.is_radial()) {
    r.method_reason += "; verify: skipped, the sweep needs a radial network";
    return;
  }
  const PowerFlowMethod other = r.method_used == PowerFlowMethod::Newton ? PowerFlowMethod::Sweep
                                                                         : PowerFlowMethod::Newton;
  const PowerFlowResult check = run_engine(other, net, p, q, opt);
  if (!r.converged() || !check.converged()) {
    r.method_reason += "; verify: not compared, " + to_string(other) + " " +
                       outcome_text(check.status, check.iterations);
    return;
  }
  r.verify_max_dv_pu = max_dv_pu(r.vm_pu, r.va_deg, check.vm_pu, check.va_deg);
  r.method_reason += "; verify: " + to_string(other) + " agrees within max |dV| " +
                     scientific(r.verify_max_dv_pu) + " pu";
}

/// Row t of a batch from a single-step result (a step the auto fallback re-solved).
void copy_into_row(const PowerFlowResult& s, Eigen::Index t, PowerFlowBatchResult& r) {
  r.status[t] = s.status;
  r.iterations[t] = s.iterations;
  r.vm_pu.row(t) = s.vm_pu.transpose();
  r.va_deg.row(t) = s.va_deg.transpose();
  r.loading_percent.row(t) = s.loading_percent.transpose();
  r.i_from_a.row(t) = s.i_from_a.transpose();
  r.i_to_a.row(t) = s.i_to_a.transpose();
  r.p_from_kw.row(t) = s.p_from_kw.transpose();
  r.q_from_kvar.row(t) = s.q_from_kvar.transpose();
  r.losses_kw[t] = s.losses_kw;
  r.p_slack_kw[t] = s.p_slack_kw;
}

/// Auto on a radial network: every step the sweep did not converge is re-solved by Newton from
/// a flat start; rows of steps neither engine solved stay NaN.
void fall_back_to_newton(const Network& net, const Eigen::Ref<const RowMatrixXd>& p,
                         const Eigen::Ref<const RowMatrixXd>& q, const PowerFlowOptions& opt,
                         PowerFlowBatchResult& r) {
  int still_failing = 0;
  for (Eigen::Index t = 0; t < p.rows(); ++t) {
    if (r.status[t] == PowerFlowStatus::Converged) continue;
    const PowerFlowResult s = solve_power_flow_newton(net, p.row(t).transpose(),
                                                      q.row(t).transpose(), opt);
    r.method_used[t] = PowerFlowMethod::Newton;
    ++r.n_fallbacks;
    if (!s.converged()) {
      ++still_failing;
      r.status[t] = s.status;
      r.iterations[t] = s.iterations;
      continue;
    }
    copy_into_row(s, t, r);
  }
  r.n_not_converged = still_failing;
  if (r.n_fallbacks > 0)
    r.method_reason += "; " + std::to_string(r.n_fallbacks) +
                       " steps fell back to newton (the sweep did not converge), " +
                       std::to_string(still_failing) + " of them did not converge either";
}

PowerFlowBatchResult run_batch_engine(PowerFlowMethod method, const Network& net,
                                      const Eigen::Ref<const RowMatrixXd>& p,
                                      const Eigen::Ref<const RowMatrixXd>& q,
                                      const PowerFlowOptions& opt) {
  if (method == PowerFlowMethod::Newton) return solve_power_flow_batch_newton(net, p, q, opt);
  PowerFlowBatchResult r = solve_power_flow_batch(net, p, q, opt);
  r.method_used.assign(p.rows(), PowerFlowMethod::Sweep);
  r.verify_max_dv_pu = VectorXd::Constant(p.rows(), std::numeric_limits<double>::quiet_NaN());
  return r;
}

/// opt.verify for a batch: the whole batch again with the other engine, |dV| per step where
/// both converged (NaN elsewhere).
void cross_check_batch(const Network& net, const Eigen::Ref<const RowMatrixXd>& p,
                       const Eigen::Ref<const RowMatrixXd>& q, const PowerFlowOptions& opt,
                       PowerFlowMethod first, PowerFlowBatchResult& r) {
  if (!net.is_radial()) {
    r.method_reason += "; verify: skipped, the sweep needs a radial network";
    return;
  }
  const PowerFlowMethod other =
      first == PowerFlowMethod::Newton ? PowerFlowMethod::Sweep : PowerFlowMethod::Newton;
  const PowerFlowBatchResult check = run_batch_engine(other, net, p, q, opt);
  double worst = 0.0;
  int compared = 0;
  for (Eigen::Index t = 0; t < p.rows(); ++t) {
    if (r.status[t] != PowerFlowStatus::Converged ||
        check.status[t] != PowerFlowStatus::Converged || r.method_used[t] == other)
      continue;
    const RowMatrixXd& vm = r.vm_pu;  // const rows, like check's
    const RowMatrixXd& va = r.va_deg;
    r.verify_max_dv_pu[t] =
        max_dv_pu(vm.row(t), va.row(t), check.vm_pu.row(t), check.va_deg.row(t));
    worst = std::max(worst, r.verify_max_dv_pu[t]);
    ++compared;
  }
  r.method_reason += "; verify: " + to_string(other) + " on " + std::to_string(compared) + " of " +
                     std::to_string(p.rows()) + " steps, max |dV| " + scientific(worst) +
                     " pu";
}

}  // namespace

std::string to_string(PowerFlowMethod m) {
  switch (m) {
    case PowerFlowMethod::Auto: return "auto";
    case PowerFlowMethod::Sweep: return "sweep";
    case PowerFlowMethod::Newton: return "newton";
  }
  return "unknown";
}

PowerFlowMethod parse_power_flow_method(const std::string& text, const std::string& path) {
  if (text == "auto") return PowerFlowMethod::Auto;
  if (text == "sweep") return PowerFlowMethod::Sweep;
  if (text == "newton") return PowerFlowMethod::Newton;
  throw InputError(path, "must be \"auto\", \"sweep\" or \"newton\", got \"" + text + "\"");
}

PowerFlowResult solve_power_flow_auto(const Network& net, const Eigen::Ref<const VectorXd>& p_inj_kw,
                                      const Eigen::Ref<const VectorXd>& q_inj_kvar,
                                      const PowerFlowOptions& opt) {
  detail::validate_power_flow_options(opt);
  const Choice c = choose(net, opt);
  PowerFlowResult r = run_engine(c.method, net, p_inj_kw, q_inj_kvar, opt);
  r.method_reason = c.reason;
  if (c.fallback && !r.converged()) {
    const std::string sweep_outcome = outcome_text(r.status, r.iterations);
    r = solve_power_flow_newton(net, p_inj_kw, q_inj_kvar, opt);
    r.method_reason = "auto: newton, the sweep did not converge (" + sweep_outcome + ")";
    if (!r.converged())
      r.method_reason += "; newton did not converge either (" +
                         outcome_text(r.status, r.iterations) + ")";
  }
  if (opt.verify) cross_check(net, p_inj_kw, q_inj_kvar, opt, r);
  return r;
}

PowerFlowBatchResult solve_power_flow_batch_auto(const Network& net,
                                                 const Eigen::Ref<const RowMatrixXd>& p_inj_kw,
                                                 const Eigen::Ref<const RowMatrixXd>& q_inj_kvar,
                                                 const PowerFlowOptions& opt) {
  detail::validate_power_flow_options(opt);
  const Choice c = choose(net, opt);
  PowerFlowBatchResult r = run_batch_engine(c.method, net, p_inj_kw, q_inj_kvar, opt);
  r.method_reason = c.reason;
  if (c.fallback && r.n_not_converged > 0) fall_back_to_newton(net, p_inj_kw, q_inj_kvar, opt, r);
  if (opt.verify) cross_check_batch(net, p_inj_kw, q_inj_kvar, opt, c.method, r);
  return r;
}

}  // namespace dercoord
