// The barrier method: Mehrotra's predictor-corrector from the cost start point reaches the
// line search's optimum, and a Mehrotra solve that fails is repeated with the line search.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "coordination_fixtures.hpp"
#include "dercoord/ipopt_socp.hpp"
#include "dercoord/step.hpp"

namespace dercoord {
namespace {

using namespace dercoord::testing;

StepResult step_with(const Case& c, bool mehrotra) {
  StepOptions opt;
  opt.coordination.mehrotra = mehrotra;
  return run_step(Network::build(c.network), c, opt);
}

TEST(BarrierMethod, CostStartPutsEachCostOnTheBoundItPresses) {
  QcqpStepData d;
  d.objective_scale = 0.01;  // Ipopt's unit multiplier is 1 / scale = 100 unscaled
  d.x_lo = {0.0, 0.0, -kSocpInfinity, -1.0};
  d.x_hi = {kSocpInfinity, 2.0, kSocpInfinity, 1.0};
  d.objective_coef = {5e4, -3e2, 0.0, 7.0};  // a soft-limit slack, a curtailed EV, a flow, an HP
  d.x_start = {0.0, 2.0, 0.3, 0.0};
  d.g_lo = {0.0, -1.0};
  d.g_hi = {0.0, 1.0};
  const PrimalDualPoint p = cost_start_point(d);
  EXPECT_EQ(p.x, d.x_start);
  EXPECT_EQ(p.z_lo, (std::vector<double>{5e4, 100.0, 0.0, 100.0}));
  EXPECT_EQ(p.z_hi, (std::vector<double>{0.0, 3e2, 0.0, 100.0}));
  EXPECT_EQ(p.lambda, (std::vector<double>{0.0, 0.0}));
}

TEST(BarrierMethod, MehrotraReachesTheLineSearchOptimum) {
  const Case c = evening_overload_case();
  const StepResult mehrotra = step_with(c, true);
  const StepResult line_search = step_with(c, false);
  ASSERT_TRUE(mehrotra.coordinated);
  ASSERT_EQ(mehrotra.coordination.status, SolveStatus::Solved);
  ASSERT_EQ(line_search.coordination.status, SolveStatus::Solved);
  EXPECT_TRUE(mehrotra.coordination.rounds.front().message.empty());  // no fallback
  const double a = mehrotra.coordination.objective.total_eur_per_h;
  const double b = line_search.coordination.objective.total_eur_per_h;
  EXPECT_LT(std::abs(a - b) / b, 1e-8);
  for (std::size_t k = 0; k < c.households.size(); ++k) {
    EXPECT_NEAR(mehrotra.setpoints[k].p_ev_kw, line_search.setpoints[k].p_ev_kw, 1e-4) << k;
    EXPECT_NEAR(mehrotra.setpoints[k].p_hp_kw, line_search.setpoints[k].p_hp_kw, 1e-4) << k;
  }
}

TEST(BarrierMethod, AFailedMehrotraSolveIsRepeatedWithTheLineSearch) {
  const Case c = evening_overload_case();
  const StepResult line_search = step_with(c, false);
  StepOptions opt;
  opt.coordination.mehrotra_max_iter = 4;  // far too few: Mehrotra stops unconverged
  const StepResult r = run_step(Network::build(c.network), c, opt);
  ASSERT_EQ(r.coordination.status, SolveStatus::Solved);
  EXPECT_EQ(r.coordination.rounds.front().message,
            "Mehrotra solve ended max_iterations after 4 iterations; solved again with the "
            "line search");
  // The line search's own solve, and every iteration counted.
  EXPECT_DOUBLE_EQ(r.coordination.objective.total_eur_per_h,
                   line_search.coordination.objective.total_eur_per_h);
  EXPECT_EQ(r.coordination.iterations, line_search.coordination.iterations + 4);
}

TEST(BarrierMethod, ASolveThatWouldEnterTheRestorationPhaseFallsBackToTheLineSearch) {
  // fuzz/corpus/case_range_limits.json: Ipopt 3.11 segfaulted here when its restoration phase
  // ran in Mehrotra's mode.
  const Case c = make_case(two_bus_feeder(1e-300, 1e-300, 1e-3), {household(1, 1, 5.0, 0.0)});
  StepOptions opt;
  opt.coordination.max_iter = 30;
  opt.coordination.max_recheck_rounds = 0;
  const StepResult r = run_step(Network::build(c.network), c, opt);
  ASSERT_TRUE(r.coordinated);
  const std::string& message = r.coordination.rounds.front().message;
  EXPECT_NE(message.find("Mehrotra solve ended other_failure after"), std::string::npos) << message;
  EXPECT_NE(message.find("(stopped where Ipopt would enter its restoration phase); solved "
                         "again with the line search"),
            std::string::npos)
      << message;
}

TEST(BarrierMethod, TheCallersOwnIterationBudgetIsNotRepeated) {
  const Case c = evening_overload_case();
  StepOptions opt;
  opt.coordination.max_iter = 4;
  opt.coordination.max_recheck_rounds = 0;
  const StepResult r = run_step(Network::build(c.network), c, opt);
  EXPECT_EQ(r.coordination.status, SolveStatus::MaxIterations);
  EXPECT_EQ(r.coordination.iterations, 4);
  EXPECT_TRUE(r.coordination.rounds.front().message.empty());
}

}  // namespace
}  // namespace dercoord
