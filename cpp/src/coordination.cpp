#include "dercoord/coordination.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <utility>

#include "dercoord/chain_reduction.hpp"
#include "dercoord/distflow_model.hpp"
#include "dercoord/ipopt_socp.hpp"
#include "dercoord/lindist3flow_model.hpp"
#include "grid_views.hpp"

namespace dercoord {

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

IpoptSettings ipopt_settings(const CoordinationOptions& opt) {
  IpoptSettings s;
  s.tol = opt.tol;
  s.max_iter = opt.max_iter;
  s.max_cpu_time_s = opt.max_cpu_time_s;
  s.print_level = opt.print_level;
  s.linear_solver = opt.linear_solver;
  s.warm_bound_push = opt.warm_start_bound_push;
  s.mehrotra = opt.mehrotra;
  s.mehrotra_max_iter = opt.mehrotra_max_iter;
  return s;
}

bool is_unmet(const std::vector<UnmetLimit>& unmet, const Violation& v) {
  return std::any_of(unmet.begin(), unmet.end(), [&](const UnmetLimit& u) { return u.is(v); });
}

/// The answer until a solve succeeds: keep the schedules.
CoordinationResult schedules_kept(const Case& c) {
  CoordinationResult r;
  r.setpoints.reserve(c.households.size());
  for (const Household& h : c.households) r.setpoints.push_back(scheduled_setpoint(h));
  r.curtailments.assign(c.households.size(), HouseholdCurtailment{});
  return r;
}

/// The solve of one round, reported in `rep` and counted in `r`.
SocpSolution solve_round(const CoordinationModel& model, const QcqpStepData& d,
                         const IpoptSettings& settings, const PrimalDualPoint* start,
                         KeptSolver* kept, RoundReport& rep, CoordinationResult& r) {
  const auto t = Clock::now();
  SocpSolution sol = solve_socp(model.qcqp(), d, settings, start, kept);
  rep.solve_s = seconds_since(t);
  r.timings.solve_s += rep.solve_s;
  rep.status = sol.status;
  rep.iterations = sol.iterations;
  rep.linear_solver = sol.linear_solver;
  rep.warm_started = sol.warm_started;
  rep.message = sol.message;
  rep.objective_eur_per_h = sol.objective_eur_per_h;
  r.iterations += sol.iterations;
  return sol;
}

/// The AC power flow at the round's set-points and its violations beyond the tolerances.
template <class Grid>
typename Grid::Result recheck(const Grid& grid, const Case& c, const CoordinationOptions& opt,
                              const std::vector<HouseholdSetpoint>& sp, RoundReport& rep,
                              CoordinationResult& r) {
  const auto t = Clock::now();
  typename Grid::Result pf = grid.solve(c.households, sp, c.power_flow);
  ++r.power_flow_solves;
  rep.pf_status = pf.status;
  if (pf.converged()) {
    rep.violations = detail::beyond_recheck_tolerances(grid.violations(pf, c.limits), opt);
    const detail::Extremes e = grid.extremes(pf);
    rep.pf_vm_min_pu = e.vm_min_pu;
    rep.pf_vm_max_pu = e.vm_max_pu;
    rep.pf_loading_max_percent = e.loading_max_percent;
  }
  rep.recheck_s = seconds_since(t);
  r.timings.recheck_s += rep.recheck_s;
  return pf;
}

/// A usable round is the best so far: it becomes the result.
template <class Grid>
void take_round(const CoordinationModel& model, const Case& c, const QcqpStepData& d,
                const SocpSolution& sol, const RelaxationGap& gap, const RoundReport& rep,
                std::vector<HouseholdSetpoint> sp, typename Grid::Result pf,
                CoordinationResult& r) {
  r.status = sol.status;
  r.ipopt_status = sol.ipopt_status;
  r.curtailments = curtailments_from(c.households, sp);
  r.setpoints = std::move(sp);
  r.objective = model.objective(d, sol.point.x);
  r.relaxation_gap_max_pu = gap.max_pu;
  r.gap_branch_id = gap.branch_id;
  r.gap_branch = gap.branch;
  r.unmet_limits = rep.unmet;
  model.state(sol.point.x, r.socp_vm_pu, r.socp_loading_percent);
  r.remaining_violations = rep.violations;
  Grid::of(r) = std::move(pf);
  r.solver_point = sol.point;
}

/// Violations the model did not see: the ones it could not meet itself are reported only.
std::vector<Violation> violations_to_chase(const RoundReport& rep) {
  std::vector<Violation> out;
  for (const Violation& v : rep.violations) {
    if (!is_unmet(rep.unmet, v)) out.push_back(v);
  }
  return out;
}

}  // namespace

std::vector<HouseholdCurtailment> curtailments_from(const std::vector<Household>& households,
                                                    const std::vector<HouseholdSetpoint>& sp) {
  std::vector<HouseholdCurtailment> out(households.size());
  for (std::size_t k = 0; k < households.size(); ++k) {
    const Household& h = households[k];
    // Interior-point solutions sit a hair inside their bounds: report deviations >= 0.
    if (h.ev) out[k].p_ev_dn_kw = std::max(0.0, h.ev->p_sched_kw - sp[k].p_ev_kw);
    if (h.pv) out[k].p_pv_dn_kw = std::max(0.0, h.pv->p_fore_kw - sp[k].p_pv_kw);
    if (h.hp) {
      out[k].p_hp_up_kw = std::max(0.0, sp[k].p_hp_kw - h.hp->p_set_kw);
      out[k].p_hp_dn_kw = std::max(0.0, h.hp->p_set_kw - sp[k].p_hp_kw);
    }
  }
  return out;
}

std::vector<Violation> significant_violations(const Network& net, const PowerFlowResult& pf,
                                              const Limits& limits,
                                              const CoordinationOptions& opt) {
  return detail::beyond_recheck_tolerances(check_limits(net, pf, limits), opt);
}

void power_flow_extremes(const Network& net, const PowerFlowResult& pf, double& vm_min_pu,
                         double& vm_max_pu, double& loading_max_percent) {
  vm_min_pu = std::numeric_limits<double>::infinity();
  vm_max_pu = -std::numeric_limits<double>::infinity();
  const Index slack_pos = net.order()[0];
  for (Index k = 0; k < pf.vm_pu.size(); ++k) {
    if (k == slack_pos) continue;
    vm_min_pu = std::min(vm_min_pu, pf.vm_pu[k]);
    vm_max_pu = std::max(vm_max_pu, pf.vm_pu[k]);
  }
  loading_max_percent = pf.loading_percent.size() > 0 ? pf.loading_percent.maxCoeff() : 0.0;
}

namespace {

/// The rounds of `coordinate_rounds` on either grid (the header of coordination.hpp).
template <class Grid>
CoordinationResult rounds_on_grid(CoordinationModel& model, const Grid& grid, const Case& c,
                                  const CoordinationOptions& opt,
                                  const PrimalDualPoint* warm_start, KeptSolver* kept) {
  const auto t_start = Clock::now();
  CoordinationResult r = schedules_kept(c);
  const IpoptSettings settings = ipopt_settings(opt);
  IpoptSettings recheck_settings = settings;
  recheck_settings.warm_bound_push = opt.recheck_warm_start_bound_push;
  // Round 0 starts from the given point (in this step's layout), each later round where the
  // one before stopped (its bounds moved only a little).
  PrimalDualPoint previous_round;

  for (int round = 0; round <= opt.max_recheck_rounds; ++round) {
    RoundReport rep;
    rep.round = round;
    const auto t = Clock::now();
    const QcqpStepData d = model.step_data();
    r.timings.model_build_s += seconds_since(t);

    if (round == 0 && warm_start != nullptr) {
      std::string problem;
      previous_round = point_in_layout(*warm_start, model.qcqp(), d, problem);
      if (!problem.empty()) r.warm_start_note = "warm start not used: " + problem;
    }
    const PrimalDualPoint* start = previous_round.empty() ? nullptr : &previous_round;
    SocpSolution sol =
        solve_round(model, d, round == 0 ? settings : recheck_settings, start, kept, rep, r);
    if (!solve_usable(sol.status)) {
      // Keep the last usable round (or the schedules); the status says what happened.
      if (round == 0) {
        r.status = sol.status;
        r.ipopt_status = sol.ipopt_status;
      }
      r.rounds.push_back(std::move(rep));
      break;
    }
    const RelaxationGap gap = model.relaxation_gap(sol.point.x);
    rep.relaxation_gap_max_pu = gap.max_pu;
    rep.unmet = model.unmet(sol.point.x);
    std::vector<HouseholdSetpoint> sp = model.setpoints(sol.point.x);
    typename Grid::Result pf = recheck(grid, c, opt, sp, rep, r);
    const bool pf_ok = pf.converged();
    take_round<Grid>(model, c, d, sol, gap, rep, std::move(sp), std::move(pf), r);
    const std::vector<Violation> to_chase = violations_to_chase(rep);
    if (!pf_ok || to_chase.empty()) {
      r.rounds.push_back(std::move(rep));
      break;
    }
    rep.loss_weight_raised =
        model.raise_loss_weights(sol.point.x, sol.point.lambda, rep.inexact_branches);
    if (!rep.loss_weight_raised) model.tighten(to_chase, sol.point.x);
    previous_round = std::move(sol.point);
    r.rounds.push_back(std::move(rep));
  }
  r.timings.total_s = seconds_since(t_start);
  return r;
}

}  // namespace

CoordinationResult coordinate_rounds(CoordinationModel& model, const Network& net, const Case& c,
                                     const CoordinationOptions& opt,
                                     const PrimalDualPoint* warm_start, KeptSolver* kept) {
  return rounds_on_grid(model, detail::BalancedGrid{net}, c, opt, warm_start, kept);
}

CoordinationResult coordinate_rounds_3ph(CoordinationModel& model, const PhaseNetwork& pnet,
                                         const Case& c, const CoordinationOptions& opt,
                                         const PrimalDualPoint* warm_start) {
  return rounds_on_grid(model, detail::UnbalancedGrid{pnet}, c, opt, warm_start, nullptr);
}

CoordinationResult coordinate_3ph(const PhaseNetwork& pnet, const Case& c,
                                  const Lin3Structure* given, const CoordinationOptions& opt,
                                  const PrimalDualPoint* warm_start,
                                  const PowerFlowResult3* at_schedules) {
  const auto t_start = Clock::now();
  const bool fits = given != nullptr && lin3_structure_fits(*given, c.households);
  Lin3Structure rebuilt;
  if (!fits) rebuilt = build_lin3_structure(pnet, c);
  const Lin3Structure& s = fits ? *given : rebuilt;
  const double build_s = seconds_since(t_start);
  // The three-phase model solves with Ipopt's line search: Mehrotra took 171 iterations
  // against 87 on rural2 winter (54 against 38 in round 0, and its re-check rounds' warm
  // starts helped less), 46 against 48 and 73 against 72 on rural3 (docs/coordination.md,
  // "Barrier method").
  CoordinationOptions line_search = opt;
  line_search.mehrotra = false;
  Lin3Model model(pnet, c, s, line_search);
  if (opt.linear_bias_correction && at_schedules != nullptr) model.correct_bias(*at_schedules);
  CoordinationResult r = coordinate_rounds_3ph(model, pnet, c, line_search, warm_start);
  r.timings.model_build_s += build_s;
  r.timings.total_s = seconds_since(t_start);
  r.structure_builds = fits ? 0 : 1;
  r.model_nodes = r.network_nodes = pnet.n_nodes();
  r.model_branches = r.network_branches = pnet.network().n_branches();
  return r;
}

namespace {

/// The rounds on the chain-reduced model when there is one, else on the full one; the sizes of
/// both are reported.
CoordinationResult rounds_on(const Network& net, const Case& c, const SocpStructure& s,
                             const ChainReduction* red, const CoordinationOptions& opt,
                             const PrimalDualPoint* warm_start, KeptSolver* kept) {
  CoordinationResult r;
  if (red != nullptr) {
    ReducedDistFlowModel model(net, c, *red, opt);
    r = coordinate_rounds(model, net, c, opt, warm_start, kept);
    r.model_nodes = red->net.n_nodes();
    r.model_branches = red->net.n_branches();
  } else {
    DistFlowModel model(net, c, s, opt);
    r = coordinate_rounds(model, net, c, opt, warm_start, kept);
    r.model_nodes = net.n_nodes();
    r.model_branches = net.n_branches();
  }
  r.network_nodes = net.n_nodes();
  r.network_branches = net.n_branches();
  return r;
}

}  // namespace

CoordinationResult coordinate(const Network& net, const Case& c, const CoordinationOptions& opt,
                              const PrimalDualPoint* warm_start) {
  net.require_radial("the coordination model (its branch-flow SOCP is exact only on radial networks)");
  const auto t0 = Clock::now();
  if (opt.reduce_chains) {
    // Only the reduced model's structure is needed (the full one is built when nothing merges).
    const std::shared_ptr<const ChainReduction> red =
        reduce_chains(net, c.households, opt.cone_form);
    if (red) {
      const double build_s = seconds_since(t0);
      CoordinationResult r = rounds_on(net, c, red->structure, red.get(), opt, warm_start, nullptr);
      r.timings.model_build_s += build_s;
      r.timings.total_s = seconds_since(t0);
      r.structure_builds = 1;
      return r;
    }
  }
  const SocpStructure structure = build_socp_structure(net, c.households, opt.cone_form);
  const double build_s = seconds_since(t0);
  CoordinationResult r = coordinate(net, c, structure, opt, warm_start);
  r.timings.model_build_s += build_s;
  r.timings.total_s += build_s;
  r.structure_builds = 1;
  return r;
}

CoordinationResult coordinate(const Network& net, const Case& c, const SocpStructure& given,
                              const CoordinationOptions& opt, const PrimalDualPoint* warm_start,
                              KeptSolver* kept) {
  net.require_radial("the coordination model (its branch-flow SOCP is exact only on radial networks)");
  const auto t_start = Clock::now();
  // Which devices have variables depends on the step (no headroom, no variable): a structure
  // from another step is used only if it fits.
  // So does the cone form the options ask for.
  const bool fits = socp_structure_fits(given, c.households) && given.cone_form == opt.cone_form;
  SocpStructure rebuilt;
  if (!fits) rebuilt = build_socp_structure(net, c.households, opt.cone_form);
  const SocpStructure& s = fits ? given : rebuilt;
  std::shared_ptr<const ChainReduction> red;
  if (opt.reduce_chains) {
    if (s.chain_reduction) {
      // Built once per structure: later steps of a session reuse it.
      ChainReductionCache& cache = *s.chain_reduction;
      std::call_once(cache.once, [&] { cache.value = reduce_chains(net, c.households, s.cone_form); });
      red = cache.value;
    } else {
      red = reduce_chains(net, c.households, s.cone_form);
    }
  }
  const double rebuild_s = seconds_since(t_start);
  CoordinationResult r = rounds_on(net, c, s, red.get(), opt, warm_start, kept);
  r.timings.model_build_s += rebuild_s;
  r.timings.total_s = seconds_since(t_start);
  r.structure_builds = fits ? 0 : 1;
  return r;
}

}  // namespace dercoord
