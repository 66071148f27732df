#include "dercoord/coordination.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include "dercoord/cost_terms.hpp"
#include "dercoord/ipopt_socp.hpp"

namespace dercoord {

namespace {

constexpr double kW_per_pu = 1000.0;  // system base 1 MVA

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
  return s;
}

Id branch_element_id(const Network& net, const BranchPu& br) {
  return br.kind == BranchKind::Line ? net.data().lines[br.source].id
                                     : net.data().transformers[br.source].id;
}

Index branch_element_position(const Network& net, const BranchPu& br) {
  return br.kind == BranchKind::Line ? br.source : net.n_lines() + br.source;
}

double value_or_zero(const std::vector<double>& x, Index k) { return k >= 0 ? x[k] : 0.0; }

/// Set-points (kW, kvar) of every household from a solution vector.
std::vector<HouseholdSetpoint> setpoints_from(const SocpStructure& s,
                                              const std::vector<Household>& households,
                                              const std::vector<double>& x) {
  std::vector<HouseholdSetpoint> out(s.households.size());
  for (std::size_t k = 0; k < s.households.size(); ++k) {
    const HouseholdVariables& hv = s.households[k];
    HouseholdSetpoint& sp = out[k];
    sp.p_ev_kw = kW_per_pu * value_or_zero(x, hv.p_ev);
    sp.q_ev_kvar = kW_per_pu * value_or_zero(x, hv.q_ev);
    sp.p_pv_kw = kW_per_pu * value_or_zero(x, hv.p_pv);
    sp.q_pv_kvar = kW_per_pu * value_or_zero(x, hv.q_pv);
    if (households[k].hp) {  // p_hp = p_set + up - dn, inside [0, p_max] by the bounds
      sp.p_hp_kw = std::max(0.0, households[k].hp->p_set_kw +
                                     kW_per_pu * (x[hv.p_hp_up] - x[hv.p_hp_dn]));
    }
    sp.q_hp_kvar = sp.p_hp_kw * hv.tan_hp;
  }
  return out;
}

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

ObjectiveParts objective_parts(const SocpStructure& s, const SocpStepData& d, const Network& net,
                               const Case& c, const std::vector<HouseholdCosts>& costs,
                               const std::vector<double>& x) {
  ObjectiveParts o;
  for (Index b = 0; b < net.n_branches(); ++b) {
    o.loss_eur_per_h += c.costs.c_loss * s.r_pu[b] * x[s.var_l[b]];
  }
  for (std::size_t k = 0; k < c.households.size(); ++k) {
    const Household& h = c.households[k];
    const HouseholdVariables& hv = s.households[k];
    if (hv.p_ev >= 0) o.ev_eur_per_h += costs[k].ev_eur_per_mwh * (h.ev->p_sched_kw / kW_per_pu - x[hv.p_ev]);
    if (hv.p_pv >= 0) o.pv_eur_per_h += costs[k].pv_eur_per_mwh * (h.pv->p_fore_kw / kW_per_pu - x[hv.p_pv]);
    if (h.hp) {
      o.hp_up_eur_per_h += costs[k].hp_up_eur_per_mwh * x[hv.p_hp_up];
      o.hp_dn_eur_per_h += costs[k].hp_dn_eur_per_mwh * x[hv.p_hp_dn];
    }
  }
  for (const auto* slacks : {&s.var_s_lo, &s.var_s_hi, &s.var_s_l}) {
    for (Index k : *slacks) {
      if (k >= 0) o.slack_penalty_eur_per_h += d.objective_coef[k] * x[k];
    }
  }
  // The paper's objective (c_loss on every branch), whatever loss weights the round used.
  o.total_eur_per_h = o.loss_eur_per_h + o.ev_eur_per_h + o.pv_eur_per_h + o.hp_up_eur_per_h +
                      o.hp_dn_eur_per_h + o.slack_penalty_eur_per_h;
  return o;
}

/// a l v_from - P^2 - Q^2 of every branch (pu): zero where the relaxation is exact.
std::vector<double> relaxation_gaps(const SocpStructure& s, const Network& net,
                                    const std::vector<double>& x) {
  std::vector<double> gaps(net.n_branches());
  for (Index b = 0; b < net.n_branches(); ++b) {
    const double P = x[s.var_P[b]], Q = x[s.var_Q[b]];
    const double lv = s.v_from_factor[b] * x[s.var_l[b]] * x[s.var_v[net.branches()[b].from]];
    gaps[b] = lv - P * P - Q * Q;
  }
  return gaps;
}

/// Largest gap (pu) and its branch.
void relaxation_gap(const std::vector<double>& gaps, double& gap_max, Index& branch) {
  gap_max = 0.0;
  branch = -1;
  for (Index b = 0; b < static_cast<Index>(gaps.size()); ++b) {
    if (branch < 0 || gaps[b] > gap_max) {
      gap_max = gaps[b];
      branch = b;
    }
  }
}

/// If some branch is inexact and the loss weights are still the paper's, raise them on every
/// branch (raising them only where the gap shows moves the fictitious losses to the other
/// branches, typically the transformer, whose large x/r makes them most effective there).
/// Returns whether it raised them.
/// A branch counts as inexact when its (row-scaled) gap exceeds tol_relative AND the cone row
/// is inactive by the primal-dual indicator: its slack (the scaled gap) is larger than its
/// multiplier. An interior point stops with slack x multiplier ~ mu > 0 on every cone, so
/// an exact (active) cone is left with a small gap ~ mu / lambda; only a cone whose multiplier
/// goes to zero has a real gap. (Measured at tol 1e-8 on the SimBench snapshots: exact cones
/// leave scaled gaps 1e-5..1e-4 with multipliers 1e-3..1e-1; at tol 1e-11 the same gaps are
/// below 1e-6.)
bool raise_loss_weights_if_inexact(const SocpStructure& s, const std::vector<double>& gaps,
                                   const std::vector<double>& lambda, double tol_relative,
                                   double raised_cost, std::vector<double>& loss_cost,
                                   int& n_inexact) {
  n_inexact = 0;
  for (std::size_t b = 0; b < gaps.size(); ++b) {
    const double scaled_gap = gaps[b] / s.l_rating_sq_pu[b];
    const double multiplier = std::abs(lambda[s.row_cone[b]]);
    if (scaled_gap > tol_relative && scaled_gap > multiplier) ++n_inexact;
  }
  const bool already = std::all_of(loss_cost.begin(), loss_cost.end(),
                                   [&](double c) { return c >= raised_cost; });
  if (n_inexact == 0 || already) return false;
  for (double& c : loss_cost) c = std::max(c, raised_cost);
  return true;
}

void socp_state(const SocpStructure& s, const Network& net, const std::vector<double>& x,
                VectorXd& vm_pu, VectorXd& loading_percent) {
  vm_pu.resize(net.n_nodes());
  for (Index i = 0; i < net.n_nodes(); ++i) {
    vm_pu[net.order()[i]] = std::sqrt(std::max(0.0, x[s.var_v[i]]));
  }
  loading_percent.resize(net.n_branches());
  for (Index b = 0; b < net.n_branches(); ++b) {
    loading_percent[branch_element_position(net, net.branches()[b])] =
        100.0 * std::sqrt(std::max(0.0, socp_loading_fraction_sq(s, b, x.data())));
  }
}

/// Soft limits whose slack is active in the solution, with the SOCP's value and the enforced
/// limit.
std::vector<UnmetLimit> unmet_limits(const SocpStructure& s, const Network& net,
                                     const EffectiveLimits& lim, const std::vector<double>& x,
                                     double slack_tol) {
  std::vector<UnmetLimit> out;
  for (Index i = 1; i < net.n_nodes(); ++i) {
    const Index pos = net.order()[i];
    const double vm = std::sqrt(std::max(0.0, x[s.var_v[i]]));
    if (x[s.var_s_lo[i]] > slack_tol) {
      out.push_back({ViolationKind::UnderVoltage, pos, net.data().nodes[pos].id, vm, lim.vm_min_pu[i]});
    }
    if (x[s.var_s_hi[i]] > slack_tol) {
      out.push_back({ViolationKind::OverVoltage, pos, net.data().nodes[pos].id, vm, lim.vm_max_pu[i]});
    }
  }
  for (Index b = 0; b < net.n_branches(); ++b) {
    if (x[s.var_s_l[b]] <= slack_tol) continue;
    const BranchPu& br = net.branches()[b];
    const double loading = 100.0 * std::sqrt(std::max(0.0, socp_loading_fraction_sq(s, b, x.data())));
    out.push_back({ViolationKind::Overloading, branch_element_position(net, br),
                   branch_element_id(net, br), loading, lim.loading_max_percent[b]});
  }
  return out;
}

bool is_unmet(const std::vector<UnmetLimit>& unmet, const Violation& v) {
  return std::any_of(unmet.begin(), unmet.end(), [&](const UnmetLimit& u) {
    return u.kind == v.kind && u.element == v.element;
  });
}

/// Tighten the bound of one violated element by the error the power flow observed.
void tighten(const Network& net, const Violation& v, const CoordinationOptions& opt,
             EffectiveLimits& lim) {
  switch (v.kind) {
    case ViolationKind::UnderVoltage: {
      const Index i = net.internal_of_node()[v.element];
      lim.vm_min_pu[i] += (v.limit - v.value) + opt.tighten_margin_vm_pu;
      break;
    }
    case ViolationKind::OverVoltage: {
      const Index i = net.internal_of_node()[v.element];
      lim.vm_max_pu[i] -= (v.value - v.limit) + opt.tighten_margin_vm_pu;
      break;
    }
    case ViolationKind::Overloading: {
      const Index b = net.branch_of_element()[v.element];
      lim.loading_max_percent[b] =
          lim.loading_max_percent[b] * v.limit / v.value - opt.tighten_margin_loading_percent;
      break;
    }
  }
}

PowerFlowResult power_flow_at(const Network& net, const Case& c,
                              const std::vector<HouseholdSetpoint>& sp) {
  VectorXd p_kw, q_kvar;
  node_injections(net, c.households, sp, p_kw, q_kvar);
  return solve_power_flow_auto(net, p_kw, q_kvar, c.power_flow);
}

}  // namespace

std::vector<Violation> significant_violations(const Network& net, const PowerFlowResult& pf,
                                              const Limits& limits,
                                              const CoordinationOptions& opt) {
  std::vector<Violation> all = check_limits(net, pf, limits);
  std::vector<Violation> out;
  for (const Violation& v : all) {
    const double tol = v.kind == ViolationKind::Overloading ? opt.recheck_tol_loading_percent
                                                            : opt.recheck_tol_vm_pu;
    if (v.excess() > tol) out.push_back(v);
  }
  return out;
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

CoordinationResult coordinate(const Network& net, const Case& c, const CoordinationOptions& opt,
                              const PrimalDualPoint* warm_start) {
  const auto t0 = Clock::now();
  const SocpStructure structure = build_socp_structure(net, c.households);
  const double build_s = seconds_since(t0);
  CoordinationResult r = coordinate(net, c, structure, opt, warm_start);
  r.timings.model_build_s += build_s;
  r.timings.total_s += build_s;
  return r;
}

CoordinationResult coordinate(const Network& net, const Case& c, const SocpStructure& given,
                              const CoordinationOptions& opt,
                              const PrimalDualPoint* warm_start) {
  net.require_radial("the coordination model (its branch-flow SOCP is exact only on radial networks)");
  const auto t_start = Clock::now();
  // Which devices have variables depends on the step (no headroom, no variable): a structure
  // from another step is used only if it fits.
  SocpStructure rebuilt;
  if (!socp_structure_fits(given, c.households)) rebuilt = build_socp_structure(net, c.households);
  const SocpStructure& s = rebuilt.n_vars > 0 ? rebuilt : given;
  const double rebuild_s = seconds_since(t_start);
  CoordinationResult r;
  r.timings.model_build_s += rebuild_s;
  // Until a solve succeeds, the answer is "keep the schedules".
  r.setpoints.reserve(c.households.size());
  for (const Household& h : c.households) r.setpoints.push_back(scheduled_setpoint(h));
  r.curtailments.assign(c.households.size(), HouseholdCurtailment{});

  const std::vector<HouseholdCosts> costs = household_costs(c.households, c.costs, c.step);
  EffectiveLimits lim = effective_limits_from(net, c.limits);
  std::vector<double> loss_cost(net.n_branches(), c.costs.c_loss);
  const double raised_loss_cost =
      opt.gap_loss_cost_factor * largest_cost_eur_per_mwh(costs, c.costs);
  const IpoptSettings settings = ipopt_settings(opt);
  // Round 0 starts from the given point (in this step's layout), each later round where the
  // one before stopped (its bounds moved only a little).
  PrimalDualPoint previous_round;

  for (int round = 0; round <= opt.max_recheck_rounds; ++round) {
    RoundReport rep;
    rep.round = round;
    auto t = Clock::now();
    const SocpStepData d =
        build_socp_step_data(s, net, c, costs, lim, opt.slack_penalty, loss_cost);
    r.timings.model_build_s += seconds_since(t);

    t = Clock::now();
    if (round == 0 && warm_start != nullptr) {
      std::string problem;
      previous_round = point_in_layout(*warm_start, s, d, problem);
      if (!problem.empty()) r.warm_start_note = "warm start not used: " + problem;
    }
    const PrimalDualPoint* start = previous_round.empty() ? nullptr : &previous_round;
    SocpSolution sol = solve_socp(s, d, settings, start);
    rep.solve_s = seconds_since(t);
    r.timings.solve_s += rep.solve_s;
    rep.status = sol.status;
    rep.iterations = sol.iterations;
    rep.linear_solver = sol.linear_solver;
    rep.warm_started = sol.warm_started;
    rep.message = sol.message;
    rep.objective_eur_per_h = sol.objective_eur_per_h;
    r.iterations += sol.iterations;
    if (!solve_usable(sol.status)) {
      // Keep the last usable round (or the schedules); the status says what happened.
      if (round == 0) {
        r.status = sol.status;
        r.ipopt_status = sol.ipopt_status;
      }
      r.rounds.push_back(std::move(rep));
      break;
    }
    const std::vector<double> gaps = relaxation_gaps(s, net, sol.point.x);
    relaxation_gap(gaps, rep.relaxation_gap_max_pu, r.gap_branch);
    rep.unmet = unmet_limits(s, net, lim, sol.point.x, opt.unmet_slack_tol);

    t = Clock::now();
    std::vector<HouseholdSetpoint> sp = setpoints_from(s, c.households, sol.point.x);
    PowerFlowResult pf = power_flow_at(net, c, sp);
    rep.pf_status = pf.status;
    if (pf.converged()) {
      rep.violations = significant_violations(net, pf, c.limits, opt);
      power_flow_extremes(net, pf, rep.pf_vm_min_pu, rep.pf_vm_max_pu, rep.pf_loading_max_percent);
    }
    rep.recheck_s = seconds_since(t);
    r.timings.recheck_s += rep.recheck_s;

    // This round is the best so far: it becomes the result.
    r.status = sol.status;
    r.ipopt_status = sol.ipopt_status;
    r.curtailments = curtailments_from(c.households, sp);
    r.setpoints = std::move(sp);
    r.objective = objective_parts(s, d, net, c, costs, sol.point.x);
    r.relaxation_gap_max_pu = rep.relaxation_gap_max_pu;
    r.gap_branch_id = r.gap_branch >= 0 ? branch_element_id(net, net.branches()[r.gap_branch]) : 0;
    r.gap_branch = r.gap_branch >= 0 ? branch_element_position(net, net.branches()[r.gap_branch]) : -1;
    r.unmet_limits = rep.unmet;
    socp_state(s, net, sol.point.x, r.socp_vm_pu, r.socp_loading_percent);
    r.remaining_violations = rep.violations;
    r.power_flow = std::move(pf);
    const bool pf_ok = r.power_flow.converged();
    std::vector<Violation> to_chase;
    for (const Violation& v : rep.violations) {
      if (!is_unmet(rep.unmet, v)) to_chase.push_back(v);
    }
    r.solver_point = sol.point;
    if (!pf_ok || to_chase.empty()) {
      r.rounds.push_back(std::move(rep));
      break;
    }
    rep.loss_weight_raised = raise_loss_weights_if_inexact(
        s, gaps, sol.point.lambda, opt.gap_tol_relative, raised_loss_cost, loss_cost,
        rep.inexact_branches);
    if (!rep.loss_weight_raised) {
      for (const Violation& v : to_chase) tighten(net, v, opt, lim);
    }
    previous_round = std::move(sol.point);
    r.rounds.push_back(std::move(rep));
  }
  r.timings.total_s = seconds_since(t_start);
  return r;
}

}  // namespace dercoord
