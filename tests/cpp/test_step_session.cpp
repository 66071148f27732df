// StepSession: the same step as run_step, with the model structure built once per device
// layout and exactly one power flow per solve plus one at the schedules.
#include <gtest/gtest.h>

#include <cmath>

#include "coordination_fixtures.hpp"
#include "dercoord/errors.hpp"
#include "dercoord/step_io.hpp"
#include "dercoord/step_session.hpp"

namespace dercoord {
namespace {

using namespace dercoord::testing;

StepInputs inputs_of(const Case& c) {
  const Eigen::Index n = static_cast<Eigen::Index>(c.households.size());
  StepInputs in;
  for (VectorXd* v : {&in.p_load_kw, &in.q_load_kvar, &in.pv_p_fore_kw, &in.ev_p_sched_kw,
                      &in.ev_soc, &in.hp_p_set_kw, &in.hp_temp_dev_degc}) {
    *v = VectorXd::Zero(n);
  }
  for (Eigen::Index k = 0; k < n; ++k) {
    const Household& h = c.households[static_cast<std::size_t>(k)];
    in.p_load_kw[k] = h.p_load_kw;
    in.q_load_kvar[k] = h.q_load_kvar;
    if (h.pv) in.pv_p_fore_kw[k] = h.pv->p_fore_kw;
    if (h.ev) {
      in.ev_p_sched_kw[k] = h.ev->p_sched_kw;
      in.ev_soc[k] = h.ev->soc;
    }
    if (h.hp) {
      in.hp_p_set_kw[k] = h.hp->p_set_kw;
      in.hp_temp_dev_degc[k] = h.hp->temp_dev_degc;
    }
  }
  in.step = c.step;
  return in;
}

/// Over-voltage from PV on the branched grid (needs re-check rounds), plus an EV and a heat
/// pump per household so that layouts can change.
Case mixed_case() {
  Case c = pv_over_voltage_case();
  for (Household& h : c.households) {
    h.ev = ev(0.0, 0.3);
    h.hp = hp(0.05, 0.2, -1.0);
  }
  return c;
}

/// The case `c` with a step's inputs written into its households.
Case case_with(const Case& c, const StepInputs& in) {
  Case out = c;
  apply_step_inputs(in, out.households);
  return out;
}

void expect_same_step(const StepResult& a, const StepResult& b) {
  ASSERT_EQ(a.coordinated, b.coordinated);
  EXPECT_EQ(a.coordination.status, b.coordination.status);
  EXPECT_EQ(a.coordination.iterations, b.coordination.iterations);
  EXPECT_EQ(a.coordination.rounds.size(), b.coordination.rounds.size());
  EXPECT_EQ(a.coordination.objective.total_eur_per_h, b.coordination.objective.total_eur_per_h);
  ASSERT_EQ(a.setpoints.size(), b.setpoints.size());
  for (std::size_t k = 0; k < a.setpoints.size(); ++k) {
    EXPECT_EQ(a.setpoints[k].p_pv_kw, b.setpoints[k].p_pv_kw);
    EXPECT_EQ(a.setpoints[k].q_pv_kvar, b.setpoints[k].q_pv_kvar);
    EXPECT_EQ(a.setpoints[k].p_hp_kw, b.setpoints[k].p_hp_kw);
  }
  EXPECT_EQ(a.power_flow_after.vm_pu, b.power_flow_after.vm_pu);
}

TEST(StepSession, EqualsRunStepBitForBit) {
  const Case c = mixed_case();
  const Network net = Network::build(c.network);
  const StepResult one_off = run_step(net, c);
  StepSession session(Network::build(c.network), c);
  const StepResult stepped = session.step(inputs_of(c));
  ASSERT_TRUE(one_off.coordinated);
  ASSERT_GT(one_off.coordination.rounds.size(), 1u);  // re-check rounds ran
  expect_same_step(one_off, stepped);
  EXPECT_EQ(one_off.structure_builds, 1);
}

TEST(StepSession, OnePowerFlowPerSolvePlusOneAndOneBuildPerLayout) {
  const Case c = mixed_case();
  StepSession session(Network::build(c.network), c);
  StepInputs in = inputs_of(c);

  const StepResult first = session.step(in);
  ASSERT_TRUE(first.coordinated);
  EXPECT_EQ(first.power_flow_solves, 1 + static_cast<int>(first.coordination.rounds.size()));
  EXPECT_EQ(first.structure_builds, 1);

  in.pv_p_fore_kw *= 0.99;  // same layout, other numbers
  const StepResult second = session.step(in);
  ASSERT_TRUE(second.coordinated);
  EXPECT_EQ(second.power_flow_solves, 1 + static_cast<int>(second.coordination.rounds.size()));
  EXPECT_EQ(second.structure_builds, 0);

  in.ev_p_sched_kw.setConstant(0.05);  // every EV starts charging: a new layout
  const StepResult third = session.step(in);
  ASSERT_TRUE(third.coordinated);
  EXPECT_EQ(third.structure_builds, 1);
  EXPECT_EQ(session.structure_builds(), 2);

  in.pv_p_fore_kw.setZero();  // night: no violation, one power flow, nothing built
  in.ev_p_sched_kw.setZero();
  const StepResult quiet = session.step(in);
  EXPECT_FALSE(quiet.coordinated);
  EXPECT_EQ(quiet.power_flow_solves, 1);
  EXPECT_EQ(quiet.structure_builds, 0);
}

TEST(StepSession, KeptStructureGivesTheSameStepAsAFreshOne) {
  const Case c = mixed_case();
  StepSession session(Network::build(c.network), c);
  StepInputs in = inputs_of(c);
  session.step(in);
  in.pv_p_fore_kw *= 0.98;
  const StepResult kept = session.step(in);
  expect_same_step(run_step(Network::build(c.network), case_with(c, in)), kept);
}

TEST(StepSession, WarmStartFromTheLastStepIsUsed) {
  const Case c = mixed_case();
  StepSession session(Network::build(c.network), c);
  session.set_warm_start_from_last(true);
  StepInputs in = inputs_of(c);
  const StepResult cold = session.step(in);
  EXPECT_EQ(cold.warm_start, "none");
  ASSERT_FALSE(session.last_solver_point().empty());
  in.pv_p_fore_kw *= 0.99;
  const StepResult warm = session.step(in);
  EXPECT_EQ(warm.warm_start, "used");
  EXPECT_TRUE(warm.coordination.rounds.front().warm_started);
}

/// The optimum of `a` within Ipopt's tolerance of `b`'s (same rounds, same statuses).
void expect_same_optimum(const StepResult& a, const StepResult& b) {
  ASSERT_TRUE(a.coordinated && b.coordinated);
  EXPECT_EQ(a.coordination.status, SolveStatus::Solved);
  EXPECT_EQ(b.coordination.status, SolveStatus::Solved);
  EXPECT_EQ(a.coordination.rounds.size(), b.coordination.rounds.size());
  const double objective = b.coordination.objective.total_eur_per_h;
  EXPECT_NEAR(a.coordination.objective.total_eur_per_h, objective, 1e-7 * std::abs(objective));
  ASSERT_EQ(a.setpoints.size(), b.setpoints.size());
  for (std::size_t k = 0; k < a.setpoints.size(); ++k) {
    EXPECT_NEAR(a.setpoints[k].p_pv_kw, b.setpoints[k].p_pv_kw, 1e-5);
    EXPECT_NEAR(a.setpoints[k].q_pv_kvar, b.setpoints[k].q_pv_kvar, 1e-5);
    EXPECT_NEAR(a.setpoints[k].p_ev_kw, b.setpoints[k].p_ev_kw, 1e-5);
    EXPECT_NEAR(a.setpoints[k].p_hp_kw, b.setpoints[k].p_hp_kw, 1e-5);
  }
}

/// run_step on the case with `in`, from the solver point `warm`: what the session's step does,
/// with a new Ipopt application.
StepResult fresh_step_from(const Case& c, const StepInputs& in, const PrimalDualPoint& warm) {
  StepOptions opt;
  opt.warm_start = warm;
  return run_step(Network::build(c.network), case_with(c, in), opt);
}

TEST(StepSession, AWarmSessionReusesItsIpoptApplicationAndReachesTheSameOptimum) {
  const Case c = mixed_case();
  StepSession session(Network::build(c.network), c);
  session.set_warm_start_from_last(true);
  StepInputs in = inputs_of(c);
  const StepResult first = session.step(in);
  ASSERT_TRUE(first.coordinated);
  ASSERT_GT(first.coordination.rounds.size(), 1u);
  // The re-check rounds change bounds, not the sparsity: each reuses the round before's.
  EXPECT_EQ(session.solver_reuses(), static_cast<int>(first.coordination.rounds.size()) - 1);

  in.pv_p_fore_kw *= 0.99;  // same layout, other numbers
  const PrimalDualPoint after_first = session.last_solver_point();
  const int reuses_before = session.solver_reuses();
  const StepResult second = session.step(in);
  EXPECT_EQ(session.solver_reuses() - reuses_before,
            static_cast<int>(second.coordination.rounds.size()));
  expect_same_optimum(second, fresh_step_from(c, in, after_first));

  in.ev_p_sched_kw.setConstant(0.05);  // every EV starts charging: a new sparsity
  const PrimalDualPoint after_second = session.last_solver_point();
  const int reuses_before_layout = session.solver_reuses();
  const StepResult third = session.step(in);
  EXPECT_EQ(session.solver_reuses() - reuses_before_layout,
            static_cast<int>(third.coordination.rounds.size()) - 1);
  expect_same_optimum(third, fresh_step_from(c, in, after_second));
}

TEST(StepSession, WithoutWarmStartsNoIpoptApplicationIsKept) {
  const Case c = mixed_case();
  StepSession session(Network::build(c.network), c);
  StepInputs in = inputs_of(c);
  session.step(in);
  in.pv_p_fore_kw *= 0.99;
  session.step(in);
  EXPECT_EQ(session.solver_reuses(), 0);
}

TEST(StepSession, WithoutControlTheSchedulesStand) {
  const Case c = mixed_case();
  StepSession session(Network::build(c.network), c);
  StepOptions opt;
  opt.control = false;
  const StepResult r = session.step(inputs_of(c), opt);
  EXPECT_FALSE(r.coordinated);
  EXPECT_FALSE(r.before.violations.empty());
  EXPECT_EQ(r.after.violations.size(), r.before.violations.size());
  EXPECT_EQ(r.power_flow_solves, 1);
}

TEST(StepSession, BadInputsNameTheFieldAndLeaveTheSessionUnchanged) {
  const Case c = mixed_case();
  StepSession session(Network::build(c.network), c);
  StepInputs in = inputs_of(c);
  in.ev_soc.resize(3);
  try {
    session.step(in);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.path(), "step_inputs.ev_soc");
  }
  in = inputs_of(c);
  in.pv_p_fore_kw[2] = 9.0;  // above the 4.5 kVA inverter
  try {
    session.step(in);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.path(), "households[2].pv.p_fore_kw");
  }
  EXPECT_EQ(session.current_case().households[2].pv->p_fore_kw, c.households[2].pv->p_fore_kw);
  expect_same_step(run_step(Network::build(c.network), c), session.step());
}

TEST(StepSession, APointOfTheConvexConeFormSurvivesItsFile) {
  // Its cone rows carry the last key kind; the solver-point reader must know every kind.
  Case c = mixed_case();
  StepSession session(Network::build(c.network), c);
  StepOptions opt;
  opt.coordination.cone_form = ConeForm::QuadraticOverLinear;
  const StepResult r = session.step(inputs_of(c), opt);
  ASSERT_FALSE(r.coordination.solver_point.empty());
  const PrimalDualPoint back =
      solver_point_from_json(solver_point_to_json(r.coordination.solver_point));
  EXPECT_EQ(back.row_keys, r.coordination.solver_point.row_keys);
}

}  // namespace
}  // namespace dercoord
