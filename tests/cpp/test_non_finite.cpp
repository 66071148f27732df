// No engine returns `converged` with a number that is not finite, and the case's values are
// held to the ranges in which the per-unit system means something (docs/case_format.md,
// "Value ranges"). Before: a tap ratio or vn_kv of 1e-300 / 1e200 passed and Newton reported
// `converged` after 0 iterations with NaN voltages.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "dercoord/errors.hpp"
#include "dercoord/network.hpp"
#include "dercoord/newton_power_flow.hpp"
#include "dercoord/power_flow.hpp"
#include "network_fixtures.hpp"

using namespace dercoord;

namespace {

/// network_fixtures' 20 / 0.4 kV transformer feeder with a cable behind it: nodes[0] MV,
/// nodes[1] and nodes[2] LV, lines[0], transformers[0].
NetworkData feeder_with_transformer() {
  NetworkData d = test::transformer_feeder();
  d.nodes.push_back({300, 0.4, ""});
  d.lines = {{0, 200, 300, 0.0642, 0.0251, 0.0, 0.84, 142.0, ""}};
  return d;
}

std::string build_error(const NetworkData& d) {
  try {
    Network::build(d);
  } catch (const InputError& e) {
    return e.path() + ": " + e.reason();
  }
  return "accepted";
}

}  // namespace

TEST(ValueRanges, TapRatioAndNominalVoltagesOutsideThePhysicalRangeAreRejected) {
  NetworkData d = feeder_with_transformer();
  d.transformers[0].tap_ratio = 1e-300;
  EXPECT_NE(build_error(d).find("transformers[0].tap_ratio: must be within [0.5, 2]"), std::string::npos)
      << build_error(d);
  d.transformers[0].tap_ratio = 2.5;
  EXPECT_NE(build_error(d).find("transformers[0].tap_ratio"), std::string::npos);
  d = feeder_with_transformer();
  d.nodes[1].vn_kv = d.nodes[2].vn_kv = d.transformers[0].vn_lv_kv = 1e-300;
  EXPECT_NE(build_error(d).find("nodes[1].vn_kv: must be within [0.01, 1000] kV"), std::string::npos)
      << build_error(d);
  d = feeder_with_transformer();
  d.nodes[0].vn_kv = d.transformers[0].vn_hv_kv = 1e200;
  EXPECT_NE(build_error(d).find("nodes[0].vn_kv: must be within [0.01, 1000] kV"), std::string::npos);
  d = feeder_with_transformer();
  d.lines[0].x_ohm = 1e7;
  EXPECT_NE(build_error(d).find("lines[0].x_ohm: must be within [0, 1e+06] ohm"), std::string::npos);
  d = feeder_with_transformer();
  d.slack.vm_pu = 1e200;
  EXPECT_NE(build_error(d).find("slack.vm_pu"), std::string::npos);
  // The limits themselves are valid.
  d = feeder_with_transformer();
  d.nodes[0].vn_kv = d.transformers[0].vn_hv_kv = 1000.0;
  d.transformers[0].tap_ratio = 0.5;
  EXPECT_EQ(build_error(d), "accepted");
}

TEST(NonFinite, ANanMismatchNeverPassesTheNewtonConvergenceTest) {
  const Network net = Network::build(feeder_with_transformer());
  NewtonSolver solver(net);
  VectorXc s_pu = VectorXc::Zero(net.n_nodes());
  s_pu[2] = Complex(std::numeric_limits<double>::quiet_NaN(), 0.0);
  VectorXc v_pu = solver.flat_start_pu();
  PowerFlowOptions opt;
  const NewtonOutcome out = solver.solve(s_pu, v_pu, opt);
  EXPECT_NE(out.status, PowerFlowStatus::Converged) << "a NaN mismatch was taken for 0";
}

TEST(BatchMemory, ABatchWhoseResultsExceedTheLimitIsRefusedBeforeItAllocates) {
  const Network net = Network::build(feeder_with_transformer());
  // 3 nodes, 2 branches: 8 * (6 + 10 + 3) + 6 = 158 bytes a step; 4 GiB / 158 ~ 27e6 steps.
  const Eigen::Index steps = 40'000'000;
  // Zero-stride views of one row: the inputs cost nothing, the results would cost 6 GiB.
  const RowMatrixXd row = RowMatrixXd::Zero(1, 3);
  const Eigen::Map<const RowMatrixXd, 0, Eigen::OuterStride<>> p(row.data(), steps, 3,
                                                                 Eigen::OuterStride<>(0));
  try {
    solve_power_flow_batch_auto(net, p, p, PowerFlowOptions{});
    FAIL() << "accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.path(), "p_inj_kw");
    EXPECT_NE(e.reason().find("solve the steps in chunks"), std::string::npos) << e.reason();
  }
}
