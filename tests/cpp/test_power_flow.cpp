// The sweep against hand-computed feeders and an independent nodal (Gauss-Seidel) solution.
#include <gtest/gtest.h>

#include <cmath>

#include "dercoord/errors.hpp"
#include "dercoord/limits.hpp"
#include "dercoord/power_flow.hpp"
#include "network_fixtures.hpp"

using namespace dercoord;
using test::vec;

TEST(PowerFlow, TwoBusResistiveFeederMatchesTheQuadraticFormula) {
  const Network net = Network::build(test::two_bus());
  const PowerFlowResult r = solve_power_flow(net, vec({0.0, -10.0}), vec({0.0, 0.0}));
  ASSERT_TRUE(r.converged());
  // V^2 - V + z p = 0 with z = 0.1 / 0.16 pu and p = 0.01 pu.
  const double zp = 0.625 * 0.01;
  const double v = (1.0 + std::sqrt(1.0 - 4.0 * zp)) / 2.0;
  EXPECT_NEAR(r.vm_pu[1], v, 1e-12);
  EXPECT_NEAR(r.va_deg[1], 0.0, 1e-12);
  const double i_pu = 0.01 / v;
  const double i_base_a = 1000.0 / (std::sqrt(3.0) * 0.4);
  EXPECT_NEAR(r.i_to_a[0], i_pu * i_base_a, 1e-8);
  EXPECT_NEAR(r.loading_percent[0], 100.0 * i_pu * i_base_a / 200.0, 1e-8);
  EXPECT_NEAR(r.losses_kw, 0.625 * i_pu * i_pu * 1000.0, 1e-9);
  EXPECT_NEAR(r.p_slack_kw, 10.0 + r.losses_kw, 1e-9);
  EXPECT_NEAR(r.p_to_kw[0], -10.0, 1e-9);
}

TEST(PowerFlow, ThreeBusFeederMatchesScalarFixedPoint) {
  const Network net = Network::build(test::three_bus());
  const double p1 = 0.02, p2 = 0.015, z1 = 0.05 / 0.16, z2 = 0.08 / 0.16;
  const PowerFlowResult r = solve_power_flow(net, vec({0.0, -20.0, -15.0}), vec({0.0, 0.0, 0.0}));
  ASSERT_TRUE(r.converged());
  // Real voltages (pf 1, x = 0): V2 solves V2^2 - V1 V2 + z2 p2 = 0 given V1, and
  // V1 = 1 - z1 (p1 / V1 + p2 / V2); iterate the two scalar equations.
  double v1 = 1.0, v2 = 1.0;
  for (int k = 0; k < 200; ++k) {
    v2 = (v1 + std::sqrt(v1 * v1 - 4.0 * z2 * p2)) / 2.0;
    v1 = 1.0 - z1 * (p1 / v1 + p2 / v2);
  }
  EXPECT_NEAR(r.vm_pu[1], v1, 1e-11);
  EXPECT_NEAR(r.vm_pu[2], v2, 1e-11);
  const double losses_pu = z1 * std::pow(p1 / v1 + p2 / v2, 2) + z2 * std::pow(p2 / v2, 2);
  EXPECT_NEAR(r.losses_kw, losses_pu * 1000.0, 1e-8);
}

TEST(PowerFlow, TransformerTModelMatchesNodalSolution) {
  const Network net = Network::build(test::transformer_feeder());
  const double p_kw = -150.0, q_kvar = -40.0;
  const PowerFlowResult r = solve_power_flow(net, vec({0.0, p_kw}), vec({0.0, q_kvar}));
  ASSERT_TRUE(r.converged());
  // Independent: Kron-reduce the T (z/2, shunt ym, z/2) to a 2x2 admittance matrix and solve the
  // LV node by Gauss-Seidel, with the 150 deg shift applied to the HV voltage afterwards.
  const Complex z(0.03, std::sqrt(0.15 * 0.15 - 0.03 * 0.03));
  const double g = 1.2e-3, ym_abs = 0.003 * 0.4;
  const Complex ym(g, -std::sqrt(ym_abs * ym_abs - g * g));
  const Complex ya = 2.0 / z, yb = 2.0 / z;
  const Complex ysum = ya + yb + ym;
  const Complex y11 = ya - ya * ya / ysum, y12 = -ya * yb / ysum, y22 = yb - yb * yb / ysum;
  (void)y11;
  const Complex v1 = std::polar(1.02, -150.0 * M_PI / 180.0);  // HV seen through the shift
  const Complex s2(p_kw / 1000.0, q_kvar / 1000.0);
  Complex v2 = v1;
  for (int k = 0; k < 500; ++k) v2 = (std::conj(s2 / v2) - y12 * v1) / y22;
  EXPECT_NEAR(r.vm_pu[1], std::abs(v2), 1e-10);
  EXPECT_NEAR(r.va_deg[1], std::arg(v2) * 180.0 / M_PI, 1e-8);
  EXPECT_LT(r.va_deg[1], -150.0 + 5.0);  // unwrapped: near -150, not +210
  // Losses include the iron losses at ~1.02^2 * 1.2 kW.
  EXPECT_GT(r.losses_kw, 1.2);
}

TEST(PowerFlow, ResultDoesNotDependOnInputOrder) {
  NetworkData d = test::three_bus();
  const Network a = Network::build(d);
  std::swap(d.nodes[0], d.nodes[2]);
  const Network b = Network::build(d);
  const PowerFlowResult ra = solve_power_flow(a, vec({0.0, -20.0, -15.0}), vec({0.0, -5.0, 3.0}));
  const PowerFlowResult rb = solve_power_flow(b, vec({-15.0, -20.0, 0.0}), vec({3.0, -5.0, 0.0}));
  EXPECT_NEAR(ra.vm_pu[1], rb.vm_pu[1], 1e-14);
  EXPECT_NEAR(ra.vm_pu[2], rb.vm_pu[0], 1e-14);
  EXPECT_NEAR(ra.losses_kw, rb.losses_kw, 1e-12);
}

TEST(PowerFlow, ReportsNonConvergenceInsteadOfNumbers) {
  const Network net = Network::build(test::two_bus());
  // 1 MW through 0.1 ohm at 0.4 kV has no solution.
  const PowerFlowResult r = solve_power_flow(net, vec({0.0, -1000.0}), vec({0.0, 0.0}));
  EXPECT_FALSE(r.converged());
  EXPECT_THROW(check_limits(net, r, Limits{}), Error);
}

TEST(PowerFlow, IterationLimitIsAStatus) {
  const Network net = Network::build(test::two_bus());
  PowerFlowOptions opt;
  opt.max_iter = 1;
  const PowerFlowResult r = solve_power_flow(net, vec({0.0, -50.0}), vec({0.0, 0.0}), opt);
  EXPECT_EQ(r.status, PowerFlowStatus::IterationLimit);
  EXPECT_EQ(r.iterations, 1);
}

TEST(PowerFlow, RejectsBadInjectionsAndOptions) {
  const Network net = Network::build(test::two_bus());
  EXPECT_THROW(solve_power_flow(net, vec({0.0}), vec({0.0, 0.0})), InputError);
  EXPECT_THROW(solve_power_flow(net, vec({0.0, NAN}), vec({0.0, 0.0})), InputError);
  PowerFlowOptions opt;
  opt.tol_pu = -1.0;
  EXPECT_THROW(solve_power_flow(net, vec({0.0, 0.0}), vec({0.0, 0.0}), opt), InputError);
}

TEST(PowerFlow, BatchEqualsSingleSolves) {
  const Network net = Network::build(test::three_bus());
  RowMatrixXd p(3, 3), q(3, 3);
  p << 0, -20, -15, 0, -5, -30, 0, 10, -1;
  q << 0, -5, 3, 0, 0, -2, 0, 1, 1;
  const PowerFlowBatchResult b = solve_power_flow_batch(net, p, q);
  for (int t = 0; t < 3; ++t) {
    const PowerFlowResult s = solve_power_flow(net, p.row(t).transpose(), q.row(t).transpose());
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(b.vm_pu(t, k), s.vm_pu[k], 1e-12);
    EXPECT_NEAR(b.losses_kw[t], s.losses_kw, 1e-10);
    EXPECT_NEAR(b.loading_percent(t, 1), s.loading_percent[1], 1e-9);
  }
}

TEST(Limits, ListsEveryViolation) {
  const Network net = Network::build(test::three_bus());
  const PowerFlowResult r = solve_power_flow(net, vec({0.0, -60.0, -60.0}), vec({0.0, 0.0, 0.0}));
  ASSERT_TRUE(r.converged());
  Limits lim;
  lim.v_min_pu = 0.95;
  lim.loading_max_percent = 50.0;
  const auto v = check_limits(net, r, lim);
  int under = 0, over = 0;
  for (const Violation& x : v) {
    if (x.kind == ViolationKind::UnderVoltage) ++under;
    if (x.kind == ViolationKind::Overloading) ++over;
  }
  EXPECT_EQ(under, (r.vm_pu[1] < 0.95) + (r.vm_pu[2] < 0.95));
  EXPECT_EQ(over, (r.loading_percent[0] > 50.0) + (r.loading_percent[1] > 50.0));
  EXPECT_GT(under + over, 0);
}

TEST(Limits, RejectsInvertedVoltageBand) {
  Limits lim;
  lim.v_min_pu = 1.1;
  lim.v_max_pu = 0.9;
  EXPECT_THROW(validate_limits(lim), InputError);
}
