// The readouts of a DistFlow solution and `DistFlowModel` (declared in distflow_model.hpp):
// what a solution vector means in the case's terms, and how the re-check rounds change the
// model when the AC power flow disagrees with it.
#include "dercoord/distflow_model.hpp"

#include <algorithm>
#include <cmath>

namespace dercoord {

namespace {

constexpr double kW_per_pu = 1000.0;  // system base 1 MVA

double value_or_zero(const std::vector<double>& x, Index k) { return k >= 0 ? x[k] : 0.0; }

/// Largest gap (pu) and its branch.
void largest_gap(const std::vector<double>& gaps, double& gap_max, Index& branch) {
  gap_max = 0.0;
  branch = -1;
  for (Index b = 0; b < static_cast<Index>(gaps.size()); ++b) {
    if (branch < 0 || gaps[b] > gap_max) {
      gap_max = gaps[b];
      branch = b;
    }
  }
}

/// Tighten the bound of one violated element by the error the power flow observed.
void tighten_one(const Network& net, const Violation& v, const CoordinationOptions& opt,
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
    case ViolationKind::Unbalance: break;  // only unbalanced results have it
  }
}

}  // namespace

/// Set-points (kW, kvar) of every household from a solution vector.
std::vector<HouseholdSetpoint> setpoints_from(const SocpStructure& s,
                                              const std::vector<Household>& households,
                                              const std::vector<double>& x) {
  return setpoints_from(s.households, households, x);
}

std::vector<HouseholdSetpoint> setpoints_from(const std::vector<HouseholdVariables>& vars,
                                              const std::vector<Household>& households,
                                              const std::vector<double>& x) {
  std::vector<HouseholdSetpoint> out(vars.size());
  for (std::size_t k = 0; k < vars.size(); ++k) {
    const HouseholdVariables& hv = vars[k];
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

void add_household_objective_parts(const std::vector<HouseholdVariables>& vars,
                                   const std::vector<Household>& households,
                                   const std::vector<HouseholdCosts>& costs,
                                   const std::vector<double>& x, ObjectiveParts& o) {
  for (std::size_t k = 0; k < households.size(); ++k) {
    const Household& h = households[k];
    const HouseholdVariables& hv = vars[k];
    if (hv.p_ev >= 0) o.ev_eur_per_h += costs[k].ev_eur_per_mwh * (h.ev->p_sched_kw / kW_per_pu - x[hv.p_ev]);
    if (hv.p_pv >= 0) o.pv_eur_per_h += costs[k].pv_eur_per_mwh * (h.pv->p_fore_kw / kW_per_pu - x[hv.p_pv]);
    if (h.hp) {
      o.hp_up_eur_per_h += costs[k].hp_up_eur_per_mwh * x[hv.p_hp_up];
      o.hp_dn_eur_per_h += costs[k].hp_dn_eur_per_mwh * x[hv.p_hp_dn];
    }
  }
}

ObjectiveParts objective_parts(const SocpStructure& s, const SocpStepData& d, const Network& net,
                               const Case& c, const std::vector<HouseholdCosts>& costs,
                               const std::vector<double>& x) {
  ObjectiveParts o;
  for (Index b = 0; b < net.n_branches(); ++b) {
    o.loss_eur_per_h += c.costs.c_loss * s.r_pu[b] * x[s.var_l[b]];
  }
  add_household_objective_parts(s.households, c.households, costs, x, o);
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
bool raise_loss_weights_if_inexact(const SocpStructure& s, const std::vector<double>& x,
                                   const std::vector<double>& gaps,
                                   const std::vector<double>& lambda, double tol_relative,
                                   double raised_cost, std::vector<double>& loss_cost,
                                   int& n_inexact) {
  n_inexact = 0;
  for (std::size_t b = 0; b < gaps.size(); ++b) {
    const double scaled_gap = gaps[b] / s.l_rating_sq_pu[b];
    double multiplier = std::abs(lambda[s.row_cone[b]]);
    if (s.cone_form == ConeForm::QuadraticOverLinear) {
      // The quadratic-over-linear row is the product row divided by a v_from (> 0), so its
      // multiplier is the product row's times a v_from (stationarity at an active cone):
      // dividing by a v_from gives the product row's multiplier, and the test below stays the
      // one measured on the product form (slack of the product row against its multiplier).
      multiplier /= s.v_from_factor[b] * std::max(x[s.var_v_from[b]], 1e-12);
    }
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
    loading_percent[net.element_of_branch(b)] =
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
    const double loading = 100.0 * std::sqrt(std::max(0.0, socp_loading_fraction_sq(s, b, x.data())));
    out.push_back({ViolationKind::Overloading, net.element_of_branch(b),
                   net.element_id(net.element_of_branch(b)), loading, lim.loading_max_percent[b]});
  }
  return out;
}

DistFlowModel::DistFlowModel(const Network& net, const Case& c, const SocpStructure& s,
                             const CoordinationOptions& opt)
    : net_(net),
      c_(c),
      s_(s),
      opt_(opt),
      costs_(household_costs(c.households, c.costs, c.step)),
      lim_(effective_limits_from(net, c.limits)),
      loss_cost_(net.n_branches(), c.costs.c_loss),
      raised_loss_cost_(opt.gap_loss_cost_factor * cost_scale_eur_per_mwh(costs_, c.costs)) {}

QcqpStepData DistFlowModel::step_data() const {
  return build_socp_step_data(s_, net_, c_, costs_, lim_, opt_.slack_penalty, loss_cost_);
}

std::vector<HouseholdSetpoint> DistFlowModel::setpoints(const std::vector<double>& x) const {
  return setpoints_from(s_, c_.households, x);
}

ObjectiveParts DistFlowModel::objective(const QcqpStepData& d, const std::vector<double>& x) const {
  return objective_parts(s_, d, net_, c_, costs_, x);
}

RelaxationGap DistFlowModel::relaxation_gap(const std::vector<double>& x) const {
  RelaxationGap g;
  Index b = -1;
  largest_gap(relaxation_gaps(s_, net_, x), g.max_pu, b);
  if (b >= 0) {
    g.branch = net_.element_of_branch(b);
    g.branch_id = net_.element_id(g.branch);
  }
  return g;
}

std::vector<UnmetLimit> DistFlowModel::unmet(const std::vector<double>& x) const {
  return unmet_limits(s_, net_, lim_, x, opt_.unmet_slack_tol);
}

void DistFlowModel::state(const std::vector<double>& x, VectorXd& vm_pu,
                          VectorXd& loading_percent) const {
  socp_state(s_, net_, x, vm_pu, loading_percent);
}

bool DistFlowModel::raise_loss_weights(const std::vector<double>& x,
                                       const std::vector<double>& lambda, int& n_inexact) {
  return raise_loss_weights_if_inexact(s_, x, relaxation_gaps(s_, net_, x), lambda,
                                       opt_.gap_tol_relative, raised_loss_cost_, loss_cost_,
                                       n_inexact);
}

void DistFlowModel::tighten(const std::vector<Violation>& violations) {
  for (const Violation& v : violations) tighten_one(net_, v, opt_, lim_);
}

}  // namespace dercoord
