// A step result never looks clean while its after-state violates a limit: `feasible` is false
// and `after_unmet` lists every violation left, with its cause. Before: with no re-check round
// an inexact relaxation returned `solved`, `unmet_limits: []` and an over-voltage after-state.
#include <gtest/gtest.h>

#include "coordination_fixtures.hpp"
#include "dercoord/network.hpp"
#include "dercoord/result_json.hpp"
#include "dercoord/step.hpp"

using namespace dercoord;
using namespace dercoord::testing;

namespace {

void expect_every_after_violation_listed(const StepResult& r) {
  ASSERT_EQ(r.feasible, r.after_unmet.empty());
  std::size_t with_violation = 0;
  for (const AfterUnmet& u : r.after_unmet) with_violation += u.has_violation ? 1 : 0;
  EXPECT_EQ(with_violation, r.after.violations.size());
  if (!r.after.violations.empty() || r.after.status != PowerFlowStatus::Converged)
    EXPECT_FALSE(r.feasible);
}

}  // namespace

TEST(StepFeasible, RoundsExhaustedWithAnInexactRelaxationIsNotFeasible) {
  const Case c = pv_over_voltage_case();
  const Network net = Network::build(c.network);
  StepOptions opt;
  opt.coordination.max_recheck_rounds = 0;
  const StepResult r = run_step(net, c, opt);
  ASSERT_TRUE(r.coordinated);
  ASSERT_FALSE(r.after.violations.empty()) << "the fixture must be left violated without rounds";
  expect_every_after_violation_listed(r);
  EXPECT_FALSE(r.feasible);
  for (const AfterUnmet& u : r.after_unmet) {
    EXPECT_EQ(u.cause, UnmetCause::RoundsExhausted);
    EXPECT_EQ(u.element, "node");
  }
  const nlohmann::json j = step_result_to_json(net, c, r);
  EXPECT_FALSE(j.at("feasible").get<bool>());
  ASSERT_EQ(j.at("after_unmet").size(), r.after.violations.size());
  EXPECT_EQ(j.at("after_unmet").at(0).at("cause"), "rounds_exhausted");
  EXPECT_GT(j.at("after_unmet").at(0).at("excess").get<double>(), 0.0);
}

TEST(StepFeasible, AFailedSolveListsTheScheduleViolationsAsSolverFailure) {
  const Case c = pv_over_voltage_case();
  const Network net = Network::build(c.network);
  StepOptions opt;
  opt.coordination.max_iter = 1;  // Ipopt stops at once: nothing usable
  const StepResult r = run_step(net, c, opt);
  ASSERT_TRUE(r.coordinated);
  expect_every_after_violation_listed(r);
  EXPECT_FALSE(r.feasible);
  ASSERT_FALSE(solve_usable(r.coordination.status)) << to_string(r.coordination.status);
  ASSERT_FALSE(r.after_unmet.empty());
  for (const AfterUnmet& u : r.after_unmet) EXPECT_EQ(u.cause, UnmetCause::SolverFailure);
}

TEST(StepFeasible, WithoutControlTheViolationsAreNotControlledAndAQuietStepIsFeasible) {
  const Case c = pv_over_voltage_case();
  const Network net = Network::build(c.network);
  StepOptions opt;
  opt.control = false;
  const StepResult r = run_step(net, c, opt);
  expect_every_after_violation_listed(r);
  EXPECT_FALSE(r.feasible);
  for (const AfterUnmet& u : r.after_unmet) EXPECT_EQ(u.cause, UnmetCause::NotControlled);
  // With the re-check rounds the step reaches a feasible state.
  const StepResult full = run_step(net, c);
  expect_every_after_violation_listed(full);
  EXPECT_EQ(full.feasible, full.after.violations.empty());
  Case quiet = c;
  for (Household& h : quiet.households) h.pv.reset();
  const StepResult q = run_step(Network::build(quiet.network), quiet);
  EXPECT_TRUE(q.feasible);
  EXPECT_TRUE(q.after_unmet.empty());
}
