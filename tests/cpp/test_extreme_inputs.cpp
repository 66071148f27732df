// Valid but extreme inputs (all costs zero, power factors near zero, household ids that agree
// in their low bits) must not sink a step whose soft-limit problem is well posed.
#include <gtest/gtest.h>

#include <cstdint>
#include <set>

#include "coordination_fixtures.hpp"
#include "dercoord/socp_model.hpp"
#include "dercoord/step.hpp"

namespace dercoord {
namespace {

using namespace dercoord::testing;

/// Two EV households behind a 100 A line that together overload it (as in test_coordination).
Case overloaded_two_bus(double pf_first, double pf_second) {
  Household a = household(1, 1, 30.0, 0.0);
  a.ev = ev(3.68, 0.5, 3.68, pf_first);
  Household b = household(2, 1, 32.0, 0.0);
  b.ev = ev(3.68, 0.0, 3.68, pf_second);
  return make_case(two_bus_feeder(0.1, 0.05, 100.0), {a, b});
}

void expect_solved_without_violations(const StepResult& r) {
  ASSERT_TRUE(r.coordinated);
  EXPECT_EQ(r.coordination.status, SolveStatus::Solved) << to_string(r.coordination.status);
  EXPECT_TRUE(r.coordination.remaining_violations.empty());
  EXPECT_TRUE(r.coordination.unmet_limits.empty());
  EXPECT_LE(r.after.loading_max_percent, 100.0 + 1e-3);
}

TEST(ExtremeInputs, AllCostsZeroStillRemovesTheViolation) {
  Case c = overloaded_two_bus(1.0, 1.0);
  c.costs.c_loss = c.costs.c_pv = c.costs.c0_ev = c.costs.c_hp_min = c.costs.c_hp_slope = 0.0;
  const Network net = Network::build(c.network);
  const StepResult r = run_step(net, c);
  ASSERT_EQ(r.before.violations.size(), 1u);
  expect_solved_without_violations(r);
  // Curtailing is free, violating is not: the EVs together give up at least the overload.
  EXPECT_LT(r.setpoints[0].p_ev_kw + r.setpoints[1].p_ev_kw, 2 * 3.68);
  EXPECT_NEAR(r.coordination.objective.total_eur_per_h, 0.0, 1e-9);
}

TEST(ExtremeInputs, ZeroCostsGiveAFiniteScaleAndAPositivePenalty) {
  Case c = overloaded_two_bus(1.0, 1.0);
  c.costs.c_loss = c.costs.c_pv = c.costs.c0_ev = c.costs.c_hp_min = c.costs.c_hp_slope = 0.0;
  const Network net = Network::build(c.network);
  const SocpStructure s = build_socp_structure(net, c.households);
  const auto costs = household_costs(c.households, c.costs, c.step);
  const SocpStepData d =
      build_socp_step_data(s, net, c, costs, effective_limits_from(net, c.limits), 1e5);
  EXPECT_TRUE(std::isfinite(d.objective_scale));
  EXPECT_GT(d.objective_scale, 0.0);
  EXPECT_GT(d.objective_coef[s.var_s_l[0]], 0.0);
  // Scaled, the penalty is slack_penalty, as with any costs.
  EXPECT_NEAR(d.objective_coef[s.var_s_l[0]] * d.objective_scale, 1e5, 1e-6);
}

TEST(ExtremeInputs, OneEvWithANearZeroPowerFactorDoesNotSinkTheStep) {
  const Case c = overloaded_two_bus(1e-300, 1.0);
  const Network net = Network::build(c.network);
  expect_solved_without_violations(run_step(net, c));
}

TEST(ExtremeInputs, EveryEvAtPowerFactor1e8Solves) {
  const Case c = overloaded_two_bus(1e-8, 1e-8);
  const Network net = Network::build(c.network);
  expect_solved_without_violations(run_step(net, c));
}

TEST(ExtremeInputs, WedgeRowsStayWellScaledForAnyPowerFactor) {
  const Case c = overloaded_two_bus(1e-300, 0.9);
  const Network net = Network::build(c.network);
  const SocpStructure s = build_socp_structure(net, c.households);
  for (Index k = 0; k < s.nnz_jacobian(); ++k) {
    EXPECT_LE(std::abs(s.jac_const[k]), 1e6) << "Jacobian entry " << k;
  }
}

TEST(ExtremeInputs, HouseholdIdsAgreeingInTheirLow56BitsGetDistinctKeys) {
  const Id base = 5;
  Household a = household(base, 1, 30.0, 0.0);
  a.ev = ev(3.68, 0.5);
  Household b = household(base + (Id{1} << 56), 1, 32.0, 0.0);
  b.ev = ev(3.68, 0.0);
  const Case c = make_case(two_bus_feeder(0.1, 0.05, 100.0), {a, b});
  const Network net = Network::build(c.network);
  const SocpStructure s = build_socp_structure(net, c.households);
  EXPECT_EQ(std::set<std::uint64_t>(s.var_keys.begin(), s.var_keys.end()).size(), s.var_keys.size());
  EXPECT_EQ(std::set<std::uint64_t>(s.row_keys.begin(), s.row_keys.end()).size(), s.row_keys.size());

  // Carried over to a layout where the first EV stopped charging, the second household's EV
  // keeps its own value, not the first one's.
  const auto costs = household_costs(c.households, c.costs, c.step);
  const SocpStepData d =
      build_socp_step_data(s, net, c, costs, effective_limits_from(net, c.limits), 1e5);
  PrimalDualPoint p;
  p.layout = s.layout_hash;
  p.grid = s.grid_hash;
  p.var_keys = s.var_keys;
  p.row_keys = s.row_keys;
  p.x.assign(s.n_vars, 0.0);
  p.z_lo.assign(s.n_vars, 1.0);
  p.z_hi.assign(s.n_vars, 1.0);
  p.lambda.assign(s.n_cons, 0.0);
  p.x[s.households[0].p_ev] = 0.001;
  p.x[s.households[1].p_ev] = 0.002;

  Case next = c;
  next.households[0].ev->p_sched_kw = 0.0;
  const SocpStructure s2 = build_socp_structure(net, next.households);
  const SocpStepData d2 =
      build_socp_step_data(s2, net, next, household_costs(next.households, next.costs, next.step),
                           effective_limits_from(net, next.limits), 1e5);
  std::string problem;
  const PrimalDualPoint q = point_in_layout(p, s2, d2, problem);
  ASSERT_TRUE(problem.empty()) << problem;
  ASSERT_GE(s2.households[1].p_ev, 0);
  EXPECT_DOUBLE_EQ(q.x[s2.households[1].p_ev], 0.002);
  (void)d;
}

TEST(ExtremeInputs, APointWithIdBasedHouseholdKeysStillCarriesItsGridElements) {
  Household a = household(7, 1, 30.0, 0.0);
  a.ev = ev(3.68, 0.5);
  const Case c = make_case(two_bus_feeder(0.1, 0.05, 100.0), {a});
  const Network net = Network::build(c.network);
  const SocpStructure s = build_socp_structure(net, c.households);
  const SocpStepData d =
      build_socp_step_data(s, net, c, household_costs(c.households, c.costs, c.step),
                           effective_limits_from(net, c.limits), 1e5);
  // A point as saved before household keys were position-based: owner = the id.
  PrimalDualPoint p;
  p.layout = s.layout_hash;
  p.grid = s.grid_hash;
  p.var_keys = s.var_keys;
  p.row_keys = s.row_keys;
  p.var_keys[s.households[0].p_ev] = socp_element_key(SocpElement::Pev, a.id);
  p.var_keys[s.households[0].q_ev] = socp_element_key(SocpElement::Qev, a.id);
  p.x.assign(s.n_vars, 0.5);
  p.z_lo.assign(s.n_vars, 2.0);
  p.z_hi.assign(s.n_vars, 2.0);
  p.lambda.assign(s.n_cons, 0.25);
  std::string problem;
  const PrimalDualPoint q = point_in_layout(p, s, d, problem);
  ASSERT_TRUE(problem.empty()) << problem;
  EXPECT_DOUBLE_EQ(q.x[s.var_v[1]], 0.5);  // grid elements carried over
  EXPECT_DOUBLE_EQ(q.x[s.var_P[0]], 0.5);
  EXPECT_DOUBLE_EQ(q.x[s.households[0].p_ev], d.x_start[s.households[0].p_ev]);  // cold
  EXPECT_DOUBLE_EQ(q.z_lo[s.households[0].p_ev], 1.0);
}

}  // namespace
}  // namespace dercoord
