// Numerical edge cases and bad input at the CLI (issue 5; docs/bad_input.md).
// Cases are built as JSON so the tests go through the same reader as a DSO's data.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "dercoord/case.hpp"
#include "dercoord/case_io.hpp"
#include "dercoord/errors.hpp"
#include "dercoord/power_flow.hpp"

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

const std::string kData = DERCOORD_TEST_DATA_DIR;
const std::string kCli = DERCOORD_CLI_PATH;

/// A 0.4 kV feeder 0 - 1 - ... - n-1 with `p_kw` of load at every node but the slack.
json chain(int n, double r_ohm, double x_ohm, double p_kw) {
  json j = {{"format", "dercoord-case"}, {"version", 1}, {"slack", {{"node", 0}}}};
  for (int i = 0; i < n; ++i) j["nodes"].push_back({{"id", i}, {"vn_kv", 0.4}});
  for (int i = 0; i + 1 < n; ++i)
    j["lines"].push_back({{"id", i}, {"from_node", i}, {"to_node", i + 1}, {"r_ohm", r_ohm},
                          {"x_ohm", x_ohm}, {"i_max_a", 1000.0}});
  for (int i = 1; i < n; ++i) j["households"].push_back({{"id", i}, {"node", i}, {"p_load_kw", p_kw}});
  return j;
}

struct Solved {
  dercoord::Network net;
  dercoord::PowerFlowResult pf;
};

/// Read, build and solve at the schedules (base loads only here).
Solved solve(const json& j) {
  const dercoord::Case c = dercoord::read_case(j);
  dercoord::Network net = dercoord::Network::build(c.network);
  std::vector<dercoord::HouseholdSetpoint> sched(c.households.size());
  dercoord::VectorXd p, q;
  dercoord::node_injections(net, c.households, sched, p, q);
  dercoord::PowerFlowResult pf = dercoord::solve_power_flow(net, p, q, c.power_flow);
  return {std::move(net), std::move(pf)};
}

TEST(EdgeCases, NearZeroImpedanceConvergesToTheParentVoltage) {
  for (double r : {1e-9, 1e-12, 1e-300}) {
    SCOPED_TRACE(r);
    const Solved s = solve(chain(3, r, 0.0, 5.0));
    ASSERT_TRUE(s.pf.converged()) << dercoord::to_string(s.pf.status);
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(s.pf.vm_pu[i], 1.0, 1e-9);
    EXPECT_TRUE(s.pf.loading_percent.allFinite());
  }
}

TEST(EdgeCases, LongWeakFeederIsNotConvergedWithItsIterationCount) {
  const Solved s = solve(chain(200, 0.02, 0.01, 2.0));
  EXPECT_FALSE(s.pf.converged());
  EXPECT_GE(s.pf.iterations, 1);
  const json out = dercoord::power_flow_result_to_json(s.net, s.pf, {});
  EXPECT_TRUE(out["nodes"].is_null());
  EXPECT_TRUE(out["summary"]["losses_kw"].is_null());
  EXPECT_EQ(out["summary"]["iterations"], s.pf.iterations);
  EXPECT_FALSE(out["summary"]["converged"].get<bool>());
}

TEST(EdgeCases, AllZeroStepIsFlat) {
  const Solved s = solve(chain(5, 0.1, 0.05, 0.0));
  ASSERT_TRUE(s.pf.converged());
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(s.pf.vm_pu[i], 1.0, 1e-12);
  EXPECT_NEAR(s.pf.losses_kw, 0.0, 1e-12);
}

// ---------------------------------------------------------------------------------------------
// The CLI on every bad input: exit 1, one line on stderr, no output file.

std::string quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

std::string read_text(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

class CliBadInput : public ::testing::Test {
 protected:
  void SetUp() override {
    if (kCli.empty()) GTEST_SKIP() << "dercoord_cli is not built";
    dir_ = fs::temp_directory_path() / ("dercoord_edge_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }

  /// Runs the CLI on `input` with -o; checks exit code 1, one stderr line, no file left.
  void expect_rejected(const std::string& input, const std::string& contains) {
    const fs::path out = dir_ / "result.json", err = dir_ / "stderr.txt";
    const std::string cmd = quote(kCli) + " " + quote(input) + " -o " + quote(out.string()) +
                            " >/dev/null 2>" + quote(err.string());
    const int status = std::system(cmd.c_str());
    ASSERT_TRUE(WIFEXITED(status));
    EXPECT_EQ(WEXITSTATUS(status), 1);
    const std::string text = read_text(err);
    EXPECT_EQ(text.rfind("dercoord_cli: error: ", 0), 0u) << text;
    EXPECT_EQ(text.find('\n'), text.size() - 1) << "not one line: " << text;
    EXPECT_NE(text.find(contains), std::string::npos) << text;
    EXPECT_FALSE(fs::exists(out));
    // Nothing else either: the temporary file must be gone too.
    std::size_t left = 0;
    for (const auto& e : fs::directory_iterator(dir_)) left += e.path() != err;
    EXPECT_EQ(left, 0u);
  }

  fs::path dir_;
};

TEST_F(CliBadInput, EveryBadInputExitsOneWithOneLineAndNoFile) {
  const json expected = json::parse(read_text(kData + "/bad_input/expected.json"))["files"];
  for (const auto& item : expected.items()) {
    SCOPED_TRACE(item.key());
    expect_rejected(kData + "/bad_input/" + item.key(), item.value()["message"].get<std::string>());
  }
}

TEST_F(CliBadInput, EveryTopologyErrorExitsOneNamingTheElement) {
  const json expected = json::parse(read_text(kData + "/bad_topology/expected.json"))["files"];
  ASSERT_GE(expected.size(), 4u);
  for (const auto& item : expected.items()) {
    SCOPED_TRACE(item.key());
    expect_rejected(kData + "/bad_topology/" + item.key(), item.value()["element"].get<std::string>());
  }
}

TEST(BadTopology, EveryFileIsATopologyErrorNamingItsElement) {
  const json expected = json::parse(read_text(kData + "/bad_topology/expected.json"))["files"];
  for (const auto& item : expected.items()) {
    SCOPED_TRACE(item.key());
    try {
      dercoord::read_case_file(kData + "/bad_topology/" + item.key());
      ADD_FAILURE() << "accepted";
    } catch (const dercoord::TopologyError& e) {
      EXPECT_EQ(e.element(), item.value()["element"].get<std::string>()) << e.what();
      EXPECT_NE(std::string(e.what()).find(item.value()["message"].get<std::string>()),
                std::string::npos)
          << e.what();
    }
  }
}

}  // namespace
