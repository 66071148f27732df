// Network validation: every bad input names its element; topology is radial or rejected.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "dercoord/errors.hpp"
#include "dercoord/network.hpp"
#include "network_fixtures.hpp"

using namespace dercoord;

namespace {

template <typename E>
std::string build_error(const NetworkData& d) {
  try {
    Network::build(d);
  } catch (const E& e) {
    return e.what();
  }
  return "no error";
}

std::string input_error(const NetworkData& d) { return build_error<InputError>(d); }
std::string topology_error(const NetworkData& d) { return build_error<TopologyError>(d); }

}  // namespace

TEST(Network, OrdersBreadthFirstFromTheSlackWhateverTheInputOrder) {
  NetworkData d = test::three_bus();
  std::swap(d.nodes[0], d.nodes[2]);  // slack last in the input
  std::swap(d.lines[0], d.lines[1]);
  const Network net = Network::build(d);
  ASSERT_EQ(net.n_nodes(), 3);
  EXPECT_EQ(net.data().nodes[net.order()[0]].id, 0);
  EXPECT_EQ(net.data().nodes[net.order()[1]].id, 1);
  EXPECT_EQ(net.data().nodes[net.order()[2]].id, 2);
  for (const BranchPu& br : net.branches()) EXPECT_LT(br.from, br.to);
}

TEST(Network, LinePerUnitOnTheSystemBase) {
  const Network net = Network::build(test::two_bus());
  // z_base = 0.4^2 / 1 MVA = 0.16 ohm
  EXPECT_NEAR(net.branches()[0].r_pu, 0.1 / 0.16, 1e-15);
  EXPECT_NEAR(net.branches()[0].i_base_from_a, 1000.0 / (std::sqrt(3.0) * 0.4), 1e-9);
}

TEST(Network, TransformerSeriesImpedanceAsPandapower) {
  const Network net = Network::build(test::transformer_feeder());
  const BranchPu& br = net.branches()[0];
  // vk = 6 % on 0.4 MVA -> 0.15 pu on 1 MVA; vkr = 1.2 % -> 0.03 pu.
  EXPECT_NEAR(br.r_pu, 0.03, 1e-15);
  EXPECT_NEAR(br.x_pu, std::sqrt(0.15 * 0.15 - 0.03 * 0.03), 1e-15);
  EXPECT_NEAR(std::arg(br.ratio) * 180.0 / M_PI, 150.0, 1e-12);
}

TEST(Network, RejectsNegativeResistance) {
  NetworkData d = test::two_bus();
  d.lines[0].r_ohm = -0.1;
  EXPECT_EQ(input_error(d), "lines[0].r_ohm: must be finite and >= 0");
}

TEST(Network, RejectsNanReactance) {
  NetworkData d = test::two_bus();
  d.lines[0].x_ohm = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(input_error(d), "lines[0].x_ohm: must be finite and >= 0");
}

TEST(Network, RejectsZeroImpedance) {
  NetworkData d = test::two_bus();
  d.lines[0].r_ohm = 0.0;
  EXPECT_NE(input_error(d).find("lines[0].r_ohm: r_ohm and x_ohm are both 0"), std::string::npos);
}

TEST(Network, RejectsZeroRating) {
  NetworkData d = test::two_bus();
  d.lines[0].i_max_a = 0.0;
  EXPECT_EQ(input_error(d), "lines[0].i_max_a: must be finite and > 0");
}

TEST(Network, RejectsBadTransformerFields) {
  NetworkData d = test::transformer_feeder();
  d.transformers[0].sn_kva = -1.0;
  EXPECT_EQ(input_error(d), "transformers[0].sn_kva: must be finite and > 0");
  d = test::transformer_feeder();
  d.transformers[0].vkr_percent = 7.0;
  EXPECT_EQ(input_error(d), "transformers[0].vkr_percent: must be <= vk_percent");
  d = test::transformer_feeder();
  d.transformers[0].pfe_kw = -1.0;
  EXPECT_EQ(input_error(d), "transformers[0].pfe_kw: must be finite and >= 0");
}

TEST(Network, RejectsNonPositiveNominalVoltage) {
  NetworkData d = test::two_bus();
  d.nodes[1].vn_kv = 0.0;
  EXPECT_EQ(input_error(d), "nodes[1].vn_kv: must be finite and > 0");
}

TEST(Network, RejectsDuplicateNodeId) {
  NetworkData d = test::three_bus();
  d.nodes[2].id = 1;
  EXPECT_EQ(input_error(d), "nodes[2].id: duplicate id 1 (also nodes[1])");
}

TEST(Network, RejectsDuplicateLineId) {
  NetworkData d = test::three_bus();
  d.lines[1].id = 10;
  EXPECT_EQ(input_error(d), "lines[1].id: duplicate id 10 (also lines[0])");
}

TEST(Network, RejectsDanglingReference) {
  NetworkData d = test::two_bus();
  d.lines[0].to_node = 99;
  EXPECT_EQ(input_error(d), "lines[0].to_node: unknown node id 99");
  d = test::two_bus();
  d.slack.node = 42;
  EXPECT_EQ(input_error(d), "slack.node: unknown node id 42");
}

TEST(Network, RejectsBadSlackVoltage) {
  NetworkData d = test::two_bus();
  d.slack.vm_pu = 0.0;
  EXPECT_EQ(input_error(d), "slack.vm_pu: must be finite and > 0");
}

TEST(Network, RejectsLineBetweenVoltageLevels) {
  NetworkData d = test::two_bus();
  d.nodes[1].vn_kv = 10.0;
  EXPECT_NE(input_error(d).find("lines[0]: connects nodes of different nominal voltage"),
            std::string::npos);
}

TEST(Network, RejectsLoopNamingTheClosingBranch) {
  NetworkData d = test::three_bus();
  d.lines.push_back({12, 2, 0, 0.1, 0.0, 0.0, 0.0, 100.0, ""});
  const std::string msg = topology_error(d);
  EXPECT_NE(msg.find("closes a loop"), std::string::npos) << msg;
  EXPECT_NE(msg.find("lines["), std::string::npos) << msg;
}

TEST(Network, RejectsParallelBranchesAsALoop) {
  NetworkData d = test::two_bus();
  d.lines.push_back({11, 1, 0, 0.1, 0.0, 0.0, 0.0, 100.0, ""});
  EXPECT_NE(topology_error(d).find("lines[1] (id 11): closes a loop"), std::string::npos);
}

TEST(Network, RejectsIslandNamingTheNode) {
  NetworkData d = test::three_bus();
  d.nodes.push_back({7, 0.4, "island"});
  EXPECT_EQ(topology_error(d), "nodes[3] (id 7): has no path to the slack (an island)");
}

TEST(Network, RejectsTransformerFedFromItsLvSide) {
  NetworkData d = test::transformer_feeder();
  d.slack.node = 200;
  EXPECT_NE(topology_error(d).find("transformers[0] (id 1): is fed from its LV side"),
            std::string::npos);
}

TEST(Network, RejectsSelfLoopAndEmptyNetwork) {
  NetworkData d = test::two_bus();
  d.lines[0].to_node = 0;
  EXPECT_EQ(input_error(d), "lines[0].to_node: equals from_node (a self-loop)");
  EXPECT_EQ(input_error(NetworkData{}), "nodes: the network has no nodes");
}
