// The chain reduction (chain_reduction.hpp): the reduced model reaches the unreduced model's
// optimum, reports per element of the full network, maps re-check violations onto the model
// and keeps solver points usable across both models.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "dercoord/chain_reduction.hpp"
#include "dercoord/coordination.hpp"
#include "coordination_fixtures.hpp"

namespace dercoord {
namespace {

using namespace dercoord::testing;

/// 20 kV slack -- 400 kVA transformer -- busbar 0 -- trunk 0..30 of 30 sections (one inner
/// section rated 120 A, the others 200 A), a branch point at node 15 (a household) with a side
/// chain 15, 31..45; PV at the trunk's far end (reverse flow, over-voltage) and EVs at the
/// side chain's end (under-voltage). Every section has line charging.
Case stress_case() {
  NetworkData d = small_lv_grid();
  d.nodes = {lv_node(100, 20.0)};
  d.lines.clear();
  for (Id i = 0; i <= 45; ++i) d.nodes.push_back(lv_node(i));
  for (Id i = 0; i < 30; ++i) {
    d.lines.push_back(cable(1000 + i, i, i + 1, 0.012, 0.005, i == 7 ? 120.0 : 200.0));
  }
  d.lines.push_back(cable(1030, 15, 31, 0.012, 0.005, 200.0));
  for (Id i = 31; i < 45; ++i) d.lines.push_back(cable(1000 + i, i, i + 1, 0.012, 0.005, 200.0));
  d.lines.back().b_us = 30.0;
  std::vector<Household> hh;
  Household mid = household(1, 15, 1.5, 0.3);
  mid.ev = ev(3.68, 0.3);
  hh.push_back(mid);
  for (Id k = 0; k < 3; ++k) {
    Household h = household(10 + k, 30, 0.3, 0.05);
    h.pv = pv(16.0, 17.0, 0.9);
    hh.push_back(h);
  }
  for (Id k = 0; k < 2; ++k) {
    Household h = household(20 + k, 45, 1.0, 0.2);
    h.ev = ev(11.0, 0.2 + 0.3 * k, 11.0);
    h.hp = hp(2.0, 4.0, 0.5);
    hh.push_back(h);
  }
  Case c = make_case(d, hh);
  c.limits.v_min_pu = 0.97;
  c.limits.v_max_pu = 1.03;
  return c;
}

CoordinationOptions with_reduction(bool on) {
  CoordinationOptions o;
  o.reduce_chains = on;
  return o;
}

void expect_same_optimum(const CoordinationResult& full, const CoordinationResult& reduced) {
  ASSERT_TRUE(solve_usable(full.status));
  ASSERT_TRUE(solve_usable(reduced.status));
  EXPECT_NEAR(reduced.objective.total_eur_per_h, full.objective.total_eur_per_h,
              1e-6 * std::abs(full.objective.total_eur_per_h));
  ASSERT_EQ(reduced.setpoints.size(), full.setpoints.size());
  for (std::size_t k = 0; k < full.setpoints.size(); ++k) {
    EXPECT_NEAR(reduced.setpoints[k].p_ev_kw, full.setpoints[k].p_ev_kw, 1e-4) << k;
    EXPECT_NEAR(reduced.setpoints[k].q_ev_kvar, full.setpoints[k].q_ev_kvar, 1e-4) << k;
    EXPECT_NEAR(reduced.setpoints[k].p_pv_kw, full.setpoints[k].p_pv_kw, 1e-4) << k;
    EXPECT_NEAR(reduced.setpoints[k].q_pv_kvar, full.setpoints[k].q_pv_kvar, 1e-4) << k;
    EXPECT_NEAR(reduced.setpoints[k].p_hp_kw, full.setpoints[k].p_hp_kw, 1e-4) << k;
  }
}

TEST(ChainReduction, StressFeederReachesTheUnreducedOptimum) {
  const Case c = stress_case();
  const Network net = Network::build(c.network);
  const CoordinationResult full = coordinate(net, c, with_reduction(false));
  const CoordinationResult reduced = coordinate(net, c, with_reduction(true));
  expect_same_optimum(full, reduced);
  // The step is not trivial: PV at the far end and EVs at the side chain are both curtailed.
  EXPECT_GT(full.objective.pv_eur_per_h, 0.0);
  EXPECT_GT(full.objective.ev_eur_per_h, 0.0);
  // Kept: slack, busbar, branch point 15, the chain ends 30 and 45, node 44 before the
  // charged section.
  EXPECT_EQ(reduced.model_nodes, 6);
  EXPECT_EQ(reduced.model_branches, 5);
  EXPECT_EQ(reduced.network_nodes, net.n_nodes());
  EXPECT_EQ(reduced.network_branches, net.n_branches());
  EXPECT_EQ(full.model_nodes, net.n_nodes());
  // The re-check ran on the full network and every element is reported.
  EXPECT_EQ(reduced.power_flow.vm_pu.size(), net.n_nodes());
  ASSERT_EQ(reduced.socp_vm_pu.size(), net.n_nodes());
  ASSERT_EQ(reduced.socp_loading_percent.size(), net.n_branches());
  // Inner nodes' voltages interpolated from the chain's current match the full model's own.
  for (Index k = 0; k < net.n_nodes(); ++k) {
    EXPECT_NEAR(reduced.socp_vm_pu[k], full.socp_vm_pu[k], 2e-5) << "node " << k;
  }
  for (Index k = 0; k < net.n_branches(); ++k) {
    EXPECT_NEAR(reduced.socp_loading_percent[k], full.socp_loading_percent[k], 0.05)
        << "branch " << k;
  }
}

TEST(ChainReduction, MergesOnlyInjectionFreeLineChains) {
  const Case c = stress_case();
  const Network net = Network::build(c.network);
  const auto red = reduce_chains(net, c.households, ConeForm::Product);
  ASSERT_TRUE(red);
  Index merged_sections = 0, transformers = 0;
  for (Index b = 0; b < red->net.n_branches(); ++b) {
    const BranchPu& br = red->net.branches()[b];
    if (br.kind == BranchKind::Transformer) {
      ++transformers;
      EXPECT_EQ(red->segments[b].size(), 1u);
      continue;
    }
    merged_sections += static_cast<Index>(red->segments[b].size());
    // Series impedance summed over the segments, rating the tightest.
    Complex z{0.0, 0.0};
    double i_max = 1e300;
    for (Index s : red->segments[b]) {
      z += net.branches()[s].z_pf_pu;
      i_max = std::min(i_max, net.branches()[s].i_max_from_a);
    }
    EXPECT_NEAR(std::abs(br.z_pf_pu - z), 0.0, 1e-12 * std::abs(z));
    EXPECT_DOUBLE_EQ(br.i_max_from_a, i_max);
  }
  EXPECT_EQ(transformers, 1);
  EXPECT_EQ(merged_sections, net.n_lines());
  // The charged section 44-45 stays a branch of its own.
  const Index charged = net.branch_of_element()[net.n_lines() - 1];
  EXPECT_EQ(red->segments[red->model_branch[charged]].size(), 1u);
  // No chain, nothing to reduce: the plain model runs.
  std::vector<Household> everywhere;
  for (Id k = 1; k <= 5; ++k) everywhere.push_back(household(k, k, 1.0, 0.1));
  const Case small = make_case(small_lv_grid(), everywhere);
  EXPECT_FALSE(reduce_chains(Network::build(small.network), small.households, ConeForm::Product));
}

TEST(ChainReduction, AnInnerNodeViolationTightensTheNearerChainEnd) {
  const Case c = stress_case();
  const Network net = Network::build(c.network);
  const auto red = reduce_chains(net, c.households, ConeForm::Product);
  ASSERT_TRUE(red);
  const CoordinationOptions opt = with_reduction(true);
  ReducedDistFlowModel model(net, c, *red, opt);
  const QcqpStepData before = model.step_data();
  // Node 28 (two sections from the trunk's end 30) and node 3 (nearer the busbar 0).
  auto over = [&](Id id, double vm) {
    const Index pos = net.node_position(id, "test");
    return Violation{ViolationKind::OverVoltage, pos, id, vm, c.limits.v_max_pu};
  };
  const double vmax = c.limits.v_max_pu;
  model.tighten({over(28, vmax + 0.005), over(27, vmax + 0.002), over(3, vmax + 0.001)}, {});
  const QcqpStepData after = model.step_data();
  auto band_hi = [&](const QcqpStepData& d, Id id) {
    const Index ri = red->net.internal_of_node()[red->net.node_position(id, "test")];
    return std::sqrt(d.g_hi[red->structure.row_v_band[ri]]);
  };
  // The worst of the two on the chain end 30 tightens it once, by its own excess.
  EXPECT_NEAR(band_hi(after, 30), vmax - 0.005 - opt.tighten_margin_vm_pu, 1e-12);
  EXPECT_NEAR(band_hi(after, 0), vmax - 0.001 - opt.tighten_margin_vm_pu, 1e-12);
  EXPECT_DOUBLE_EQ(band_hi(after, 15), band_hi(before, 15));
}

TEST(ChainReduction, SolverPointsCarryOverBetweenReducedAndFullModels) {
  const Case c = stress_case();
  const Network net = Network::build(c.network);
  const CoordinationResult reduced = coordinate(net, c, with_reduction(true));
  const CoordinationResult full = coordinate(net, c, with_reduction(false));
  ASSERT_FALSE(reduced.solver_point.empty());
  // The reduced model's point keys the full network's elements: the full model takes it.
  const CoordinationResult full_warm =
      coordinate(net, c, with_reduction(false), &reduced.solver_point);
  EXPECT_TRUE(full_warm.warm_start_note.empty()) << full_warm.warm_start_note;
  expect_same_optimum(full, full_warm);
  const CoordinationResult reduced_warm =
      coordinate(net, c, with_reduction(true), &full.solver_point);
  EXPECT_TRUE(reduced_warm.warm_start_note.empty()) << reduced_warm.warm_start_note;
  expect_same_optimum(full, reduced_warm);
  EXPECT_TRUE(reduced_warm.rounds.front().warm_started);
}

TEST(ChainReduction, AStructureBuildsItsReductionOnceAndKeepsIt) {
  const Case c = stress_case();
  const Network net = Network::build(c.network);
  const SocpStructure s = build_socp_structure(net, c.households);
  const CoordinationResult first = coordinate(net, c, s, with_reduction(true));
  ASSERT_TRUE(s.chain_reduction && s.chain_reduction->value);
  const ChainReduction* built = s.chain_reduction->value.get();
  const CoordinationResult second = coordinate(net, c, s, with_reduction(true));
  EXPECT_EQ(s.chain_reduction->value.get(), built);
  EXPECT_EQ(second.structure_builds, 0);
  EXPECT_EQ(second.model_nodes, 6);
  EXPECT_DOUBLE_EQ(second.objective.total_eur_per_h, first.objective.total_eur_per_h);
}

}  // namespace
}  // namespace dercoord
