// Newton-Raphson (KLU) against hand-computed feeders, the sweep, and an independent nodal
// Gauss-Seidel on a meshed ring; the method choice, its fallback and the meshed refusals.
#include <gtest/gtest.h>

#include <cmath>
#include <complex>

#include "dercoord/errors.hpp"
#include "dercoord/newton_power_flow.hpp"
#include "dercoord/power_flow.hpp"
#include "network_fixtures.hpp"

using namespace dercoord;
using test::vec;

namespace {

/// Every number of two results, to `tol` (kW, A, %, deg and pu alike: all are O(1..1000)).
void expect_same_result(const PowerFlowResult& a, const PowerFlowResult& b, double tol) {
  ASSERT_TRUE(a.converged());
  ASSERT_TRUE(b.converged());
  EXPECT_LE((a.vm_pu - b.vm_pu).cwiseAbs().maxCoeff(), tol);
  EXPECT_LE((a.va_deg - b.va_deg).cwiseAbs().maxCoeff(), tol);
  for (const auto member : {&PowerFlowResult::i_from_a, &PowerFlowResult::i_to_a,
                            &PowerFlowResult::loading_percent, &PowerFlowResult::p_from_kw,
                            &PowerFlowResult::q_from_kvar, &PowerFlowResult::p_to_kw,
                            &PowerFlowResult::q_to_kvar})
    EXPECT_LE(((a.*member) - (b.*member)).cwiseAbs().maxCoeff(), tol);
  EXPECT_NEAR(a.losses_kw, b.losses_kw, tol);
  EXPECT_NEAR(a.losses_kvar, b.losses_kvar, tol);
  EXPECT_NEAR(a.p_slack_kw, b.p_slack_kw, tol);
  EXPECT_NEAR(a.q_slack_kvar, b.q_slack_kvar, tol);
}

/// 0.4 kV ring: slack 0 -- line 10 -- 1 -- line 11 -- 2 -- line 12 -- slack, with reactance
/// and shunts; line 11 closes the loop in breadth-first order.
NetworkData ring() {
  NetworkData d;
  d.nodes = {{0, 0.4, ""}, {1, 0.4, ""}, {2, 0.4, ""}};
  d.lines = {{10, 0, 1, 0.05, 0.02, 0.0, 30.0, 200.0, ""},
             {11, 1, 2, 0.08, 0.03, 0.0, 20.0, 150.0, ""},
             {12, 2, 0, 0.12, 0.04, 1.0, 40.0, 150.0, ""}};
  d.slack = {0, 1.01, 5.0};
  return d;
}

/// Independent nodal solution of a lines-only network: Ybus built here from the ohm values
/// (half the shunt at each end), then Gauss-Seidel on V_i = (conj(S_i / V_i) - sum Y_ij V_j) / Y_ii.
std::vector<Complex> gauss_seidel(const NetworkData& d, const VectorXd& p_kw, const VectorXd& q_kvar) {
  const std::size_t n = d.nodes.size();
  std::vector<std::vector<Complex>> y(n, std::vector<Complex>(n, 0.0));
  auto pos = [&](Id id) {
    for (std::size_t i = 0; i < n; ++i)
      if (d.nodes[i].id == id) return i;
    return n;
  };
  for (const Line& l : d.lines) {
    const double z_base = d.nodes[pos(l.from_node)].vn_kv * d.nodes[pos(l.from_node)].vn_kv;
    const Complex ys = z_base / Complex(l.r_ohm, l.x_ohm);
    const Complex yh = 0.5 * Complex(l.g_us, l.b_us) * 1e-6 * z_base;
    const std::size_t a = pos(l.from_node), b = pos(l.to_node);
    y[a][a] += ys + yh;
    y[b][b] += ys + yh;
    y[a][b] -= ys;
    y[b][a] -= ys;
  }
  const std::size_t slack = pos(d.slack.node);
  std::vector<Complex> v(n, std::polar(d.slack.vm_pu, d.slack.va_deg * M_PI / 180.0));
  for (int sweep = 0; sweep < 20000; ++sweep) {
    for (std::size_t i = 0; i < n; ++i) {
      if (i == slack) continue;
      Complex sum = 0.0;
      for (std::size_t j = 0; j < n; ++j)
        if (j != i) sum += y[i][j] * v[j];
      const Complex s(p_kw[i] * 1e-3, q_kvar[i] * 1e-3);
      v[i] = (std::conj(s / v[i]) - sum) / y[i][i];
    }
  }
  return v;
}

/// Two-bus resistive feeder with z p = zp (z = 0.625 pu): the nose of its PV curve is 0.25.
VectorXd two_bus_load_kw(double zp) { return vec({0.0, -zp / 0.625 * 1000.0}); }

PowerFlowOptions with_method(PowerFlowMethod m) {
  PowerFlowOptions opt;
  opt.method = m;
  return opt;
}

}  // namespace

TEST(Newton, TwoBusMatchesTheQuadraticFormulaAndTheSweep) {
  const Network net = Network::build(test::two_bus());
  const PowerFlowResult r = solve_power_flow_newton(net, vec({0.0, -10.0}), vec({0.0, 0.0}));
  ASSERT_TRUE(r.converged());
  const double zp = 0.625 * 0.01;
  EXPECT_NEAR(r.vm_pu[1], (1.0 + std::sqrt(1.0 - 4.0 * zp)) / 2.0, 1e-12);
  EXPECT_EQ(r.method_used, PowerFlowMethod::Newton);
  expect_same_result(r, solve_power_flow(net, vec({0.0, -10.0}), vec({0.0, 0.0})), 1e-9);
}

TEST(Newton, ThreeBusAndTransformerFeedersEqualTheSweep) {
  const Network three = Network::build(test::three_bus());
  const VectorXd p3 = vec({0.0, -20.0, -15.0}), q3 = vec({0.0, -5.0, 3.0});
  expect_same_result(solve_power_flow_newton(three, p3, q3), solve_power_flow(three, p3, q3), 1e-9);

  // Dyn5 (-150 deg on the LV side), off-nominal tap, magnetising branch, load on the slack.
  NetworkData d = test::transformer_feeder();
  d.transformers[0].tap_ratio = 1.025;
  const Network tr = Network::build(d);
  const VectorXd p = vec({-3.0, -150.0}), q = vec({0.0, -40.0});
  const PowerFlowResult newton = solve_power_flow_newton(tr, p, q);
  expect_same_result(newton, solve_power_flow(tr, p, q), 1e-9);
  EXPECT_NEAR(newton.va_deg[1], -150.0, 5.0);  // unwrapped like the sweep's
}

TEST(Newton, MeshedRingMatchesAnIndependentGaussSeidel) {
  const NetworkData d = ring();
  const Network net = Network::build(d, Topology::AllowMeshed);
  ASSERT_FALSE(net.is_radial());
  EXPECT_EQ(net.n_loops(), 1);
  const VectorXd p = vec({0.0, -40.0, -25.0}), q = vec({0.0, -10.0, 5.0});
  const PowerFlowResult r = solve_power_flow_newton(net, p, q);
  ASSERT_TRUE(r.converged());
  const std::vector<Complex> v = gauss_seidel(d, p, q);
  for (Index i = 0; i < 3; ++i) {
    EXPECT_NEAR(r.vm_pu[i], std::abs(v[i]), 1e-9) << i;
    EXPECT_NEAR(r.va_deg[i], std::arg(v[i]) * 180.0 / M_PI, 1e-7) << i;
  }
  // Power balance: what the slack supplies = the loads + the losses.
  EXPECT_NEAR(r.p_slack_kw, 65.0 + r.losses_kw, 1e-9);
  EXPECT_NEAR(r.q_slack_kvar, 5.0 + r.losses_kvar, 1e-9);
  // Branches in the element's own orientation: line 12 runs from node 2 to the slack.
  EXPECT_LT(r.p_from_kw[2], 0.0);
}

TEST(Newton, ParallelTransformersEqualOneOfTheirCombinedRating) {
  // Two identical 200 kVA units in parallel (a meshed network) are exactly one 400 kVA unit:
  // vk, vkr on their own rating halve the impedance, pfe and i0 add up.
  NetworkData single = test::transformer_feeder();
  NetworkData twin = single;
  Transformer half = single.transformers[0];
  half.sn_kva = 200.0;
  half.pfe_kw = 0.6;
  twin.transformers = {half, half};
  twin.transformers[1].id = 2;
  const Network a = Network::build(single), b = Network::build(twin, Topology::AllowMeshed);
  ASSERT_FALSE(b.is_radial());
  const VectorXd p = vec({0.0, -250.0}), q = vec({0.0, -60.0});
  const PowerFlowResult one = solve_power_flow(a, p, q), two = solve_power_flow_newton(b, p, q);
  ASSERT_TRUE(two.converged());
  EXPECT_NEAR(one.vm_pu[1], two.vm_pu[1], 1e-9);
  EXPECT_NEAR(one.va_deg[1], two.va_deg[1], 1e-7);
  EXPECT_NEAR(one.losses_kw, two.losses_kw, 1e-9);
  EXPECT_NEAR(one.i_to_a[0], 2.0 * two.i_to_a[1], 1e-7);
  EXPECT_NEAR(one.loading_percent[0], two.loading_percent[0], 1e-7);
}

TEST(Newton, BatchAnalysesOnceAndEqualsSingleSolves) {
  const Network net = Network::build(ring(), Topology::AllowMeshed);
  RowMatrixXd p(4, 3), q(4, 3);
  p << 0, -40, -25, 0, -10, -5, 0, -60, -30, 0, 20, -5;
  q << 0, -10, 5, 0, -2, 0, 0, -15, -5, 0, 0, 0;
  const PowerFlowBatchResult batch = solve_power_flow_batch_newton(net, p, q);
  EXPECT_EQ(batch.n_not_converged, 0);
  for (Eigen::Index t = 0; t < 4; ++t) {
    const PowerFlowResult single = solve_power_flow_newton(net, p.row(t).transpose(), q.row(t).transpose());
    EXPECT_LE((batch.vm_pu.row(t).transpose() - single.vm_pu).cwiseAbs().maxCoeff(), 1e-10);
    EXPECT_LE((batch.loading_percent.row(t).transpose() - single.loading_percent).cwiseAbs().maxCoeff(), 1e-8);
    EXPECT_NEAR(batch.losses_kw[t], single.losses_kw, 1e-9);
    EXPECT_NEAR(batch.p_slack_kw[t], single.p_slack_kw, 1e-9);
  }
  // The solver object: one symbolic analysis, then numeric work only.
  NewtonSolver solver(net);
  VectorXc v = solver.flat_start_pu(), s(3);
  for (int t = 0; t < 4; ++t) {
    for (Index k = 0; k < 3; ++k)
      s[k] = Complex(p(t, net.order()[k]), q(t, net.order()[k])) * 1e-3;
    ASSERT_TRUE(solver.solve(s, v, PowerFlowOptions{}).status == PowerFlowStatus::Converged);
  }
  EXPECT_EQ(solver.n_symbolic(), 1);
  EXPECT_GE(solver.n_refactor(), 4);
}

TEST(Newton, AutoPicksTheSweepOnRadialAndNewtonOnMeshedNetworks) {
  const Network radial = Network::build(test::three_bus());
  const PowerFlowResult r = solve_power_flow_auto(radial, vec({0, -20, -15}), vec({0, 0, 0}));
  EXPECT_EQ(r.method_used, PowerFlowMethod::Sweep);
  EXPECT_EQ(r.method_reason, "auto: sweep, the network is radial");
  const Network meshed = Network::build(ring(), Topology::AllowMeshed);
  const PowerFlowResult m = solve_power_flow_auto(meshed, vec({0, -20, -15}), vec({0, 0, 0}));
  EXPECT_TRUE(m.converged());
  EXPECT_EQ(m.method_used, PowerFlowMethod::Newton);
  EXPECT_EQ(m.method_reason, "auto: newton, the network is meshed (1 loop)");
}

TEST(Newton, AutoFallsBackToNewtonWhenTheSweepDoesNotConverge) {
  // zp = 0.249, just below the nose: the sweep contracts by zp / V^2 = 0.88 per iteration and
  // needs ~190 to reach 1e-10; Newton converges quadratically.
  const Network net = Network::build(test::two_bus());
  const VectorXd p = two_bus_load_kw(0.249), q = vec({0.0, 0.0});
  EXPECT_EQ(solve_power_flow(net, p, q).status, PowerFlowStatus::IterationLimit);
  const PowerFlowResult r = solve_power_flow_auto(net, p, q);
  ASSERT_TRUE(r.converged());
  EXPECT_EQ(r.method_used, PowerFlowMethod::Newton);
  EXPECT_EQ(r.method_reason,
            "auto: newton, the sweep did not converge (iteration_limit after 100 iterations)");
  EXPECT_LT(r.iterations, 15);
  EXPECT_NEAR(r.vm_pu[1], (1.0 + std::sqrt(1.0 - 4.0 * 0.249)) / 2.0, 1e-9);

  // The batch falls back step by step.
  RowMatrixXd pb(2, 2), qb = RowMatrixXd::Zero(2, 2);
  pb.row(0) = two_bus_load_kw(0.01).transpose();
  pb.row(1) = p.transpose();
  const PowerFlowBatchResult b = solve_power_flow_batch_auto(net, pb, qb);
  EXPECT_EQ(b.n_not_converged, 0);
  EXPECT_EQ(b.n_fallbacks, 1);
  EXPECT_EQ(b.method_used[0], PowerFlowMethod::Sweep);
  EXPECT_EQ(b.method_used[1], PowerFlowMethod::Newton);
  EXPECT_NEAR(b.vm_pu(1, 1), r.vm_pu[1], 1e-12);
}

TEST(Newton, BeyondTheNoseBothEnginesReportNotConvergedWithIterations) {
  const Network net = Network::build(test::two_bus());
  const PowerFlowResult r = solve_power_flow_auto(net, two_bus_load_kw(0.3), vec({0.0, 0.0}));
  EXPECT_FALSE(r.converged());
  EXPECT_EQ(r.method_used, PowerFlowMethod::Newton);
  EXPECT_GT(r.iterations, 0);
  EXPECT_NE(r.method_reason.find("the sweep did not converge ("), std::string::npos) << r.method_reason;
  EXPECT_NE(r.method_reason.find("newton did not converge either ("), std::string::npos)
      << r.method_reason;
}

TEST(Newton, VerifyReportsTheLargestDifferenceOfTheEngines) {
  const Network net = Network::build(test::transformer_feeder());
  PowerFlowOptions opt;
  opt.verify = true;
  const PowerFlowResult r = solve_power_flow_auto(net, vec({0.0, -150.0}), vec({0.0, -40.0}), opt);
  ASSERT_TRUE(r.converged());
  EXPECT_LT(r.verify_max_dv_pu, 1e-9);
  EXPECT_NE(r.method_reason.find("; verify: newton agrees within max |dV|"), std::string::npos)
      << r.method_reason;
  const Network meshed = Network::build(ring(), Topology::AllowMeshed);
  const PowerFlowResult m = solve_power_flow_auto(meshed, vec({0, -20, -15}), vec({0, 0, 0}), opt);
  EXPECT_TRUE(std::isnan(m.verify_max_dv_pu));
  EXPECT_NE(m.method_reason.find("verify: skipped"), std::string::npos);

  RowMatrixXd p(2, 2), q = RowMatrixXd::Zero(2, 2);
  p << 0.0, -150.0, 0.0, -90.0;
  const PowerFlowBatchResult b = solve_power_flow_batch_auto(net, p, q, opt);
  EXPECT_LT(b.verify_max_dv_pu.maxCoeff(), 1e-9);
}

TEST(Newton, SweepAndCoordinationRefuseAMeshedNetworkNamingABranchOnTheLoop) {
  const Network net = Network::build(ring(), Topology::AllowMeshed);
  EXPECT_EQ(net.loop_branch(), "lines[1] (id 11)");
  try {
    solve_power_flow_auto(net, vec({0, -20, -15}), vec({0, 0, 0}), with_method(PowerFlowMethod::Sweep));
    FAIL() << "no TopologyError";
  } catch (const TopologyError& e) {
    EXPECT_EQ(e.element(), "lines[1] (id 11)");
    EXPECT_STREQ(e.what(),
                 "lines[1] (id 11): is on a loop; the backward-forward sweep (power-flow method "
                 "\"sweep\") needs a radial network and this one has 1 loop (opening this branch "
                 "would make it radial)");
  }
  try {
    net.require_radial("the coordination model (its branch-flow SOCP is exact only on radial networks)");
    FAIL() << "no TopologyError";
  } catch (const TopologyError& e) {
    EXPECT_NE(std::string(e.what()).find("the coordination model"), std::string::npos);
  }
  EXPECT_NO_THROW(Network::build(test::three_bus()).require_radial("anything"));
}

TEST(Newton, MeshedOptInKeepsRadialNetworksAndErrorsUnchanged) {
  // Radial under AllowMeshed: the same breadth-first branches as RadialOnly.
  const Network a = Network::build(test::three_bus()), b = Network::build(test::three_bus(), Topology::AllowMeshed);
  ASSERT_TRUE(b.is_radial());
  ASSERT_EQ(a.n_branches(), b.n_branches());
  for (Index k = 0; k < a.n_branches(); ++k) {
    EXPECT_EQ(a.branches()[k].from, b.branches()[k].from);
    EXPECT_EQ(a.branches()[k].to, b.branches()[k].to);
  }
  // RadialOnly still rejects the loop with the sweep-era message; islands stay errors.
  try {
    Network::build(ring());
    FAIL();
  } catch (const TopologyError& e) {
    EXPECT_NE(std::string(e.what()).find("lines[1] (id 11): closes a loop"), std::string::npos);
  }
  NetworkData island = ring();
  island.nodes.push_back({7, 0.4, ""});
  EXPECT_THROW(Network::build(island, Topology::AllowMeshed), TopologyError);
  // Parallel lines are a loop of their own.
  NetworkData parallel = test::two_bus();
  parallel.lines.push_back(parallel.lines[0]);
  parallel.lines[1].id = 11;
  const Network pn = Network::build(parallel, Topology::AllowMeshed);
  EXPECT_EQ(pn.loop_branch(), "lines[1] (id 11)");
  const PowerFlowResult r = solve_power_flow_newton(pn, vec({0.0, -10.0}), vec({0.0, 0.0}));
  const double zp = 0.3125 * 0.01;  // two 0.625 pu lines in parallel
  EXPECT_NEAR(r.vm_pu[1], (1.0 + std::sqrt(1.0 - 4.0 * zp)) / 2.0, 1e-12);
}

TEST(Newton, MethodNamesRoundTrip) {
  for (const PowerFlowMethod m : {PowerFlowMethod::Auto, PowerFlowMethod::Sweep, PowerFlowMethod::Newton})
    EXPECT_EQ(parse_power_flow_method(to_string(m), "power_flow.method"), m);
  try {
    parse_power_flow_method("gauss", "power_flow.method");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.path(), "power_flow.method");
  }
}
