#include "dercoord/step.hpp"

#include <chrono>

#include "step_path.hpp"

namespace dercoord {

namespace {
using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}
}  // namespace

GridState grid_state(const Network& net, const PowerFlowResult& pf, const Limits& limits) {
  GridState g;
  g.status = pf.status;
  if (!pf.converged()) return g;
  power_flow_extremes(net, pf, g.vm_min_pu, g.vm_max_pu, g.loading_max_percent);
  g.losses_kw = pf.losses_kw;
  g.violations = check_limits(net, pf, limits);
  return g;
}

GridState grid_state(const Network& net, const PowerFlowResult& pf, const Limits& limits,
                     const CoordinationOptions& opt) {
  GridState g = grid_state(net, pf, limits);
  if (pf.converged()) g.violations = significant_violations(net, pf, limits, opt);
  return g;
}

namespace {

/// StepResult::warm_start for a coordinated step.
std::string warm_start_outcome(const CoordinationResult& cr) {
  if (!cr.rounds.empty() && cr.rounds.front().warm_started) return "used";
  if (!cr.warm_start_note.empty()) return cr.warm_start_note;
  const std::string why = cr.rounds.empty() ? std::string("no solve ran") : cr.rounds.front().message;
  return "not used: " + why;
}

/// StepResult::feasible and after_unmet from the after-state and where it came from.
void classify_after_state(const Network& net, StepResult& r) {
  r.after_unmet.clear();
  if (r.after.status != PowerFlowStatus::Converged) {
    AfterUnmet u;
    u.cause = UnmetCause::PowerFlowNotConverged;
    r.after_unmet.push_back(u);
  }
  const CoordinationResult& cr = r.coordination;
  const bool usable = r.coordinated && !cr.rounds.empty() && solve_usable(cr.status);
  for (const Violation& v : r.after.violations) {
    AfterUnmet u;
    u.has_violation = true;
    u.violation = v;
    u.element = v.kind != ViolationKind::Overloading ? "node"
                : v.element < net.n_lines()          ? "line"
                                                     : "transformer";
    if (!r.coordinated) {
      u.cause = UnmetCause::NotControlled;
    } else if (!usable) {
      u.cause = UnmetCause::SolverFailure;
    } else {
      u.cause = UnmetCause::RoundsExhausted;
      for (const UnmetLimit& m : cr.unmet_limits)
        if (m.kind == v.kind && m.element == v.element) u.cause = UnmetCause::SoftLimitSlack;
    }
    r.after_unmet.push_back(std::move(u));
  }
  r.feasible = r.after_unmet.empty();
}

}  // namespace

std::string to_string(UnmetCause c) {
  switch (c) {
    case UnmetCause::SoftLimitSlack: return "soft_limit_slack";
    case UnmetCause::RoundsExhausted: return "rounds_exhausted";
    case UnmetCause::SolverFailure: return "solver_failure";
    case UnmetCause::PowerFlowNotConverged: return "power_flow_not_converged";
    case UnmetCause::NotControlled: return "not_controlled";
  }
  return "unknown";
}

namespace detail {

StepResult run_step_on(const Network& net, const Case& c, const StepOptions& opt,
                       const StructureSource* structure) {
  require_balanced_phase_model(c, "the real-time step");
  const auto t_start = Clock::now();
  StepResult r;
  const bool warm_given = !opt.warm_start.empty();
  if (warm_given) r.warm_start = "not needed";
  r.setpoints.reserve(c.households.size());
  for (const Household& h : c.households) r.setpoints.push_back(scheduled_setpoint(h));
  r.curtailments.assign(c.households.size(), HouseholdCurtailment{});

  VectorXd p_kw, q_kvar;
  node_injections(net, c.households, r.setpoints, p_kw, q_kvar);
  r.power_flow_before = solve_power_flow_auto(net, p_kw, q_kvar, c.power_flow);
  r.power_flow_solves = 1;
  r.timings.power_flow_before_s = seconds_since(t_start);
  r.before = grid_state(net, r.power_flow_before, c.limits);

  // A power flow that does not converge is a grid in trouble, not a grid without violations.
  const bool needs_control = !r.power_flow_before.converged() || !r.before.violations.empty();
  if (!needs_control || !opt.control) {
    r.after = r.before;
    r.power_flow_after = r.power_flow_before;
    classify_after_state(net, r);
    r.timings.total_s = seconds_since(t_start);
    return r;
  }
  r.coordinated = true;
  const PrimalDualPoint* warm = warm_given ? &opt.warm_start : nullptr;
  if (structure != nullptr) {
    const auto t_build = Clock::now();
    const SocpStructure& s = (*structure)(r.structure_builds);
    const double build_s = seconds_since(t_build);
    r.coordination = coordinate(net, c, s, opt.coordination, warm);
    r.coordination.timings.model_build_s += build_s;
    r.coordination.timings.total_s += build_s;
  } else {
    r.coordination = coordinate(net, c, opt.coordination, warm);
  }
  r.structure_builds += r.coordination.structure_builds;
  r.power_flow_solves += r.coordination.power_flow_solves;
  if (warm_given) r.warm_start = warm_start_outcome(r.coordination);
  r.setpoints = r.coordination.setpoints;
  r.curtailments = r.coordination.curtailments;
  if (r.coordination.rounds.empty() || !solve_usable(r.coordination.status)) {
    // Nothing usable came back: the schedules stand, and so does their grid state.
    r.power_flow_after = r.power_flow_before;
  } else {
    r.power_flow_after = r.coordination.power_flow;
  }
  r.after = grid_state(net, r.power_flow_after, c.limits, opt.coordination);
  r.timings.model_build_s = r.coordination.timings.model_build_s;
  r.timings.solve_s = r.coordination.timings.solve_s;
  r.timings.recheck_s = r.coordination.timings.recheck_s;
  classify_after_state(net, r);
  r.timings.total_s = seconds_since(t_start);
  return r;
}

}  // namespace detail

StepResult run_step(const Network& net, const Case& c, const StepOptions& opt) {
  return detail::run_step_on(net, c, opt, nullptr);
}

}  // namespace dercoord
