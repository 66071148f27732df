// Warm starts: a solve started from an earlier solve's primal-dual point reaches the same
// optimum as the cold start, carried over across layout changes, never from a bad point.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "coordination_fixtures.hpp"
#include "dercoord/errors.hpp"
#include "dercoord/step.hpp"
#include "dercoord/step_io.hpp"

namespace dercoord {
namespace {

using namespace dercoord::testing;

/// Eight households with EV, PV (not producing: evening) and heat pump on the branched grid;
/// `load_kw` sets how hard the evening peak overloads the transformer and sags the voltage.
/// `ev_off`: a household whose EV does not charge this step (-1: none).
Case evening_step(double load_kw, Id ev_off = -1) {
  std::vector<Household> hh;
  for (Id k = 0; k < 8; ++k) {
    Household h = household(1000 + k, 1 + k % 5, load_kw + 0.3 * k, 0.2 * load_kw);
    h.ev = ev(k == ev_off ? 0.0 : 3.68, 0.1 * k);
    h.pv = pv(0.0);
    h.hp = hp(1.5, 3.0, 1.0 - 0.5 * k);
    hh.push_back(h);
  }
  Case c = make_case(small_lv_grid(), hh);
  c.limits.v_min_pu = 0.95;
  return c;
}

double relative_difference(double a, double b) { return std::abs(a - b) / std::abs(b); }

struct Steps {
  Case first = evening_step(9.0);
  Network net = Network::build(first.network);
  StepResult previous = run_step(net, first);
};

StepResult warm_step(const Network& net, const Case& c, const PrimalDualPoint& point) {
  StepOptions opt;
  opt.warm_start = point;
  return run_step(net, c, opt);
}

TEST(WarmStart, TheNextStepReachesTheColdOptimumInFewerIterations) {
  const Steps s;
  ASSERT_TRUE(s.previous.coordinated);
  ASSERT_FALSE(s.previous.coordination.solver_point.empty());
  EXPECT_EQ(s.previous.warm_start, "none");
  const Case next = evening_step(9.6);  // 15 minutes later: the peak grew
  const StepResult cold = run_step(s.net, next);
  const StepResult warm = warm_step(s.net, next, s.previous.coordination.solver_point);
  ASSERT_EQ(cold.coordination.status, SolveStatus::Solved);
  ASSERT_EQ(warm.coordination.status, SolveStatus::Solved);
  EXPECT_EQ(warm.warm_start, "used");
  EXPECT_TRUE(warm.coordination.rounds.front().warm_started);
  EXPECT_FALSE(cold.coordination.rounds.front().warm_started);
  // Same optimum to the accuracy the issue asks of the model (1e-6 relative).
  EXPECT_LT(relative_difference(warm.coordination.objective.total_eur_per_h,
                                cold.coordination.objective.total_eur_per_h), 1e-6);
  for (std::size_t k = 0; k < next.households.size(); ++k) {
    EXPECT_NEAR(warm.setpoints[k].p_ev_kw, cold.setpoints[k].p_ev_kw, 1e-3) << k;
    EXPECT_NEAR(warm.setpoints[k].p_hp_kw, cold.setpoints[k].p_hp_kw, 1e-3) << k;
  }
  EXPECT_LT(warm.coordination.iterations, cold.coordination.iterations);
}

TEST(WarmStart, APointOfAnotherLayoutIsCarriedOverElementByElement) {
  const Steps s;
  const Case next = evening_step(9.6, 3);  // one EV stopped charging: two variables fewer
  const StepResult cold = run_step(s.net, next);
  const StepResult warm = warm_step(s.net, next, s.previous.coordination.solver_point);
  ASSERT_NE(warm.coordination.solver_point.layout, s.previous.coordination.solver_point.layout);
  EXPECT_EQ(warm.warm_start, "used");
  ASSERT_EQ(warm.coordination.status, SolveStatus::Solved);
  EXPECT_LT(relative_difference(warm.coordination.objective.total_eur_per_h,
                                cold.coordination.objective.total_eur_per_h), 1e-6);
  // And back: a point without that EV starts the step where it charges again.
  const StepResult back = warm_step(s.net, evening_step(9.0), warm.coordination.solver_point);
  EXPECT_EQ(back.warm_start, "used");
  EXPECT_LT(relative_difference(back.coordination.objective.total_eur_per_h,
                                s.previous.coordination.objective.total_eur_per_h), 1e-6);
}

TEST(WarmStart, AMalformedPointIsNotUsedAndTheNoteSaysWhy) {
  const Steps s;
  const Case next = evening_step(9.6);
  const StepResult cold = run_step(s.net, next);
  PrimalDualPoint bad = s.previous.coordination.solver_point;
  bad.x[5] = std::numeric_limits<double>::quiet_NaN();
  const StepResult r = warm_step(s.net, next, bad);
  EXPECT_EQ(r.warm_start, "warm start not used: x[5] is not finite");
  EXPECT_DOUBLE_EQ(r.coordination.objective.total_eur_per_h,
                   cold.coordination.objective.total_eur_per_h);
  bad = s.previous.coordination.solver_point;
  bad.z_hi[2] = -1.0;
  EXPECT_EQ(warm_step(s.net, next, bad).warm_start,
            "warm start not used: z_hi[2] is not a finite non-negative number");
  bad = s.previous.coordination.solver_point;
  bad.lambda.pop_back();
  EXPECT_NE(warm_step(s.net, next, bad).warm_start.find("do not match its keys"),
            std::string::npos);
}

TEST(WarmStart, AWarmSolveThatFailsIsRepeatedFromTheColdStart) {
  const Steps s;
  const Case next = evening_step(9.6);
  StepOptions opt;
  opt.coordination.max_iter = 45;  // the cold start needs about 30 (both cone forms)
  const StepResult cold = run_step(s.net, next, opt);
  ASSERT_EQ(cold.coordination.status, SolveStatus::Solved);
  // Far outside every bound, multipliers of the wrong size and sign: Ipopt does not recover
  // within the iteration cap.
  PrimalDualPoint absurd = s.previous.coordination.solver_point;
  for (double& v : absurd.x) v = 1e3 * (v + 1.0);
  for (double& v : absurd.z_lo) v = 1e8;
  for (double& v : absurd.z_hi) v = 1e8;
  for (double& v : absurd.lambda) v = -1e8;
  opt.warm_start = absurd;
  const StepResult r = run_step(s.net, next, opt);
  EXPECT_EQ(r.warm_start,
            "not used: warm-started solve ended max_iterations after 45 iterations; solved "
            "again from the cold start");
  EXPECT_EQ(r.coordination.status, SolveStatus::Solved);
  EXPECT_DOUBLE_EQ(r.coordination.objective.total_eur_per_h,
                   cold.coordination.objective.total_eur_per_h);
  // Every Ipopt iteration spent is counted.
  EXPECT_EQ(r.coordination.iterations, cold.coordination.iterations + 45);
}

TEST(WarmStart, APointOfAnotherGridIsNotUsed) {
  const Steps s;
  Household h = household(1, 1, 64.0, 5.0);  // with its EV above the 100 A line's rating
  h.ev = ev(3.68, 0.2);
  const Case other = make_case(two_bus_feeder(0.1, 0.05, 100.0), {h});
  const Network other_net = Network::build(other.network);
  const StepResult r = warm_step(other_net, other, s.previous.coordination.solver_point);
  ASSERT_TRUE(r.coordinated);
  EXPECT_EQ(r.warm_start, "warm start not used: it belongs to another grid");
  EXPECT_TRUE(solve_usable(r.coordination.status));
}

TEST(WarmStart, NotNeededWhenNoLimitIsViolated) {
  const Steps s;
  const Case quiet = evening_step(0.5);
  const StepResult r = warm_step(s.net, quiet, s.previous.coordination.solver_point);
  EXPECT_FALSE(r.coordinated);
  EXPECT_EQ(r.warm_start, "not needed");
  EXPECT_TRUE(r.coordination.solver_point.empty());
}

TEST(WarmStart, RecheckRoundsStartFromTheRoundBefore) {
  // Round 0 is inexact, later rounds re-solve.
  const Case c = pv_over_voltage_case();
  const Network net = Network::build(c.network);
  const StepResult r = run_step(net, c);
  ASSERT_GE(r.coordination.rounds.size(), 2u);
  EXPECT_FALSE(r.coordination.rounds[0].warm_started);
  for (std::size_t k = 1; k < r.coordination.rounds.size(); ++k) {
    const RoundReport& round = r.coordination.rounds[k];
    EXPECT_TRUE(round.warm_started || !round.message.empty()) << k;
  }
  EXPECT_TRUE(r.coordination.remaining_violations.empty());
}

TEST(WarmStart, SolverPointsRoundTripThroughJson) {
  const Steps s;
  const PrimalDualPoint& p = s.previous.coordination.solver_point;
  const nlohmann::json j = solver_point_to_json(p);
  const PrimalDualPoint back = solver_point_from_json(nlohmann::json::parse(j.dump()));
  EXPECT_EQ(back.layout, p.layout);
  EXPECT_EQ(back.grid, p.grid);
  EXPECT_EQ(back.x, p.x);  // nlohmann writes doubles with round-trip precision
  EXPECT_EQ(back.z_lo, p.z_lo);
  EXPECT_EQ(back.z_hi, p.z_hi);
  EXPECT_EQ(back.lambda, p.lambda);
  EXPECT_EQ(back.var_keys, p.var_keys);
  EXPECT_EQ(back.row_keys, p.row_keys);
}

void expect_point_error(nlohmann::json j, const std::string& path) {
  try {
    solver_point_from_json(j);
    ADD_FAILURE() << "no error for " << path;
  } catch (const InputError& e) {
    EXPECT_EQ(e.path(), path) << e.what();
  }
}

TEST(WarmStart, MalformedSolverPointJsonNamesTheField) {
  const Steps s;
  const nlohmann::json good = solver_point_to_json(s.previous.coordination.solver_point);
  expect_point_error(nlohmann::json::array(), "warm_start");
  nlohmann::json j = good;
  j["format"] = "something else";
  expect_point_error(j, "warm_start.format");
  j["format"] = 5;  // found by fuzz_case_reader: a number where the tag's string belongs
  expect_point_error(j, "warm_start.format");
  j = good;
  j.erase("lambda");
  expect_point_error(j, "warm_start.lambda");
  j = good;
  j["x"][3] = "1.0";
  expect_point_error(j, "warm_start.x[3]");
  j = good;
  j["layout"] = -4;
  expect_point_error(j, "warm_start.layout");
  j = good;
  j["var_keys"][0] = 1.5;
  expect_point_error(j, "warm_start.var_keys[0]");
}

}  // namespace
}  // namespace dercoord
