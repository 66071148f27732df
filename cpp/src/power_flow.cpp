#include "dercoord/power_flow.hpp"

#include <cmath>
#include <limits>

#include "dercoord/errors.hpp"
#include "power_flow_checks.hpp"

namespace dercoord {
namespace {

constexpr double kRadToDeg = 57.29577951308232;

/// Scratch space of one sweep; sized once per call (or once per batch).
struct SweepWork {
  std::vector<Complex> s_pu;        // injection per internal node
  std::vector<char> loaded;         // per internal node: non-zero injection (slack excluded)
  std::vector<Complex> v_pu;        // voltage per internal node
  std::vector<Complex> draw_pu;     // current each internal node draws from its parent branch
  std::vector<Complex> children_pu; // backward-sweep accumulator: sum of the children's currents
  std::vector<Complex> i_from_pu;   // branch current leaving the from node
  std::vector<double> flat_angle_rad;  // slack angle minus the shifts on the path (unwrapped)
  std::vector<Complex> flat_unrotate;  // exp(-j flat_angle): brings V back near the real axis

  explicit SweepWork(const Network& net)
      : s_pu(net.n_nodes()), loaded(net.n_nodes(), 0), v_pu(net.n_nodes()), draw_pu(net.n_nodes()),
        children_pu(net.n_nodes()),
        i_from_pu(net.n_branches()), flat_angle_rad(net.n_nodes()),
        flat_unrotate(net.n_nodes()) {}
};

void flat_start(const Network& net, SweepWork& w) {
  const Slack& slack = net.data().slack;
  w.v_pu[0] = std::polar(slack.vm_pu, slack.va_deg / kRadToDeg);
  w.flat_angle_rad[0] = slack.va_deg / kRadToDeg;
  for (const BranchPu& br : net.branches()) {
    w.v_pu[br.to] = w.v_pu[br.from] / br.ratio;
    w.flat_angle_rad[br.to] = w.flat_angle_rad[br.from] - std::arg(br.ratio);
  }
  for (std::size_t k = 0; k < w.flat_angle_rad.size(); ++k)
    w.flat_unrotate[k] = std::polar(1.0, -w.flat_angle_rad[k]);
}

template <typename Vec>
void load_injections(const Network& net, const Vec& p_kw, const Vec& q_kvar, SweepWork& w) {
  const auto& order = net.order();
  for (Index k = 0; k < net.n_nodes(); ++k) {
    w.s_pu[k] = Complex(p_kw[order[k]], q_kvar[order[k]]) * (1e-3 / kBaseMva);
    w.loaded[k] = k > 0 && w.s_pu[k] != Complex(0.0, 0.0);
  }
}

/// One backward sweep: branch currents from the leaves to the slack at the current voltages.
void backward_sweep(const Network& net, SweepWork& w) {
  const Index n = net.n_nodes();
  const SweepArrays& a = net.sweep_arrays();
  // children_pu[k] collects the children's currents before k is reached (children come later
  // in the breadth-first order) and is emptied as k consumes it, so no pass has to clear it;
  // k's own constant-power draw, conj(s / v) = conj(s) v / |v|^2, is added only for loaded
  // nodes (most feeder nodes carry none).
  for (Index k = n - 1; k >= 1; --k) {
    const Index b = k - 1, from = a.from[b];
    Complex draw = w.children_pu[k];
    w.children_pu[k] = Complex(0.0, 0.0);
    if (w.loaded[k]) draw -= std::conj(w.s_pu[k]) * w.v_pu[k] / std::norm(w.v_pu[k]);
    w.draw_pu[k] = draw;
    if (a.plain[b]) {
      w.i_from_pu[b] = draw;
      w.children_pu[from] += draw;
      continue;
    }
    const Complex i_series = w.draw_pu[k] + a.y_to_pu[b] * w.v_pu[k];
    Complex i_from;
    if (a.unit_ratio[b]) {
      i_from = i_series + a.y_from_pu[b] * w.v_pu[from];
    } else {
      const Complex v_internal = w.v_pu[from] * a.inv_ratio[b];
      i_from = (i_series + a.y_from_pu[b] * v_internal) * a.inv_conj_ratio[b];
    }
    w.i_from_pu[b] = i_from;
    w.children_pu[from] += i_from;
  }
  w.children_pu[0] = Complex(0.0, 0.0);  // the slack's total is not needed
}

/// One forward sweep; returns the largest voltage change (pu).
double forward_sweep(const Network& net, SweepWork& w) {
  double max_change_sq = 0.0;
  const SweepArrays& a = net.sweep_arrays();
  const Index n = net.n_nodes();
  for (Index k = 1; k < n; ++k) {
    const Index b = k - 1;
    const Complex v_new =
        a.plain[b] ? w.v_pu[a.from[b]] - a.z_pu[b] * w.draw_pu[k]
                   : (a.unit_ratio[b] ? w.v_pu[a.from[b]] : w.v_pu[a.from[b]] * a.inv_ratio[b]) -
                         a.z_pu[b] * (w.draw_pu[k] + a.y_to_pu[b] * w.v_pu[k]);
    max_change_sq = std::max(max_change_sq, std::norm(v_new - w.v_pu[k]));
    w.v_pu[k] = v_new;
  }
  return std::sqrt(max_change_sq);
}

/// Angle of internal node k (deg), relative to its flat-start angle so that transformer shifts
/// stay unwrapped (-150 deg, not +210).
double angle_deg(const SweepWork& w, Index k) {
  return (w.flat_angle_rad[k] + std::arg(w.v_pu[k] * w.flat_unrotate[k])) * kRadToDeg;
}

/// |z| without hypot's overflow care: our values are O(1) pu.
double magnitude(const Complex& z) { return std::sqrt(std::norm(z)); }

bool voltages_plausible(const SweepWork& w) {
  for (const Complex& v : w.v_pu) {
    const double m2 = std::norm(v);
    if (!(m2 < 100.0 && m2 > 1e-6)) return false;  // also false for NaN
  }
  return true;
}

struct SweepOutcome {
  PowerFlowStatus status = PowerFlowStatus::Diverged;
  int iterations = 0;
  double last_change_pu = 0.0;
};

/// Iterate sweeps from the voltages in `w` until converged; leaves the branch currents of the
/// final voltages in `w` (one last backward sweep) so the results are consistent.
SweepOutcome sweep(const Network& net, SweepWork& w, const PowerFlowOptions& opt) {
  SweepOutcome out;
  for (out.iterations = 1; out.iterations <= opt.max_iter; ++out.iterations) {
    backward_sweep(net, w);
    out.last_change_pu = forward_sweep(net, w);
    if (!voltages_plausible(w)) {
      out.status = PowerFlowStatus::Diverged;
      return out;
    }
    if (out.last_change_pu < opt.tol_pu) {
      out.status = PowerFlowStatus::Converged;
      backward_sweep(net, w);
      return out;
    }
  }
  out.iterations = opt.max_iter;
  out.status = PowerFlowStatus::IterationLimit;
  return out;
}

/// One branch's ends from the sweep's currents: i_from_pu leaves the from node into the branch,
/// draw_pu[to] leaves the branch into the far node.
detail::BranchEnds branch_state(const BranchPu& br, Index b, const SweepWork& w) {
  return detail::branch_ends(br, w.v_pu[br.from], w.v_pu[br.to], w.i_from_pu[b], -w.draw_pu[br.to]);
}

}  // namespace

std::string to_string(PowerFlowStatus s) {
  switch (s) {
    case PowerFlowStatus::Converged: return "converged";
    case PowerFlowStatus::IterationLimit: return "iteration_limit";
    case PowerFlowStatus::Diverged: return "diverged";
  }
  return "unknown";
}

PowerFlowResult solve_power_flow(const Network& net, const Eigen::Ref<const VectorXd>& p_inj_kw,
                                 const Eigen::Ref<const VectorXd>& q_inj_kvar,
                                 const PowerFlowOptions& opt) {
  net.require_radial("the backward-forward sweep (power-flow method \"sweep\")");
  detail::validate_power_flow_options(opt);
  detail::require_finite_injections(net, p_inj_kw, q_inj_kvar);
  SweepWork w(net);
  load_injections(net, p_inj_kw, q_inj_kvar, w);
  flat_start(net, w);
  const SweepOutcome outcome = sweep(net, w, opt);

  PowerFlowResult r;
  r.status = outcome.status;
  r.iterations = outcome.iterations;
  r.max_mismatch_pu = outcome.last_change_pu;
  const Index n = net.n_nodes(), nb = net.n_branches();
  r.vm_pu.resize(n);
  r.va_deg.resize(n);
  for (Index k = 0; k < n; ++k) {
    const Index pos = net.order()[k];
    r.vm_pu[pos] = magnitude(w.v_pu[k]);
    r.va_deg[pos] = angle_deg(w, k);
  }
  detail::size_branch_arrays(r, nb);
  Complex losses(0.0, 0.0), slack(0.0, 0.0);
  const auto& element_of = net.branch_of_element();
  for (Index e = 0; e < nb; ++e) {
    const Index b = element_of[e];
    const BranchPu& br = net.branches()[b];
    const detail::BranchEnds st = branch_state(br, b, w);
    detail::store_branch(r, e, st);
    losses += st.s_from_pu + st.s_to_pu;
    if (br.from == 0) slack += w.v_pu[0] * std::conj(w.i_from_pu[b]);
  }
  r.losses_kw = losses.real() * 1000.0 * kBaseMva;
  r.losses_kvar = losses.imag() * 1000.0 * kBaseMva;
  // The slack's own injection is part of what the slack supplies.
  slack -= w.s_pu[0];
  r.p_slack_kw = slack.real() * 1000.0 * kBaseMva;
  r.q_slack_kvar = slack.imag() * 1000.0 * kBaseMva;
  detail::demote_if_not_finite(r);
  return r;
}

namespace {

void write_step(const Network& net, const SweepWork& w, PowerFlowBatchResult& r, Eigen::Index t) {
  const auto& order = net.order();
  for (Index k = 0; k < net.n_nodes(); ++k) {
    r.vm_pu(t, order[k]) = magnitude(w.v_pu[k]);
    r.va_deg(t, order[k]) = angle_deg(w, k);
  }
  const auto& element_of = net.branch_of_element();
  Complex slack(0.0, 0.0);
  for (Index e = 0; e < net.n_branches(); ++e) {
    const Index b = element_of[e];
    const BranchPu& br = net.branches()[b];
    detail::store_branch(r, t, e, branch_state(br, b, w));
    if (br.from == 0) slack += w.v_pu[0] * std::conj(w.i_from_pu[b]);
  }
  // Power balance: what the slack sends out plus every injection is lost in the branches.
  double injected = 0.0;
  for (const Complex& s_pu : w.s_pu) injected += s_pu.real();
  r.losses_kw[t] = (slack.real() + injected) * 1000.0 * kBaseMva;
  r.p_slack_kw[t] = (slack.real() - w.s_pu[0].real()) * 1000.0 * kBaseMva;
}

}  // namespace

PowerFlowBatchResult solve_power_flow_batch(const Network& net,
                                            const Eigen::Ref<const RowMatrixXd>& p_inj_kw,
                                            const Eigen::Ref<const RowMatrixXd>& q_inj_kvar,
                                            const PowerFlowOptions& opt) {
  net.require_radial("the backward-forward sweep (power-flow method \"sweep\")");
  detail::validate_power_flow_options(opt);
  detail::require_batch_shapes(net, p_inj_kw, q_inj_kvar);
  const Eigen::Index steps = p_inj_kw.rows();

  PowerFlowBatchResult r = detail::sized_batch_result(net, steps);
  SweepWork w(net);
  flat_start(net, w);
  for (Eigen::Index t = 0; t < steps; ++t) {
    load_injections(net, p_inj_kw.row(t), q_inj_kvar.row(t), w);
    SweepOutcome outcome = sweep(net, w, opt);
    if (outcome.status != PowerFlowStatus::Converged) {
      flat_start(net, w);  // a bad warm start must not poison the next steps
      outcome = sweep(net, w, opt);
    }
    r.status[t] = outcome.status;
    r.iterations[t] = outcome.iterations;
    if (outcome.status == PowerFlowStatus::Converged) {
      write_step(net, w, r, t);
      detail::demote_row_if_not_finite(t, r);
      if (r.status[t] != PowerFlowStatus::Converged) flat_start(net, w);
    } else {
      detail::mark_step_not_converged(t, r);
      flat_start(net, w);
    }
  }
  return r;
}

}  // namespace dercoord
