// The three-phase coordination model (lindist3flow_model.hpp) solved by Ipopt against the
// independent CVXPY + Clarabel implementation (tests/python/reference_lindist3flow.py): the
// expected objectives and set-points below are that reference's on the same cases
// (tests/python/coordination_cases.py: reactive_only_3ph, infeasible_one_phase; and
// tests/data/cases/three_bus_unbalanced with v_min 1.012 pu, without its VUF limit), to 1e-6
// relative and 1e-3 kW (measured: 8.5e-9, 1.3e-9, 4.3e-7 relative).
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "dercoord/case_io.hpp"
#include "dercoord/cost_terms.hpp"
#include "dercoord/ipopt_socp.hpp"
#include "dercoord/lindist3flow_model.hpp"

namespace dercoord {
namespace {

/// A 0.4 kV cable with coupled phases (Z0 = 4 Z1), as coordination_cases._two_bus_3ph.
std::string two_bus_line(double i_max_a) {
  return R"("lines": [{"id": 10, "from_node": 0, "to_node": 1, "r_ohm": 0.02, "x_ohm": 0.08,
      "i_max_a": )" + std::to_string(i_max_a) + R"(, "r0_ohm": 0.08, "x0_ohm": 0.32}],)";
}

std::string two_bus(double i_max_a, const std::string& households, const std::string& limits) {
  return std::string(R"({"format": "dercoord-case", "version": 1, "phase_model": "unbalanced",
    "nodes": [{"id": 0, "vn_kv": 0.4}, {"id": 1, "vn_kv": 0.4}],
    "slack": {"node": 0, "vm_pu": 1.0}, )") + two_bus_line(i_max_a) +
         R"( "households": [)" + households + "]" + limits + "}";
}

struct Solved {
  Case c;
  SocpSolution sol;
  Lin3Structure s;
};

Solved solve(const Case& c) {
  Solved out;
  out.c = c;
  const Network net = Network::build(out.c.network);
  const PhaseNetwork pnet(net);
  out.s = build_lin3_structure(pnet, out.c);
  const auto costs = household_costs(out.c.households, out.c.costs, out.c.step);
  const QcqpStepData d = build_lin3_step_data(out.s, pnet, out.c, costs,
                                              lin3_limits_from(pnet, out.c.limits), 1e5);
  IpoptSettings st;
  st.tol = 1e-10;
  out.sol = solve_socp(out.s, d, st);
  return out;
}

TEST(LinDist3Flow, ReactiveOnlyMatchesTheReference) {
  std::string hh;
  for (int k = 1; k <= 3; ++k) {
    hh += R"({"id": )" + std::to_string(k) + R"(, "node": 1, "phase": "a", "p_load_kw": 12.0,
      "ev": {"s_kva": 3.68, "p_sched_kw": 3.0, "soc": 0.0, "pf_min": 0.9}},)";
  }
  hh += R"({"id": 4, "node": 1, "phase": "b", "p_load_kw": 5.0})";
  const Solved r = solve(parse_case(two_bus(1000.0, hh, R"(, "limits": {"v_min_pu": 0.95})")));
  ASSERT_EQ(r.sol.status, SolveStatus::Solved);
  const double ref_obj = 0.0463875000198249;
  EXPECT_NEAR(r.sol.objective_eur_per_h, ref_obj, 1e-6 * ref_obj);
  const auto sp = setpoints_from(r.s.households, r.c.households, r.sol.point.x);
  for (int k = 0; k < 3; ++k) {
    EXPECT_NEAR(sp[k].p_ev_kw, 3.0, 1e-3);
    EXPECT_NEAR(sp[k].q_ev_kvar, 0.7216876869850261, 1e-3);
  }
  // the model's own voltages at node 1 (phases a, b, c), the reference's to 1e-6 pu
  const Network net = Network::build(r.c.network);
  const RowMatrixXd vm = lin3_vm_pu(r.s, PhaseNetwork(net), r.sol.point.x);
  const double ref_vm[3] = {0.9666307450682576, 1.0603994929382468, 0.9540299299545506};
  for (int p = 0; p < 3; ++p) EXPECT_NEAR(vm(1, p), ref_vm[p], 1e-6);
}

TEST(LinDist3Flow, InfeasibleMatchesTheReference) {
  const std::string hh = R"({"id": 1, "node": 1, "phase": "a", "p_load_kw": 40.0,
      "ev": {"p_sched_kw": 3.68, "soc": 0.0}, "hp": {"p_max_kw": 4.0, "p_set_kw": 2.0}},
      {"id": 2, "node": 1, "phase": "b", "p_load_kw": 3.0})";
  const Solved r = solve(parse_case(two_bus(100.0, hh, "")));
  ASSERT_EQ(r.sol.status, SolveStatus::Solved);
  const double ref_obj = 7085742.623081099;
  EXPECT_NEAR(r.sol.objective_eur_per_h, ref_obj, 1e-6 * ref_obj);
  const auto sp = setpoints_from(r.s.households, r.c.households, r.sol.point.x);
  EXPECT_NEAR(sp[0].p_ev_kw, 0.0, 1e-3);
  EXPECT_NEAR(sp[0].p_hp_kw, 0.0, 1e-3);
  // only phase a's current limit is unmet
  EXPECT_GT(r.sol.point.x[r.s.var_s_l[0]], 1.0);
  EXPECT_LT(r.sol.point.x[r.s.var_s_l[1]], 1e-7);
  EXPECT_LT(r.sol.point.x[r.s.var_s_l[2]], 1e-7);
}

Case three_bus_unbalanced() {
  return read_case_file(std::string(DERCOORD_TEST_DATA_DIR) +
                        "/cases/three_bus_unbalanced/case.json");
}

// A Dyn5 transformer with zero-sequence data, a line by sequence data and one by phase-frame
// data with b_abc_us, a three-phase PV, single-phase EV and HP; v_min 1.012 pu binds (the EV
// is curtailed and lifts the voltage with reactive power). The reference's objective and
// set-points (v_min set the same way, vuf_max_percent removed).
TEST(LinDist3Flow, ThreeBusUnbalancedMatchesTheReference) {
  Case c = three_bus_unbalanced();
  c.limits.vuf_max_percent.reset();
  c.limits.v_min_pu = 1.012;
  const Solved r = solve(c);
  ASSERT_EQ(r.sol.status, SolveStatus::Solved);
  const double ref_obj = 0.01552129847276627;
  EXPECT_NEAR(r.sol.objective_eur_per_h, ref_obj, 1e-6 * ref_obj);
  const auto sp = setpoints_from(r.s.households, r.c.households, r.sol.point.x);
  EXPECT_NEAR(sp[0].p_ev_kw, 6.398501, 1e-3);
  EXPECT_NEAR(sp[0].q_ev_kvar, 3.098935, 1e-3);
  EXPECT_NEAR(sp[0].p_pv_kw, 3.2, 1e-3);
  EXPECT_NEAR(sp[0].q_pv_kvar, 1.549831, 1e-3);
  EXPECT_NEAR(sp[1].p_hp_kw, 2.482801, 1e-3);
}

// The case's own limits with vuf_max_percent 0.15 (the schedules leave 0.33 % at node 4): the
// linearised VUF row binds, the heat pump on phase c takes more and the PV's reactive power
// turns round. The reference's objective and set-points. (Model agreement only: in the exact
// power flow that optimum has 0.49 %, the row sees magnitudes only; docs/coordination.md.)
TEST(LinDist3Flow, VufLimitMatchesTheReference) {
  Case c = three_bus_unbalanced();
  c.limits.vuf_max_percent = 0.15;
  const Solved r = solve(c);
  ASSERT_EQ(r.sol.status, SolveStatus::Solved);
  const double ref_obj = 0.01723932085598654;
  EXPECT_NEAR(r.sol.objective_eur_per_h, ref_obj, 1e-6 * ref_obj);
  const auto sp = setpoints_from(r.s.households, r.c.households, r.sol.point.x);
  EXPECT_NEAR(sp[0].p_ev_kw, 6.66, 1e-3);
  EXPECT_NEAR(sp[0].q_ev_kvar, 3.225585, 1e-3);
  EXPECT_NEAR(sp[0].q_pv_kvar, -1.006475, 1e-3);
  EXPECT_NEAR(sp[1].p_hp_kw, 2.923852, 1e-3);
}

// The model's state at fixed injections (no optimisation), which the bias correction reads,
// against the reference's direct solve of the same square linear system
// (reference_lindist3flow.linear_voltages, three_bus_unbalanced at its schedules; 1e-9 pu).
TEST(LinDist3Flow, StateAtTheSchedulesMatchesTheReferencesLinearSolve) {
  const Case c = read_case_file(std::string(DERCOORD_TEST_DATA_DIR) + "/cases/three_bus_unbalanced/case.json");
  const Network net = Network::build(c.network);
  const PhaseNetwork pnet(net);
  const Lin3Structure s = build_lin3_structure(pnet, c);
  std::vector<HouseholdSetpoint> sched;
  for (const Household& h : c.households) sched.push_back(scheduled_setpoint(h));
  const Lin3State st = lin3_state_at(s, pnet, c, sched);
  const double expected[4][3] = {{1.02, 1.02, 1.02},
                                 {1.019336464046162, 1.018880628418606, 1.018898565229273},
                                 {1.017983915016951, 1.005218998004036, 1.016390028518816},
                                 {1.017784179525008, 1.00473592497755, 1.009960061817974}};
  for (Index pos = 0; pos < net.n_nodes(); ++pos) {
    const Index i = net.internal_of_node()[pos];
    for (int p = 0; p < 3; ++p) EXPECT_NEAR(std::sqrt(st.w[3 * i + p]), expected[pos][p], 1e-9);
  }
}

}  // namespace
}  // namespace dercoord
