// Tests of the unbalanced power flow (power_flow_3ph.hpp) against independent references:
// the balanced engines (a balanced load), a closed-form single-phase load on one line, the
// symmetries of a transposed network, a dense fixed-point solve of a meshed network, and each
// engine against the other.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include <Eigen/Dense>

#include "dercoord/newton_power_flow.hpp"
#include "dercoord/power_flow_3ph.hpp"
#include "dercoord/result_json.hpp"
#include "network_fixtures.hpp"

namespace {

using namespace dercoord;
using dercoord::test::vec;

constexpr double kPi = 3.14159265358979323846;

PowerFlowOptions method(PowerFlowMethod m) {
  PowerFlowOptions o;
  o.method = m;
  o.tol_pu = 1e-12;
  return o;
}

/// nodes x 3 injections with the node's balanced total split in thirds.
RowMatrixXd thirds(const VectorXd& total) {
  RowMatrixXd out(total.size(), 3);
  for (Eigen::Index i = 0; i < total.size(); ++i) out.row(i).setConstant(total[i] / 3.0);
  return out;
}

/// The phase of a node in element order `pos` carrying (p, q) kW / kvar, the rest zero.
RowMatrixXd single(Index n, Index pos, int phase, double p) {
  RowMatrixXd out = RowMatrixXd::Zero(n, 3);
  out(pos, phase) = p;
  return out;
}

/// A 0.4 kV feeder with sequence data: slack -- l0 -- 1 -- l1 -- 2, and 1 -- l2 -- 3.
NetworkData lv_feeder() {
  NetworkData d;
  d.nodes = {{0, 0.4, ""}, {1, 0.4, ""}, {2, 0.4, ""}, {3, 0.4, ""}};
  d.lines = {{0, 0, 1, 0.05, 0.02, 0.0, 0.5, 250.0, ""},
             {1, 1, 2, 0.10, 0.03, 0.0, 0.3, 150.0, ""},
             {2, 1, 3, 0.08, 0.02, 0.0, 0.2, 150.0, ""}};
  for (Line& l : d.lines) {
    l.r0_ohm = 4.0 * l.r_ohm;
    l.x0_ohm = 3.0 * l.x_ohm;
    l.b0_us = 0.6 * l.b_us;
  }
  d.slack = {0, 1.0, 0.0};
  return d;
}

/// 20 kV slack -- Dyn5 transformer -- LV busbar -- the lv_feeder's lines.
NetworkData transformer_lv_feeder(VectorGroup group, double shift_deg) {
  NetworkData d = test::transformer_feeder();
  d.transformers[0].vector_group = group;
  d.transformers[0].shift_deg = shift_deg;
  d.transformers[0].vk0_percent = 5.0;
  d.transformers[0].vkr0_percent = 1.0;
  const NetworkData lv = lv_feeder();
  for (Node n : lv.nodes) {
    n.id += 200;
    if (n.id != 200) d.nodes.push_back(n);
  }
  for (Line l : lv.lines) {
    l.from_node += 200;
    l.to_node += 200;
    d.lines.push_back(l);
  }
  return d;
}

TEST(PowerFlow3ph, BalancedLoadEqualsTheBalancedEnginesOnEveryFixture) {
  const std::vector<std::pair<NetworkData, VectorXd>> cases = {
      {test::two_bus(), vec({0.0, -30.0})},
      {test::three_bus(), vec({0.0, -20.0, -35.0})},
      {test::transformer_feeder(), vec({0.0, -150.0})},
      {transformer_lv_feeder(VectorGroup::Dyn, 150.0), vec({0.0, -20.0, 5.0, -30.0, -12.0})}};
  for (const auto& [data, p] : cases) {
    const Network net = Network::build(data);
    const PhaseNetwork pnet(net);
    const VectorXd q = -0.3 * p;
    for (PowerFlowMethod m : {PowerFlowMethod::Sweep, PowerFlowMethod::Newton}) {
      const PowerFlowResult ref = solve_power_flow_auto(net, p, q, method(m));
      const PowerFlowResult3 r = solve_power_flow_3ph(pnet, thirds(p), thirds(q), method(m));
      ASSERT_TRUE(ref.converged() && r.converged()) << to_string(m);
      EXPECT_EQ(r.method_used, m);
      for (Index i = 0; i < net.n_nodes(); ++i) {
        for (int ph = 0; ph < 3; ++ph) EXPECT_NEAR(r.vm_pu(i, ph), ref.vm_pu[i], 1e-9) << i;
        EXPECT_NEAR(r.va_deg(i, 0), ref.va_deg[i], 1e-7) << i;
        EXPECT_NEAR(r.va_deg(i, 1), ref.va_deg[i] - 120.0, 1e-7) << i;
        EXPECT_NEAR(r.va_deg(i, 2), ref.va_deg[i] + 120.0, 1e-7) << i;
        EXPECT_LT(r.vuf_percent[i], 1e-7) << i;
      }
      for (Index e = 0; e < net.n_branches(); ++e)
        for (int ph = 0; ph < 3; ++ph) {
          EXPECT_NEAR(r.i_from_a(e, ph), ref.i_from_a[e], 1e-6) << e;
          EXPECT_NEAR(r.loading_percent(e, ph), ref.loading_percent[e], 1e-6) << e;
          EXPECT_NEAR(3.0 * r.p_to_kw(e, ph), ref.p_to_kw[e], 1e-6) << e;
        }
      EXPECT_NEAR(r.losses_kw, ref.losses_kw, 1e-7);
      EXPECT_NEAR(r.p_slack_kw, ref.p_slack_kw, 1e-7);
      EXPECT_NEAR(r.q_slack_kvar, ref.q_slack_kvar, 1e-7);
    }
  }
}

TEST(PowerFlow3ph, SinglePhaseLoadOnOneLineMatchesTheClosedForm) {
  // Slack -- line (Z1 = 0.2 + j0.08, Z0 = 0.6 + j0.3 ohm) -- 8 kW + 2 kvar on phase b.
  NetworkData d = test::two_bus();
  d.lines[0].r_ohm = 0.2;
  d.lines[0].x_ohm = 0.08;
  d.lines[0].r0_ohm = 0.6;
  d.lines[0].x0_ohm = 0.3;
  const Network net = Network::build(d);
  const PhaseNetwork pnet(net);
  RowMatrixXd p = single(2, 1, 1, -8.0), q = single(2, 1, 1, -2.0);
  // By hand, in volts and ohm: only phase b carries current I = conj(S / V_b), so
  // V_b = Vs_b - Zs I and the other phases drop by Zm I.
  const Complex z1(0.2, 0.08), z0(0.6, 0.3);
  const Complex zs = (z0 + 2.0 * z1) / 3.0, zm = (z0 - z1) / 3.0;
  const double v_base = 400.0 / std::sqrt(3.0);
  const Complex s(8000.0, 2000.0);
  const Complex a = std::polar(1.0, 2.0 * kPi / 3.0);
  const Complex vs[3] = {v_base, v_base * a * a, v_base * a};
  Complex vb = vs[1];
  for (int it = 0; it < 200; ++it) vb = vs[1] - zs * std::conj(s / vb);
  const Complex i = std::conj(s / vb);
  const Complex v[3] = {vs[0] - zm * i, vb, vs[2] - zm * i};
  for (PowerFlowMethod m : {PowerFlowMethod::Sweep, PowerFlowMethod::Newton}) {
    const PowerFlowResult3 r = solve_power_flow_3ph(pnet, p, q, method(m));
    ASSERT_TRUE(r.converged());
    for (int ph = 0; ph < 3; ++ph) {
      EXPECT_NEAR(r.vm_pu(1, ph), std::abs(v[ph]) / v_base, 1e-9) << ph;
      double expected_deg = std::arg(v[ph]) * 180.0 / kPi;
      if (ph == 1 && expected_deg > 0.0) expected_deg -= 360.0;
      EXPECT_NEAR(r.va_deg(1, ph), expected_deg, 1e-7) << ph;
    }
    EXPECT_NEAR(r.i_from_a(0, 1), std::abs(i), 1e-6);
    EXPECT_NEAR(r.i_from_a(0, 0), 0.0, 1e-9);
    EXPECT_NEAR(r.losses_kw, std::norm(i) * zs.real() / 1000.0, 1e-9);
    EXPECT_NEAR(r.p_slack_kw, 8.0 + r.losses_kw, 1e-9);
  }
}

/// Loads of the lv feeder behind a transformer, node positions 2..5, phases given.
void unbalanced_loads(RowMatrixXd& p, RowMatrixXd& q, int rotate) {
  p = RowMatrixXd::Zero(5, 3);
  q = RowMatrixXd::Zero(5, 3);
  const auto put = [&](Index pos, int ph, double pk, double qk) {
    p(pos, (ph + rotate) % 3) += pk;
    q(pos, (ph + rotate) % 3) += qk;
  };
  put(1, 0, -12.0, -3.0);
  put(2, 1, -9.0, -1.0);
  put(2, 2, 4.0, 0.5);  // PV on c
  put(3, 0, -7.0, -2.0);
  put(4, 1, -11.0, -4.0);
}

TEST(PowerFlow3ph, RelabellingThePhasesRotatesTheVoltages) {
  for (VectorGroup g : {VectorGroup::Dyn, VectorGroup::YNyn}) {
    const double shift = g == VectorGroup::Dyn ? 150.0 : 0.0;
    const Network net = Network::build(transformer_lv_feeder(g, shift));
    const PhaseNetwork pnet(net);
    RowMatrixXd p, q, p1, q1;
    unbalanced_loads(p, q, 0);
    unbalanced_loads(p1, q1, 1);  // a -> b -> c -> a
    const PowerFlowResult3 r = solve_power_flow_3ph(pnet, p, q, method(PowerFlowMethod::Sweep));
    const PowerFlowResult3 s = solve_power_flow_3ph(pnet, p1, q1, method(PowerFlowMethod::Sweep));
    ASSERT_TRUE(r.converged() && s.converged());
    EXPECT_GT(r.vuf_percent.maxCoeff(), 0.1);  // the case is unbalanced
    for (Index i = 0; i < net.n_nodes(); ++i) {
      for (int ph = 0; ph < 3; ++ph) {
        EXPECT_NEAR(s.vm_pu(i, (ph + 1) % 3), r.vm_pu(i, ph), 1e-10) << i << ph;
        // Phase b lags a by 120 deg in the positive sequence: the relabelled angle is 120 behind.
        const double turned = s.va_deg(i, (ph + 1) % 3) - (r.va_deg(i, ph) - 120.0);
        EXPECT_NEAR(std::remainder(turned, 360.0), 0.0, 1e-7) << i << ph;
      }
      EXPECT_NEAR(s.vuf_percent[i], r.vuf_percent[i], 1e-9);
    }
    EXPECT_NEAR(s.losses_kw, r.losses_kw, 1e-9);
  }
}

TEST(PowerFlow3ph, NodePermutationDoesNotChangeTheResult) {
  const NetworkData d = transformer_lv_feeder(VectorGroup::Dyn, 150.0);
  NetworkData shuffled = d;
  const std::vector<int> perm = {3, 0, 4, 1, 2};  // shuffled.nodes[k] = d.nodes[perm[k]]
  for (std::size_t k = 0; k < perm.size(); ++k) shuffled.nodes[k] = d.nodes[perm[k]];
  std::reverse(shuffled.lines.begin(), shuffled.lines.end());
  const Network a = Network::build(d), b = Network::build(shuffled);
  const PhaseNetwork pa(a), pb(b);
  RowMatrixXd p, q;
  unbalanced_loads(p, q, 0);
  RowMatrixXd pp(5, 3), qp(5, 3);
  for (std::size_t k = 0; k < perm.size(); ++k) {
    pp.row(k) = p.row(perm[k]);
    qp.row(k) = q.row(perm[k]);
  }
  const PowerFlowResult3 r = solve_power_flow_3ph(pa, p, q);
  const PowerFlowResult3 s = solve_power_flow_3ph(pb, pp, qp);
  ASSERT_TRUE(r.converged() && s.converged());
  for (std::size_t k = 0; k < perm.size(); ++k)
    for (int ph = 0; ph < 3; ++ph) {
      EXPECT_NEAR(s.vm_pu(k, ph), r.vm_pu(perm[k], ph), 1e-12);
      EXPECT_NEAR(s.va_deg(k, ph), r.va_deg(perm[k], ph), 1e-10);
    }
  const Index nl = a.n_lines();  // lines reversed, the transformer last in both
  for (Index e = 0; e < nl; ++e)
    for (int ph = 0; ph < 3; ++ph) EXPECT_NEAR(s.i_from_a(nl - 1 - e, ph), r.i_from_a(e, ph), 1e-9);
  EXPECT_NEAR(s.losses_kw, r.losses_kw, 1e-10);
}

TEST(PowerFlow3ph, SweepEqualsNewtonOnUnbalancedRadialCases) {
  for (VectorGroup g : {VectorGroup::Dyn, VectorGroup::YNyn}) {
    const Network net = Network::build(transformer_lv_feeder(g, g == VectorGroup::Dyn ? 330.0 : 0.0));
    const PhaseNetwork pnet(net);
    RowMatrixXd p, q;
    unbalanced_loads(p, q, 0);
    p *= 2.5;  // heavily unbalanced
    const PowerFlowResult3 s = solve_power_flow_3ph(pnet, p, q, method(PowerFlowMethod::Sweep));
    const PowerFlowResult3 n = solve_power_flow_3ph(pnet, p, q, method(PowerFlowMethod::Newton));
    ASSERT_TRUE(s.converged() && n.converged());
    EXPECT_GT(s.vuf_percent.maxCoeff(), 1.0);
    EXPECT_LT((s.vm_pu - n.vm_pu).cwiseAbs().maxCoeff(), 1e-9);
    EXPECT_LT((s.va_deg - n.va_deg).cwiseAbs().maxCoeff(), 1e-7);
    EXPECT_LT((s.i_to_a - n.i_to_a).cwiseAbs().maxCoeff(), 1e-6);
    EXPECT_NEAR(s.losses_kw, n.losses_kw, 1e-8);
    EXPECT_NEAR(s.p_slack_kw, p.sum() * -1.0 + s.losses_kw, 1e-8);
  }
}

TEST(PowerFlow3ph, DynBlocksTheZeroSequenceAndYnynPassesIt) {
  for (VectorGroup g : {VectorGroup::Dyn, VectorGroup::YNyn}) {
    const Network net = Network::build(transformer_lv_feeder(g, 0.0));
    const PhaseNetwork pnet(net);
    const PowerFlowResult3 r = solve_power_flow_3ph(pnet, single(5, 2, 0, -30.0), RowMatrixXd::Zero(5, 3));
    ASSERT_TRUE(r.converged());
    const Index t = net.n_lines();  // the transformer
    // Phase powers on the HV side: a Dyn spreads a single-phase LV load over two HV phases.
    const double hv_b = r.i_from_a(t, 1), hv_c = r.i_from_a(t, 2);
    if (g == VectorGroup::Dyn) {
      EXPECT_GT(hv_c, 0.3 * r.i_from_a(t, 0));
    } else {
      EXPECT_LT(hv_b, 0.02 * r.i_from_a(t, 0));  // only the magnetising current
      EXPECT_LT(hv_c, 0.02 * r.i_from_a(t, 0));
    }
  }
}

TEST(PowerFlow3ph, BatchEqualsSingleSolvesAndCountsFailures) {
  const Network net = Network::build(transformer_lv_feeder(VectorGroup::Dyn, 150.0));
  const PhaseNetwork pnet(net);
  RowMatrixXd p, q;
  unbalanced_loads(p, q, 0);
  const int steps = 4;
  RowMatrixXd bp(steps, 15), bq(steps, 15);
  for (int t = 0; t < steps; ++t) {
    const double scale = t == 2 ? 400.0 : 0.5 + 0.5 * t;  // step 2 is beyond the nose
    bp.row(t) = Eigen::Map<const Eigen::RowVectorXd>(p.data(), 15) * scale;
    bq.row(t) = Eigen::Map<const Eigen::RowVectorXd>(q.data(), 15) * scale;
  }
  const PowerFlowBatchResult3 b = solve_power_flow_3ph_batch(pnet, bp, bq);
  EXPECT_EQ(b.n_not_converged, 1);
  EXPECT_NE(b.status[2], PowerFlowStatus::Converged);
  EXPECT_TRUE(std::isnan(b.vm_pu(2, 3)));
  EXPECT_EQ(b.method_used[2], PowerFlowMethod::Newton);  // the auto fallback ran
  for (int t : {0, 1, 3}) {
    const double scale = 0.5 + 0.5 * t;
    const PowerFlowResult3 s = solve_power_flow_3ph(pnet, p * scale, q * scale);
    ASSERT_TRUE(s.converged());
    EXPECT_EQ(b.status[t], PowerFlowStatus::Converged);
    for (Index i = 0; i < 5; ++i) {
      for (int ph = 0; ph < 3; ++ph) EXPECT_NEAR(b.vm_pu(t, 3 * i + ph), s.vm_pu(i, ph), 1e-9);
      EXPECT_NEAR(b.vuf_percent(t, i), s.vuf_percent[i], 1e-7);
    }
    EXPECT_NEAR(b.losses_kw[t], s.losses_kw, 1e-8);
    EXPECT_NEAR(b.loading_percent(t, 3 * 3 + 1), s.loading_percent(3, 1), 1e-7);
  }
}

/// 0.4 kV ring slack - 1 - 2 - slack with sequence data.
NetworkData ring() {
  NetworkData d;
  d.nodes = {{0, 0.4, ""}, {1, 0.4, ""}, {2, 0.4, ""}};
  d.lines = {{10, 0, 1, 0.04, 0.02, 0.0, 0.0, 300.0, ""},
             {11, 1, 2, 0.06, 0.03, 0.0, 0.0, 300.0, ""},
             {12, 2, 0, 0.05, 0.025, 0.0, 0.0, 300.0, ""}};
  for (Line& l : d.lines) {
    l.r0_ohm = 3.0 * l.r_ohm;
    l.x0_ohm = 3.5 * l.x_ohm;
  }
  d.slack = {0, 1.0, 0.0};
  return d;
}

TEST(PowerFlow3ph, MeshedUnbalancedRingMatchesADenseFixedPoint) {
  const NetworkData d = ring();
  const Network net = Network::build(d, Topology::AllowMeshed);
  const PhaseNetwork pnet(net);
  RowMatrixXd p = RowMatrixXd::Zero(3, 3), q = RowMatrixXd::Zero(3, 3);
  p(1, 0) = -25.0;
  p(2, 1) = -15.0;
  p(2, 2) = -5.0;
  q(1, 0) = -5.0;
  const PowerFlowResult3 r = solve_power_flow_3ph(pnet, p, q);
  ASSERT_TRUE(r.converged());
  EXPECT_EQ(r.method_used, PowerFlowMethod::Newton);
  EXPECT_THROW(solve_power_flow_3ph(pnet, p, q, method(PowerFlowMethod::Sweep)), TopologyError);
  // Reference: dense Ybus in volts and siemens from Zs, Zm written out here, and the fixed
  // point V_n = Y_nn^-1 (I_n - Y_n0 V_0) with I = conj(S / V) per phase.
  Eigen::MatrixXcd y = Eigen::MatrixXcd::Zero(9, 9);
  for (const Line& l : d.lines) {
    const Complex z1(l.r_ohm, l.x_ohm), z0(*l.r0_ohm, *l.x0_ohm);
    const Complex zs = (z0 + 2.0 * z1) / 3.0, zm = (z0 - z1) / 3.0;
    Eigen::Matrix3cd z;
    z << zs, zm, zm, zm, zs, zm, zm, zm, zs;
    const Eigen::Matrix3cd yl = z.inverse();
    const int a = 3 * static_cast<int>(l.from_node), b = 3 * static_cast<int>(l.to_node);
    y.block<3, 3>(a, a) += yl;
    y.block<3, 3>(b, b) += yl;
    y.block<3, 3>(a, b) -= yl;
    y.block<3, 3>(b, a) -= yl;
  }
  const double v_base = 400.0 / std::sqrt(3.0);
  const Complex al = std::polar(1.0, 2.0 * kPi / 3.0);
  Eigen::Vector3cd v0(v_base, v_base * al * al, v_base * al);
  Eigen::VectorXcd v(6);
  v << v0, v0;
  const Eigen::MatrixXcd ynn_inv = y.block(3, 3, 6, 6).inverse();
  for (int it = 0; it < 300; ++it) {
    Eigen::VectorXcd i(6);
    for (int k = 0; k < 6; ++k) {
      const Complex s(p(1 + k / 3, k % 3) * 1000.0, q(1 + k / 3, k % 3) * 1000.0);
      i[k] = std::conj(s / v[k]);
    }
    v = ynn_inv * (i - y.block(3, 0, 6, 3) * v0);
  }
  for (int k = 0; k < 6; ++k) EXPECT_NEAR(r.vm_pu(1 + k / 3, k % 3), std::abs(v[k]) / v_base, 1e-9) << k;
  EXPECT_NEAR(r.p_slack_kw, 45.0 + r.losses_kw, 1e-9);
}

TEST(PowerFlow3ph, PhaseFrameYbusOfABalancedNetworkHasTheBalancedPositiveSequence) {
  const Network net = Network::build(transformer_lv_feeder(VectorGroup::Dyn, 150.0));
  const PhaseNetwork pnet(net);
  const SparseMatrixXc y3 = pnet.admittance_matrix();
  const SparseMatrixXc y1 = admittance_matrix(net);
  const VectorXc flat = pnet.flat_start_pu();
  // A positive-sequence set (the flat start) sees the balanced Ybus: (Y3 V)_a = (Y1 V1).
  const VectorXc i3 = y3 * flat;
  VectorXc v1(net.n_nodes());
  for (Index k = 0; k < net.n_nodes(); ++k) v1[k] = flat[3 * k];
  const VectorXc i1 = y1 * v1;
  for (Index k = 0; k < net.n_nodes(); ++k) EXPECT_LT(std::abs(i3[3 * k] - i1[k]), 1e-9) << k;
}

TEST(PowerFlow3ph, LimitsArePerPhaseAndUnbalanceIsChecked) {
  const Network net = Network::build(transformer_lv_feeder(VectorGroup::Dyn, 150.0));
  const PhaseNetwork pnet(net);
  const PowerFlowResult3 r = solve_power_flow_3ph(pnet, single(5, 2, 0, -60.0), RowMatrixXd::Zero(5, 3));
  ASSERT_TRUE(r.converged());
  Limits lim;
  lim.v_min_pu = r.vm_pu(2, 0) + 1e-6;  // only phase a of node 2's area is below
  lim.v_max_pu = 1.5;
  lim.vuf_max_percent = 0.5 * r.vuf_percent[2];
  lim.loading_max_percent = 0.5 * r.loading_percent(0, 0);  // lines[0] feeds node 201
  const std::vector<Violation> v = check_limits_3ph(net, r, lim);
  bool under_a = false, unbalance = false, overload_a = false, any_b_overload = false;
  for (const Violation& x : v) {
    if (x.kind == ViolationKind::UnderVoltage && x.element == 2 && x.phase == 0) under_a = true;
    if (x.kind == ViolationKind::UnderVoltage) EXPECT_EQ(x.phase, 0);
    if (x.kind == ViolationKind::Unbalance && x.element == 2) unbalance = x.phase == -1;
    if (x.kind == ViolationKind::Overloading && x.element == 0 && x.phase == 0) overload_a = true;
    if (x.kind == ViolationKind::Overloading && x.element == 0 && x.phase == 1) any_b_overload = true;
  }
  EXPECT_TRUE(under_a);
  EXPECT_TRUE(unbalance);
  EXPECT_TRUE(overload_a);
  EXPECT_FALSE(any_b_overload);
  EXPECT_EQ(std::string(element_kind(net, ViolationKind::Overloading, net.n_lines())),
            "transformer");
}

TEST(PowerFlow3ph, BadInjectionsAreInputErrorsNamingTheArray) {
  const Network net = Network::build(test::two_bus());
  const PhaseNetwork pnet(net);
  RowMatrixXd p = RowMatrixXd::Zero(2, 3), q = RowMatrixXd::Zero(2, 2);
  EXPECT_THROW(solve_power_flow_3ph(pnet, p, q), InputError);
  RowMatrixXd q3 = RowMatrixXd::Zero(2, 3);
  p(1, 2) = std::nan("");
  try {
    solve_power_flow_3ph(pnet, p, q3);
    ADD_FAILURE();
  } catch (const InputError& e) {
    EXPECT_EQ(e.path(), "p_kw[1]");
  }
}

TEST(PowerFlow3ph, NonConvergenceIsAStatusWithNaNNumbers) {
  const Network net = Network::build(test::two_bus());
  const PhaseNetwork pnet(net);
  for (PowerFlowMethod m : {PowerFlowMethod::Sweep, PowerFlowMethod::Newton, PowerFlowMethod::Auto}) {
    const PowerFlowResult3 r = solve_power_flow_3ph(pnet, single(2, 1, 0, -2000.0), RowMatrixXd::Zero(2, 3), method(m));
    EXPECT_FALSE(r.converged()) << to_string(m);
    EXPECT_GT(r.iterations, 0);
    EXPECT_TRUE(std::isnan(r.vm_pu(1, 0)));
    if (m == PowerFlowMethod::Auto) {
      EXPECT_EQ(r.method_used, PowerFlowMethod::Newton);
      EXPECT_NE(r.method_reason.find("the sweep did not converge"), std::string::npos);
    }
  }
}

}  // namespace

// The templated sweep with scalar blocks is the balanced sweep's algorithm: on the balanced
// two-ports (pi_two_port of each BranchPu) it reproduces solve_power_flow.
#include "../../cpp/src/sweep_core.hpp"

namespace {

TEST(SweepCore, ScalarBlocksReproduceTheBalancedSweep) {
  const Network net = Network::build(transformer_lv_feeder(VectorGroup::Dyn, 150.0));
  const VectorXd p = vec({0.0, -20.0, 5.0, -30.0, -12.0}), q = -0.2 * p;
  PowerFlowOptions opt;
  opt.tol_pu = 1e-13;
  const PowerFlowResult ref = solve_power_flow(net, p, q, opt);
  ASSERT_TRUE(ref.converged());
  detail::SweepBranches<Complex> arrays;
  for (const BranchPu& br : net.branches()) {
    const TwoPort y = pi_two_port(br.z_pf_pu, br.y_from_pu, br.y_to_pu, br.ratio);
    detail::add_sweep_branch(arrays, br.from, y.ff, y.ft, y.tf, y.tt);
  }
  detail::SweepState<Complex> w(net.n_nodes());
  const VectorXc flat = flat_start_voltages(net);
  for (Index k = 0; k < net.n_nodes(); ++k) {
    w.v[k] = flat[k];
    w.s[k] = Complex(p[net.order()[k]], q[net.order()[k]]) * 1e-3;
    w.loaded[k] = k > 0;
  }
  const detail::SweepCoreOutcome out = detail::run_sweep(arrays, w, opt);
  ASSERT_EQ(out.status, PowerFlowStatus::Converged);
  for (Index k = 0; k < net.n_nodes(); ++k)
    EXPECT_NEAR(std::abs(w.v[k]), ref.vm_pu[net.order()[k]], 1e-11) << k;
}

}  // namespace

namespace {

TEST(PowerFlow3ph, ParallelDynTransformersEqualOneOfTheirCombinedRating) {
  // Two identical Dyn5 units in parallel (a meshed network, Newton) against one unit of twice
  // the rating, iron losses and no-load current in kW / % of the rating alike (radial, sweep).
  NetworkData two = transformer_lv_feeder(VectorGroup::Dyn, 150.0), one = two;
  Transformer second = two.transformers[0];
  second.id = 2;
  two.transformers.push_back(second);
  one.transformers[0].sn_kva *= 2.0;
  one.transformers[0].pfe_kw *= 2.0;
  const Network meshed = Network::build(two, Topology::AllowMeshed), radial = Network::build(one);
  ASSERT_FALSE(meshed.is_radial());
  const PhaseNetwork pm(meshed), pr(radial);
  RowMatrixXd p, q;
  unbalanced_loads(p, q, 0);
  p *= 3.0;
  const PowerFlowResult3 a = solve_power_flow_3ph(pm, p, q, method(PowerFlowMethod::Auto));
  const PowerFlowResult3 b = solve_power_flow_3ph(pr, p, q, method(PowerFlowMethod::Sweep));
  ASSERT_TRUE(a.converged() && b.converged());
  EXPECT_EQ(a.method_used, PowerFlowMethod::Newton);
  EXPECT_LT((a.vm_pu - b.vm_pu).cwiseAbs().maxCoeff(), 1e-9);
  const Index t = meshed.n_lines();
  for (int ph = 0; ph < 3; ++ph) {
    EXPECT_NEAR(a.i_to_a(t, ph) + a.i_to_a(t + 1, ph), b.i_to_a(t, ph), 1e-6);
    EXPECT_NEAR(a.loading_percent(t, ph), b.loading_percent(t, ph), 1e-6);  // same per unit
  }
  EXPECT_NEAR(a.losses_kw, b.losses_kw, 1e-8);
}

}  // namespace

namespace {

/// A 0.4 kV feeder of shunt-free chains: a trunk 0 .. 20, a branch off node 5 (21 .. 30) and
/// one off node 12 (31 .. 35), one trunk line with a shunt (15 -- 16) and one with a phase
/// matrix (27 -- 28, inside a chain), so the chains end at branchings, loads, the shunt and the
/// leaves.
NetworkData chain_feeder() {
  NetworkData d;
  for (Id i = 0; i <= 35; ++i) d.nodes.push_back({i, 0.4, ""});
  auto add = [&](Id from, Id to) {
    Line l{static_cast<Id>(d.lines.size()), from, to, 0.01 + 0.002 * (to % 5), 0.004 + 0.001 * (to % 3),
           0.0, 0.0, 200.0, ""};
    l.r0_ohm = 3.5 * l.r_ohm;
    l.x0_ohm = 2.5 * l.x_ohm;
    d.lines.push_back(l);
  };
  for (Id i = 1; i <= 20; ++i) add(i - 1, i);
  add(5, 21);
  for (Id i = 22; i <= 30; ++i) add(i - 1, i);
  add(12, 31);
  for (Id i = 32; i <= 35; ++i) add(i - 1, i);
  d.lines[15].b_us = 40.0;  // 15 -- 16
  Line& m = d.lines[27];    // 27 -- 28: an untransposed matrix line
  m.r_abc_ohm = Matrix3d::Constant(0.004) + Matrix3d::Identity() * 0.02;
  m.x_abc_ohm = Matrix3d::Constant(0.002) + Matrix3d::Identity() * 0.006;
  d.slack = {0, 1.0, 0.0};
  return d;
}

/// The full sweep (no chain collapsing) of `net` from the flat start, the voltages internal.
std::vector<Vector3c> full_sweep(const PhaseNetwork& pnet, const RowMatrixXd& p, const RowMatrixXd& q,
                                 const PowerFlowOptions& opt, int& iterations) {
  const Network& net = pnet.network();
  detail::SweepBranches<Matrix3c> arrays;
  for (std::size_t b = 0; b < net.branches().size(); ++b) {
    const PhaseBranch& y = pnet.branches()[b];
    detail::add_sweep_branch(arrays, net.branches()[b].from, y.ff, y.ft, y.tf, y.tt);
  }
  detail::SweepState<Vector3c> w(net.n_nodes());
  for (Index k = 0; k < net.n_nodes(); ++k) {
    w.v[k] = pnet.flat_start_pu().segment<3>(3 * k);
    const Index pos = net.order()[k];
    for (int ph = 0; ph < 3; ++ph) w.s[k][ph] = Complex(p(pos, ph), q(pos, ph)) / (1000.0 * kBaseMva / 3.0);
    w.loaded[k] = k > 0 && !w.s[k].isZero(0.0);
  }
  // The fixture has chains to collapse: kept are the slack, the branchings (5, 12), the ends of
  // the shunt line (15, 16), the loaded nodes and the leaves; the matrix line (27 -- 28) is
  // shunt-free, so it is summed into its chain like the sequence-data lines.
  detail::ChainCollapse<Matrix3c, Vector3c> collapse(arrays);
  collapse.build(w.loaded);
  EXPECT_LE(collapse.kept().size(), 16u);
  const detail::SweepCoreOutcome out = detail::run_sweep(arrays, w, opt);
  EXPECT_EQ(out.status, PowerFlowStatus::Converged);
  iterations = out.iterations;
  return w.v;
}

TEST(SweepCore, ChainCollapsedSweepEqualsTheFullSweep) {
  const Network net = Network::build(chain_feeder());
  const PhaseNetwork pnet(net);
  RowMatrixXd p = RowMatrixXd::Zero(36, 3), q = RowMatrixXd::Zero(36, 3);
  p(20, 0) = -6.0;   // trunk end
  p(8, 1) = -4.0;    // trunk middle
  p(25, 2) = -5.0;   // branch middle
  p(35, 1) = -3.0;   // branch end
  p(30, 0) = 2.0;    // generation at a leaf
  p.row(33).setConstant(-1.5);  // three-phase, chain middle
  q = 0.3 * p;
  for (double tol : {1e-10, 1e-12}) {
    PowerFlowOptions opt = method(PowerFlowMethod::Sweep);
    opt.tol_pu = tol;
    int iterations = 0;
    const std::vector<Vector3c> ref = full_sweep(pnet, p, q, opt, iterations);
    const PowerFlowResult3 r = solve_power_flow_3ph(pnet, p, q, opt);
    ASSERT_TRUE(r.converged());
    EXPECT_EQ(r.iterations, iterations);
    for (Index k = 0; k < net.n_nodes(); ++k)
      for (int ph = 0; ph < 3; ++ph) {
        const Index pos = net.order()[k];
        EXPECT_NEAR(r.vm_pu(pos, ph), std::abs(ref[k][ph]), 1e-12 * std::abs(ref[k][ph])) << pos;
        const double flat = std::arg(pnet.flat_start_pu()[3 * k + ph]);
        EXPECT_NEAR(std::remainder(r.va_deg(pos, ph) * kPi / 180.0 - std::arg(ref[k][ph]), 2 * kPi), 0.0, 1e-12)
            << pos << " " << flat;
      }
  }
}

}  // namespace
