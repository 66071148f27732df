// Tests of the reader's collect-every-problem mode (case_problems) and of the single read /
// validate / build path (read_validated_case).
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "dercoord/case_io.hpp"
#include "dercoord/errors.hpp"
#include "dercoord/household.hpp"
#include "dercoord/power_flow.hpp"

namespace {

using dercoord::CaseProblem;
using dercoord::ProblemKind;
using nlohmann::json;

const std::string kData = DERCOORD_TEST_DATA_DIR;

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

/// Two nodes, a line and a household with an EV: every table the problems below touch.
json small_case() {
  return {{"format", "dercoord-case"},
          {"version", 1},
          {"nodes", {{{"id", 0}, {"vn_kv", 0.4}}, {{"id", 1}, {"vn_kv", 0.4}}}},
          {"slack", {{"node", 0}}},
          {"lines",
           {{{"id", 0}, {"from_node", 0}, {"to_node", 1}, {"r_ohm", 0.1}, {"x_ohm", 0.05},
             {"i_max_a", 100.0}}}},
          {"households", {{{"id", 7}, {"node", 1}, {"ev", {{"s_kva", 3.7}, {"p_sched_kw", 2.0}}}}}}};
}

std::vector<std::string> paths_of(const std::vector<CaseProblem>& ps) {
  std::vector<std::string> out;
  for (const CaseProblem& p : ps) out.push_back(p.path);
  return out;
}

TEST(CaseProblems, AValidCaseHasNone) {
  EXPECT_TRUE(dercoord::case_problems(small_case().dump()).empty());
  EXPECT_TRUE(dercoord::case_problems(read_text(kData + "/cases/three_bus/case.json")).empty());
}

TEST(CaseProblems, ThreeBadFieldsInThreeElementsGiveThreeEntries) {
  json j = small_case();
  j["nodes"][1]["vn_kv"] = "0.4";
  j["lines"][0]["r_ohm"] = true;
  j["households"][0]["ev"]["s_kva"] = nullptr;
  const auto ps = dercoord::case_problems(j.dump());
  ASSERT_EQ(ps.size(), 3u);
  EXPECT_EQ(ps[0].path, "nodes[1].vn_kv");
  EXPECT_EQ(ps[0].reason, "expected a number, got string");
  EXPECT_EQ(ps[1].path, "lines[0].r_ohm");
  EXPECT_EQ(ps[1].reason, "expected a number, got boolean");
  EXPECT_EQ(ps[2].path, "households[0].ev.s_kva");
  EXPECT_EQ(ps[2].reason, "expected a number, got null");
  for (const CaseProblem& p : ps) EXPECT_EQ(p.kind, ProblemKind::Input);
}

TEST(CaseProblems, ValueProblemsOfNetworkAndHouseholdsAreAllListed) {
  json j = small_case();
  j["slack"]["vm_pu"] = 0.0;
  j["lines"][0]["i_max_a"] = 0.0;
  j["households"][0]["ev"]["soc"] = 2.0;
  const auto ps = dercoord::case_problems(j.dump());
  EXPECT_EQ(paths_of(ps),
            (std::vector<std::string>{"slack.vm_pu", "lines[0].i_max_a", "households[0].ev.soc"}));
  ASSERT_EQ(ps.size(), 3u);
  EXPECT_EQ(ps[1].reason, "must be finite and > 0");
}

// A check that depends on a value already reported bad is skipped: it would only echo it.
TEST(CaseProblems, ABadValueIsReportedOnceNotAgainByTheChecksUsingIt) {
  json j = small_case();
  j["nodes"][0]["vn_kv"] = -0.4;          // not again as "different nominal voltage"
  j["lines"][0]["r_ohm"] = -1.0;
  j["lines"][0]["x_ohm"] = 0.0;           // not again as "both 0"
  j["households"][0]["ev"]["s_kva"] = 0;  // not again as "p_sched_kw above the rating"
  j["step"] = {{"t", 5}, {"t_max", 0}};   // not again as "t beyond t_max"
  EXPECT_EQ(paths_of(dercoord::case_problems(j.dump())),
            (std::vector<std::string>{"nodes[0].vn_kv", "lines[0].r_ohm",
                                      "households[0].ev.s_kva", "step.t_max"}));
}

TEST(CaseProblems, UnknownKeysAndAnElementThatIsNotAnObject) {
  json j = small_case();
  j["nodes"][0] = 5;                      // this element cannot be read at all
  j["nodes"][1]["colour"] = "red";        // reading goes on after an unknown key
  j["lines"][0].erase("i_max_a");
  const auto ps = dercoord::case_problems(j.dump());
  EXPECT_EQ(paths_of(ps), (std::vector<std::string>{"nodes[0]", "nodes[1].colour", "lines[0].i_max_a"}));
  ASSERT_EQ(ps.size(), 3u);
  EXPECT_EQ(ps[0].reason, "expected an object, got number");
  EXPECT_EQ(ps[2].reason, "required field missing");
}

TEST(CaseProblems, TopologyIsCheckedWhenTheTablesAreValid) {
  json j = small_case();
  j["nodes"].push_back({{"id", 2}, {"vn_kv", 0.4}});  // an island
  j["households"][0]["ev"]["pf_min"] = 0.0;
  const auto ps = dercoord::case_problems(j.dump());
  ASSERT_EQ(ps.size(), 2u);
  EXPECT_EQ(ps[0].kind, ProblemKind::Topology);
  EXPECT_EQ(ps[0].path, "nodes[2] (id 2)");
  EXPECT_EQ(ps[0].reason, "has no path to the slack (an island)");
  EXPECT_EQ(ps[1].kind, ProblemKind::Input);
  EXPECT_EQ(ps[1].path, "households[0].ev.pf_min");

  j["lines"][0]["x_ohm"] = -1.0;  // a bad table: its topology is not judged
  EXPECT_EQ(paths_of(dercoord::case_problems(j.dump())),
            (std::vector<std::string>{"lines[0].x_ohm", "households[0].ev.pf_min"}));
}

TEST(CaseProblems, SyntaxAndFormatStopTheReading) {
  auto ps = dercoord::case_problems("{\"format\": ", "case.json");
  ASSERT_EQ(ps.size(), 1u);
  EXPECT_EQ(ps[0].path, "case.json");
  EXPECT_NE(ps[0].reason.find("parse error at line 1"), std::string::npos) << ps[0].reason;

  json j = small_case();
  j["version"] = 2;
  j["bus"] = json::array();
  ps = dercoord::case_problems(j.dump());
  ASSERT_EQ(ps.size(), 1u);
  EXPECT_EQ(ps[0].path, "version");
}

// The first problem collected is the error the first-error reader throws, for every file of the
// bad-input corpus: one code path, two modes.
TEST(CaseProblems, TheFirstIsTheReadersErrorForEveryBadInputFile) {
  const json expected = json::parse(read_text(kData + "/bad_input/expected.json"))["files"];
  for (const auto& item : expected.items()) {
    SCOPED_TRACE(item.key());
    const std::string text = read_text(kData + "/bad_input/" + item.key());
    const auto ps = dercoord::case_problems(text);
    ASSERT_FALSE(ps.empty());
    try {
      dercoord::parse_validated_case(text);
      ADD_FAILURE() << "accepted";
    } catch (const dercoord::InputError& e) {
      EXPECT_EQ(ps[0].path, e.path());
      EXPECT_EQ(ps[0].reason, e.reason());
      EXPECT_EQ(ps[0].kind, ProblemKind::Input);
    }
  }
}

TEST(CaseProblems, TheFirstIsTheTopologyErrorForEveryBadTopologyFile) {
  const json expected = json::parse(read_text(kData + "/bad_topology/expected.json"))["files"];
  for (const auto& item : expected.items()) {
    SCOPED_TRACE(item.key());
    const auto ps = dercoord::case_problems(read_text(kData + "/bad_topology/" + item.key()));
    ASSERT_FALSE(ps.empty());
    EXPECT_EQ(ps[0].kind, ProblemKind::Topology);
    EXPECT_EQ(ps[0].path, item.value()["element"].get<std::string>());
    EXPECT_NE(ps[0].reason.find(item.value()["message"].get<std::string>()), std::string::npos);
  }
}

// ---------------------------------------------------------------------------------------------
// One read, one build.

TEST(ValidatedCase, TheReaderReturnsAUsableNetwork) {
  const dercoord::ValidatedCase v =
      dercoord::read_validated_case_file(kData + "/cases/three_bus/case.json");
  EXPECT_EQ(v.network.n_nodes(), static_cast<dercoord::Index>(v.case_data.network.nodes.size()));
  EXPECT_EQ(v.network.n_transformers(), 1);
  EXPECT_EQ(v.network.data().slack.node, v.case_data.network.slack.node);
  EXPECT_TRUE(v.coordination_raw.is_object());

  std::vector<dercoord::HouseholdSetpoint> sched;
  for (const auto& h : v.case_data.households) sched.push_back(dercoord::scheduled_setpoint(h));
  dercoord::VectorXd p_kw, q_kvar;
  dercoord::node_injections(v.network, v.case_data.households, sched, p_kw, q_kvar);
  const auto pf = dercoord::solve_power_flow_auto(v.network, p_kw, q_kvar, v.case_data.power_flow);
  EXPECT_TRUE(pf.converged());
  EXPECT_EQ(pf.vm_pu.size(), v.network.n_nodes());
}

TEST(ValidatedCase, KeepsTheCoordinationObjectOfTheSameDocument) {
  json j = small_case();
  j["coordination"] = {{"tol", 1e-7}};
  const dercoord::ValidatedCase v = dercoord::read_validated_case(j);
  EXPECT_EQ(v.coordination_raw, (json{{"tol", 1e-7}}));
}

TEST(ValidatedCase, ThrowsTheFirstProblem) {
  json j = small_case();
  j["nodes"].push_back({{"id", 2}, {"vn_kv", 0.4}});
  EXPECT_THROW(dercoord::read_validated_case(j), dercoord::TopologyError);
  j["lines"][0]["x_ohm"] = -1.0;
  try {
    dercoord::read_validated_case(j);
    ADD_FAILURE() << "accepted";
  } catch (const dercoord::InputError& e) {
    EXPECT_EQ(e.path(), "lines[0].x_ohm");
    EXPECT_EQ(e.reason(), "must be finite and >= 0");
  }
}

}  // namespace
