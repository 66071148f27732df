// Coordination and run_step on feeders small enough to compute the answer by hand.
#include <gtest/gtest.h>

#include <cmath>

#include "coordination_fixtures.hpp"
#include "dercoord/step.hpp"

namespace dercoord {
namespace {

using namespace dercoord::testing;

constexpr double kZBase = 0.4 * 0.4;                        // ohm at 0.4 kV, 1 MVA
const double kIBase = 1000.0 / (std::sqrt(3.0) * 0.4);      // A at 0.4 kV, 1 MVA

/// Largest active power (kW) node 1 of a two-bus feeder can draw at unity power factor with the
/// line at its rating: (P + r l)^2 + (x l)^2 = l v0, v0 = 1, l = (i_max / i_base)^2.
double max_receiving_power_kw(double r_ohm, double x_ohm, double i_max_a) {
  const double r = r_ohm / kZBase, x = x_ohm / kZBase;
  const double l = std::pow(i_max_a / kIBase, 2);
  return 1000.0 * (std::sqrt(l - x * x * l * l) - r * l);
}

/// Two households behind a 100 A line, each with a 3.68 kW EV; the first EV is half full
/// (cheaper to curtail), the second empty. Together they overload the line. Both EV costs
/// (7.5 and 15 EUR/MWh) exceed the marginal loss cost (32 x 2 r P ~ 2.7 EUR/MWh), so no EV is
/// curtailed just to save losses.
Case overloaded_two_bus() {
  // Unity power factor (pf_min = 1): with reactive capability the EVs would also supply the
  // line's reactive losses, which is the next test's subject.
  Household cheap = household(1, 1, 30.0, 0.0);
  cheap.ev = ev(3.68, 0.5, 3.68, 1.0);
  Household urgent = household(2, 1, 32.0, 0.0);
  urgent.ev = ev(3.68, 0.0, 3.68, 1.0);
  return make_case(two_bus_feeder(0.1, 0.05, 100.0), {cheap, urgent});
}

TEST(Coordination, OverloadCurtailsTheCheapestEvExactlyToTheLimit) {
  const Case c = overloaded_two_bus();
  const Network net = Network::build(c.network);
  const StepResult r = run_step(net, c);
  ASSERT_TRUE(r.coordinated);
  ASSERT_EQ(r.before.violations.size(), 1u);
  EXPECT_EQ(r.before.violations[0].kind, ViolationKind::Overloading);
  EXPECT_EQ(r.coordination.status, SolveStatus::Solved);

  // Hand: node 1 may draw P_max; loads are fixed, so the cheap EV gives up the rest.
  const double p_max_kw = max_receiving_power_kw(0.1, 0.05, 100.0);
  const double p_ev_cheap_kw = p_max_kw - 30.0 - 32.0 - 3.68;
  ASSERT_GT(p_ev_cheap_kw, 0.0);
  ASSERT_LT(p_ev_cheap_kw, 3.68);
  EXPECT_NEAR(r.setpoints[0].p_ev_kw, p_ev_cheap_kw, 1e-4);
  EXPECT_NEAR(r.setpoints[1].p_ev_kw, 3.68, 1e-4);
  EXPECT_NEAR(r.curtailments[0].p_ev_dn_kw, 3.68 - p_ev_cheap_kw, 1e-4);
  EXPECT_NEAR(r.setpoints[0].q_ev_kvar, 0.0, 1e-6);
  EXPECT_NEAR(r.after.loading_max_percent, 100.0, 1e-3);
  EXPECT_TRUE(r.coordination.remaining_violations.empty());
  EXPECT_TRUE(r.coordination.unmet_limits.empty());
  EXPECT_EQ(r.coordination.rounds.size(), 1u);
  // No shunts: the relaxation is exact and the SOCP loading is the power flow's.
  EXPECT_LT(std::abs(r.coordination.relaxation_gap_max_pu), 1e-8);
  EXPECT_NEAR(r.coordination.socp_loading_percent[0], r.after.loading_max_percent, 1e-4);

  // Objective: c_ev (1440 * 0.5 / 96) per MWh curtailed plus c_loss * r * l at the rating.
  const double c_ev = 1440.0 * (1.0 - 0.5) / 96.0;
  const double loss_eur_per_h = 32.0 * (0.1 / kZBase) * std::pow(100.0 / kIBase, 2);
  // (1e-6 EUR/h ~ 0.1 W at these costs: Ipopt's tol 1e-8 on the scaled objective.)
  EXPECT_NEAR(r.coordination.objective.ev_eur_per_h, c_ev * (3.68 - p_ev_cheap_kw) / 1000.0, 1e-6);
  EXPECT_NEAR(r.coordination.objective.loss_eur_per_h, loss_eur_per_h, 1e-6);
  EXPECT_NEAR(r.coordination.objective.slack_penalty_eur_per_h, 0.0, 1e-9);
  EXPECT_NEAR(r.coordination.objective.total_eur_per_h,
              r.coordination.objective.ev_eur_per_h + r.coordination.objective.loss_eur_per_h,
              1e-9);
}

/// Under-voltage (0.898 pu) behind a reactive line. The EVs charge 3 kW on 3.68 kVA chargers,
/// so they have reactive headroom (min(3 tan phi, sqrt(3.68^2 - 3^2)) = 1.45 kvar each) that
/// lifts the voltage without touching their active power.
Case under_voltage_two_bus(double pf_min) {
  std::vector<Household> hh;
  for (Id k = 0; k < 3; ++k) {
    Household h = household(k + 1, 1, 60.5, 0.0);
    h.ev = ev(3.0, 0.0, 3.68, pf_min);
    hh.push_back(h);
  }
  return make_case(two_bus_feeder(0.05, 0.2, 1000.0), hh);
}

TEST(Coordination, ReactivePowerAloneLiftsTheVoltage) {
  const Case c = under_voltage_two_bus(0.9);
  const Network net = Network::build(c.network);
  const StepResult r = run_step(net, c);
  ASSERT_TRUE(r.coordinated);
  ASSERT_EQ(r.before.violations.size(), 1u);
  EXPECT_EQ(r.before.violations[0].kind, ViolationKind::UnderVoltage);
  EXPECT_EQ(r.coordination.status, SolveStatus::Solved);
  double q_total = 0.0;
  for (std::size_t k = 0; k < c.households.size(); ++k) {
    EXPECT_NEAR(r.curtailments[k].p_ev_dn_kw, 0.0, 1e-5);
    q_total += r.setpoints[k].q_ev_kvar;
  }
  // The reactive power also cuts the line's reactive losses, so the EVs give all of it
  // (3 x 3 kW x tan(acos 0.9)), which lifts the voltage past the limit.
  // (Interior point: a bound whose multiplier is as small as a loss saving is met to ~1e-4.)
  EXPECT_NEAR(q_total, 9.0 * std::sqrt(1.0 - 0.81) / 0.9, 1e-3);
  EXPECT_TRUE(r.after.violations.empty());
  EXPECT_GE(r.after.vm_min_pu, 0.9 - 1e-6);
  // No curtailment: the EVs stay at their schedule up to the interior point's distance from
  // the bound (unrelaxed bounds, bound_relax_factor 0).
  EXPECT_NEAR(r.coordination.objective.ev_eur_per_h, 0.0, 1e-9);
}

TEST(Coordination, WithoutReactiveCapabilityTheSameCaseCurtails) {
  const Case c = under_voltage_two_bus(1.0);
  const Network net = Network::build(c.network);
  const StepResult r = run_step(net, c);
  ASSERT_TRUE(r.coordinated);
  double curtailed = 0.0;
  for (const HouseholdCurtailment& k : r.curtailments) curtailed += k.p_ev_dn_kw;
  EXPECT_GT(curtailed, 0.1);
  EXPECT_TRUE(r.after.violations.empty());
}

TEST(Coordination, InfeasibleBaseLoadReportsTheLimitAndTheExcess) {
  Household h = household(1, 1, 80.0, 0.0);  // 80 kW alone exceeds the line's ~66 kW
  h.ev = ev(3.68, 0.0);
  h.hp = hp(2.0, 4.0, 0.0);
  const Case c = make_case(two_bus_feeder(0.1, 0.05, 100.0), {h});
  const Network net = Network::build(c.network);
  const StepResult r = run_step(net, c);
  ASSERT_TRUE(r.coordinated);
  EXPECT_EQ(r.coordination.status, SolveStatus::Solved);
  // Least violation: every flexible consumption goes to zero.
  EXPECT_NEAR(r.setpoints[0].p_ev_kw, 0.0, 1e-5);
  EXPECT_NEAR(r.setpoints[0].p_hp_kw, 0.0, 1e-5);
  ASSERT_EQ(r.coordination.unmet_limits.size(), 1u);
  const UnmetLimit& u = r.coordination.unmet_limits[0];
  EXPECT_EQ(u.kind, ViolationKind::Overloading);
  EXPECT_EQ(u.id, 10);
  EXPECT_DOUBLE_EQ(u.limit, 100.0);
  // The power flow with the base load alone gives the loading the SOCP reports.
  ASSERT_EQ(r.coordination.remaining_violations.size(), 1u);
  const Violation& v = r.coordination.remaining_violations[0];
  EXPECT_EQ(v.kind, ViolationKind::Overloading);
  EXPECT_NEAR(u.value, v.value, 1e-4);
  EXPECT_GT(u.excess(), 10.0);
  EXPECT_GT(r.coordination.objective.slack_penalty_eur_per_h, 0.0);
  // Unmet limits are reported, not chased with further rounds.
  EXPECT_EQ(r.coordination.rounds.size(), 1u);
}

TEST(Coordination, NoViolationMeansNoSolveAndSchedulesUnchanged) {
  Household h = household(1, 1, 5.0, 1.0);
  h.ev = ev(3.68, 0.2);
  h.pv = pv(2.0);
  h.hp = hp(1.0, 3.0, 1.0);
  const Case c = make_case(two_bus_feeder(0.1, 0.05, 100.0), {h});
  const Network net = Network::build(c.network);
  const StepResult r = run_step(net, c);
  EXPECT_FALSE(r.coordinated);
  EXPECT_EQ(r.coordination.status, SolveStatus::NotRun);
  EXPECT_TRUE(r.coordination.rounds.empty());
  EXPECT_EQ(r.timings.solve_s, 0.0);
  const HouseholdSetpoint s = scheduled_setpoint(h);
  EXPECT_EQ(r.setpoints[0].p_ev_kw, s.p_ev_kw);
  EXPECT_EQ(r.setpoints[0].p_pv_kw, s.p_pv_kw);
  EXPECT_EQ(r.setpoints[0].p_hp_kw, s.p_hp_kw);
  EXPECT_EQ(r.setpoints[0].q_hp_kvar, s.q_hp_kvar);
  EXPECT_EQ(r.curtailments[0].p_ev_dn_kw, 0.0);
}

TEST(Coordination, PvOverVoltageOnABranchedGridIsRemovedAfterTheRecheck) {
  const Case c = pv_over_voltage_case();
  const Network net = Network::build(c.network);
  const StepResult r = run_step(net, c);
  ASSERT_TRUE(r.coordinated);
  ASSERT_FALSE(r.before.violations.empty());
  EXPECT_TRUE(solve_usable(r.coordination.status));
  EXPECT_TRUE(r.coordination.remaining_violations.empty());
  EXPECT_LE(r.after.vm_max_pu, 1.02 + 1e-6);
  // Round 0 meets the bound with fictitious losses (inexact relaxation); the next round
  // prices them out, and the last one tightens for the remaining shunt error.
  ASSERT_GE(r.coordination.rounds.size(), 2u);
  EXPECT_GT(r.coordination.rounds[0].relaxation_gap_max_pu, 1e-3);
  EXPECT_TRUE(r.coordination.rounds[0].loss_weight_raised);
  EXPECT_LT(std::abs(r.coordination.relaxation_gap_max_pu), 1e-6);
}

TEST(Coordination, CountsItsPowerFlowsAndStructureBuilds) {
  const Case c = pv_over_voltage_case();
  const Network net = Network::build(c.network);
  const CoordinationOptions opt;
  const CoordinationResult built = coordinate(net, c, opt);
  ASSERT_TRUE(solve_usable(built.status));
  ASSERT_GE(built.rounds.size(), 2u);  // re-check rounds ran
  EXPECT_EQ(built.power_flow_solves, static_cast<int>(built.rounds.size()));
  EXPECT_EQ(built.structure_builds, 1);

  const SocpStructure fitting = build_socp_structure(net, c.households);
  const CoordinationResult reused = coordinate(net, c, fitting, opt);
  EXPECT_EQ(reused.structure_builds, 0);
  EXPECT_EQ(reused.power_flow_solves, built.power_flow_solves);
  EXPECT_EQ(reused.iterations, built.iterations);
  EXPECT_EQ(reused.objective.total_eur_per_h, built.objective.total_eur_per_h);

  // Built for households without devices: it does not fit, so the call builds its own.
  const SocpStructure other = build_socp_structure(net, {});
  ASSERT_FALSE(socp_structure_fits(other, c.households));
  const CoordinationResult rebuilt = coordinate(net, c, other, opt);
  EXPECT_EQ(rebuilt.structure_builds, 1);
  EXPECT_EQ(rebuilt.power_flow_solves, built.power_flow_solves);
  EXPECT_EQ(rebuilt.objective.total_eur_per_h, built.objective.total_eur_per_h);
}

TEST(Coordination, AFailedFirstSolveRunsNoPowerFlow) {
  const Case c = pv_over_voltage_case();
  const Network net = Network::build(c.network);
  CoordinationOptions opt;
  opt.max_iter = 1;
  const CoordinationResult r = coordinate(net, c, opt);
  ASSERT_EQ(r.status, SolveStatus::MaxIterations);
  EXPECT_EQ(r.rounds.size(), 1u);
  EXPECT_EQ(r.power_flow_solves, 0);
  EXPECT_EQ(r.structure_builds, 1);
}

}  // namespace
}  // namespace dercoord
