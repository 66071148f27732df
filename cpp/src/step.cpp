#include "dercoord/step.hpp"

#include <chrono>

#include "grid_views.hpp"
#include "step_path.hpp"

namespace dercoord {

namespace {
using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}
}  // namespace

GridState grid_state(const Network& net, const PowerFlowResult& pf, const Limits& limits) {
  return detail::grid_state_on(detail::BalancedGrid{net}, pf, limits, nullptr);
}

GridState grid_state(const Network& net, const PowerFlowResult& pf, const Limits& limits,
                     const CoordinationOptions& opt) {
  return detail::grid_state_on(detail::BalancedGrid{net}, pf, limits, &opt);
}

GridState grid_state(const PhaseNetwork& pnet, const PowerFlowResult3& pf, const Limits& limits,
                     const CoordinationOptions& opt) {
  return detail::grid_state_on(detail::UnbalancedGrid{pnet}, pf, limits, &opt);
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
        if (m.is(v)) u.cause = UnmetCause::SoftLimitSlack;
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

namespace {

/// The step of step.hpp on either grid; `coordinate(warm_start, builds, before)` runs the
/// coordination (warm start may be null; the power flow at the schedules) and adds to
/// `builds` what it built.
template <class Grid, class Coordinate>
StepResult step_on_grid(const Grid& grid, const Case& c, const StepOptions& opt,
                        const Coordinate& coordinate) {
  const Network& net = grid.network();
  const auto t_start = Clock::now();
  StepResult r;
  const bool warm_given = !opt.warm_start.empty();
  if (warm_given) r.warm_start = "not needed";
  r.setpoints.reserve(c.households.size());
  for (const Household& h : c.households) r.setpoints.push_back(scheduled_setpoint(h));
  r.curtailments.assign(c.households.size(), HouseholdCurtailment{});

  typename Grid::Result& before = Grid::before(r);
  before = grid.solve(c.households, r.setpoints, c.power_flow);
  r.power_flow_solves = 1;
  r.timings.power_flow_before_s = seconds_since(t_start);
  r.before = grid_state_on(grid, before, c.limits, nullptr);

  // A power flow that does not converge is a grid in trouble, not a grid without violations.
  const bool needs_control = !before.converged() || !r.before.violations.empty();
  if (!needs_control || !opt.control) {
    r.after = r.before;
    Grid::after(r) = before;
    classify_after_state(net, r);
    r.timings.total_s = seconds_since(t_start);
    return r;
  }
  r.coordinated = true;
  r.coordination = coordinate(warm_given ? &opt.warm_start : nullptr, r.structure_builds, before);
  r.structure_builds += r.coordination.structure_builds;
  r.power_flow_solves += r.coordination.power_flow_solves;
  if (warm_given) r.warm_start = warm_start_outcome(r.coordination);
  r.setpoints = r.coordination.setpoints;
  r.curtailments = r.coordination.curtailments;
  // Nothing usable came back: the schedules stand, and so does their grid state.
  const bool usable = !r.coordination.rounds.empty() && solve_usable(r.coordination.status);
  Grid::after(r) = usable ? Grid::of(r.coordination) : before;
  r.after = grid_state_on(grid, Grid::after(r), c.limits, &opt.coordination);
  r.timings.model_build_s = r.coordination.timings.model_build_s;
  r.timings.solve_s = r.coordination.timings.solve_s;
  r.timings.recheck_s = r.coordination.timings.recheck_s;
  classify_after_state(net, r);
  r.timings.total_s = seconds_since(t_start);
  return r;
}

}  // namespace

StepResult run_step_on(const Network& net, const Case& c, const StepOptions& opt,
                       const StructureSource* structure, KeptSolver* kept) {
  if (c.phase_model == PhaseModel::Unbalanced) return run_step_3ph_on(PhaseNetwork(net), c, opt, nullptr);
  const auto coordinate_step = [&](const PrimalDualPoint* warm, int& builds,
                                   const PowerFlowResult&) {
    if (structure == nullptr) return coordinate(net, c, opt.coordination, warm);
    const auto t_build = Clock::now();
    const SocpStructure& s = (*structure)(builds);
    const double build_s = seconds_since(t_build);
    CoordinationResult cr = coordinate(net, c, s, opt.coordination, warm, kept);
    cr.timings.model_build_s += build_s;
    cr.timings.total_s += build_s;
    return cr;
  };
  return step_on_grid(BalancedGrid{net}, c, opt, coordinate_step);
}

StepResult run_step_3ph_on(const PhaseNetwork& pnet, const Case& c, const StepOptions& opt,
                           const Lin3StructureSource* structure) {
  const auto coordinate_step = [&](const PrimalDualPoint* warm, int& builds,
                                   const PowerFlowResult3& before) {
    const PowerFlowResult3* at_schedules = &before;
    if (structure == nullptr)
      return coordinate_3ph(pnet, c, nullptr, opt.coordination, warm, at_schedules);
    const auto t_build = Clock::now();
    const Lin3Structure& s = (*structure)(builds);
    const double build_s = seconds_since(t_build);
    CoordinationResult cr = coordinate_3ph(pnet, c, &s, opt.coordination, warm, at_schedules);
    cr.timings.model_build_s += build_s;
    cr.timings.total_s += build_s;
    return cr;
  };
  return step_on_grid(UnbalancedGrid{pnet}, c, opt, coordinate_step);
}

}  // namespace detail

StepResult run_step(const Network& net, const Case& c, const StepOptions& opt) {
  return detail::run_step_on(net, c, opt, nullptr);
}

StepResult run_step(const PhaseNetwork& pnet, const Case& c, const StepOptions& opt) {
  return detail::run_step_3ph_on(pnet, c, opt, nullptr);
}

}  // namespace dercoord
