// Tests of the JSON case reader (case_io.hpp: first-error and collect modes) and the result
// writer (result_json.hpp).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>

#include "dercoord/case_io.hpp"
#include "dercoord/errors.hpp"
#include "dercoord/household.hpp"
#include "dercoord/power_flow.hpp"

namespace {

using dercoord::InputError;
using nlohmann::json;

const std::string kData = DERCOORD_TEST_DATA_DIR;

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

json load_json(const std::string& path) { return json::parse(read_text(path)); }

/// The smallest valid case: two nodes and a line; tests add to it.
json minimal_case() {
  return {{"format", "dercoord-case"},
          {"version", 1},
          {"nodes", {{{"id", 0}, {"vn_kv", 0.4}}, {{"id", 1}, {"vn_kv", 0.4}}}},
          {"slack", {{"node", 0}}},
          {"lines",
           {{{"id", 0}, {"from_node", 0}, {"to_node", 1}, {"r_ohm", 0.1}, {"x_ohm", 0.05},
             {"i_max_a", 100.0}}}}};
}

/// The InputError `read_case(j)` throws (fails the test if it throws nothing).
InputError input_error_of(const json& j) {
  try {
    dercoord::read_case(j);
  } catch (const InputError& e) {
    return e;
  }
  ADD_FAILURE() << "no InputError for " << j.dump();
  return InputError("", "");
}

TEST(CaseIo, ReadsEveryFieldOfThreeBus) {
  const dercoord::Case c = dercoord::read_case_file(kData + "/cases/three_bus/case.json");
  EXPECT_EQ(c.name, "three_bus");
  EXPECT_EQ(c.network.f_hz, 50.0);
  ASSERT_EQ(c.network.nodes.size(), 3u);
  EXPECT_EQ(c.network.nodes[2].id, 3);
  EXPECT_EQ(c.network.nodes[0].vn_kv, 20.0);
  EXPECT_EQ(c.network.nodes[1].name, "LV busbar");
  EXPECT_EQ(c.network.slack.node, 1);
  EXPECT_EQ(c.network.slack.vm_pu, 1.02);
  ASSERT_EQ(c.network.lines.size(), 1u);
  const dercoord::Line& l = c.network.lines[0];
  EXPECT_EQ(l.from_node, 2);
  EXPECT_EQ(l.to_node, 3);
  EXPECT_EQ(l.r_ohm, 0.0642);
  EXPECT_EQ(l.x_ohm, 0.0251);
  EXPECT_EQ(l.b_us, 0.84);
  EXPECT_EQ(l.i_max_a, 142.0);
  ASSERT_EQ(c.network.transformers.size(), 1u);
  const dercoord::Transformer& t = c.network.transformers[0];
  EXPECT_EQ(t.sn_kva, 250.0);
  EXPECT_EQ(t.vn_lv_kv, 0.4);
  EXPECT_EQ(t.vkr_percent, 1.2);
  EXPECT_EQ(t.pfe_kw, 0.6);
  EXPECT_EQ(t.i0_percent, 0.24);
  EXPECT_EQ(t.shift_deg, 150.0);
  ASSERT_EQ(c.households.size(), 3u);
  const dercoord::Household& h = c.households[0];
  EXPECT_EQ(h.id, 10);
  EXPECT_EQ(h.name, "house A");
  EXPECT_EQ(h.q_load_kvar, 0.3);
  ASSERT_TRUE(h.pv && h.ev && h.hp);
  EXPECT_EQ(h.pv->p_fore_kw, 3.2);
  EXPECT_EQ(h.ev->s_kva, 11.0);
  EXPECT_EQ(h.ev->soc, 0.25);
  EXPECT_EQ(h.hp->p_set_kw, 2.0);
  EXPECT_EQ(h.hp->temp_dev_degc, -1.0);
  EXPECT_FALSE(c.households[1].pv.has_value());
  EXPECT_FALSE(c.households[1].hp.has_value());
  EXPECT_EQ(c.limits.v_min_pu, 0.92);
  EXPECT_EQ(c.limits.loading_max_percent, 90.0);
  EXPECT_EQ(c.costs.c0_ev, 1400.0);
  EXPECT_EQ(c.costs.c_hp_slope, 140.0);
  EXPECT_EQ(c.step.t, 40);
  EXPECT_EQ(c.power_flow.tol_pu, 1e-11);
  EXPECT_EQ(c.power_flow.max_iter, 50);
}

TEST(CaseIo, AbsentOptionalFieldsTakeTheStructDefaults) {
  json j = minimal_case();
  j["households"] = {{{"id", 5}, {"node", 1}, {"pv", json::object()}, {"ev", json::object()},
                      {"hp", {{"p_max_kw", 2.0}}}}};
  const dercoord::Case c = dercoord::read_case(j);
  EXPECT_EQ(c.name, "");
  EXPECT_EQ(c.network.slack.vm_pu, 1.0);
  EXPECT_EQ(c.network.lines[0].g_us, 0.0);
  EXPECT_TRUE(c.network.transformers.empty());
  const dercoord::Household& h = c.households.at(0);
  EXPECT_EQ(h.p_load_kw, 0.0);
  EXPECT_EQ(h.pv->s_kva, dercoord::PvSystem{}.s_kva);
  EXPECT_EQ(h.ev->s_kva, dercoord::EvCharger{}.s_kva);
  EXPECT_EQ(h.hp->pf, dercoord::HeatPump{}.pf);
  EXPECT_EQ(c.limits.v_max_pu, dercoord::Limits{}.v_max_pu);
  EXPECT_EQ(c.costs.c_pv, dercoord::CostParams{}.c_pv);
  EXPECT_EQ(c.step.t_max, dercoord::StepInfo{}.t_max);
  EXPECT_EQ(c.power_flow.max_iter, dercoord::PowerFlowOptions{}.max_iter);
}

TEST(CaseIo, MetaIsAllowedInEveryObject) {
  json j = minimal_case();
  const json meta = {{"pandapower", {{"table", "bus"}, {"index", 3}}}};
  j["meta"] = meta;
  j["nodes"][0]["meta"] = meta;
  j["slack"]["meta"] = meta;
  j["lines"][0]["meta"] = meta;
  j["households"] = {{{"id", 0}, {"node", 1}, {"meta", meta}, {"pv", {{"meta", meta}}}}};
  j["limits"] = {{"meta", meta}};
  EXPECT_NO_THROW(dercoord::read_case(j));
}

TEST(CaseIo, IntegralFloatIsAnInteger) {
  // JSON has one number type (JSON Schema's "integer" accepts 1.0 too).
  json j = minimal_case();
  j["nodes"][1]["id"] = 1.0;
  EXPECT_EQ(dercoord::read_case(j).network.nodes[1].id, 1);
}

TEST(CaseIo, LargeIdsSurvive) {
  json j = minimal_case();
  const std::int64_t big = std::numeric_limits<std::int64_t>::max();
  j["nodes"][1]["id"] = big;
  j["lines"][0]["to_node"] = big;
  EXPECT_EQ(dercoord::read_case(j).network.nodes[1].id, big);
  j["nodes"][1]["id"] = static_cast<std::uint64_t>(big) + 1u;
  const InputError e = input_error_of(j);
  EXPECT_EQ(e.path(), "nodes[1].id");
  EXPECT_NE(std::string(e.what()).find("integer out of range"), std::string::npos);
}

TEST(CaseIo, NonFiniteNumberBuiltInCppIsRejected) {
  // Parsed text cannot hold NaN, but a document built in code can.
  json j = minimal_case();
  j["lines"][0]["x_ohm"] = std::numeric_limits<double>::quiet_NaN();
  const InputError e = input_error_of(j);
  EXPECT_EQ(e.path(), "lines[0].x_ohm");
  EXPECT_STREQ(e.what(), "lines[0].x_ohm: must be a finite number");
}

TEST(CaseIo, FormatAndVersionComeBeforeUnknownFields) {
  json j = minimal_case();
  j["format"] = "something-else";
  j["bus"] = json::array();
  EXPECT_EQ(input_error_of(j).path(), "format");
}

TEST(CaseIo, UnknownFieldIsReportedBeforeTheMissingFieldItCauses) {
  json j = minimal_case();
  j["lines"][0].erase("i_max_a");
  j["lines"][0]["imax_a"] = 100.0;
  EXPECT_STREQ(input_error_of(j).what(), "lines[0].imax_a: unknown field");
}

TEST(CaseIo, ParseErrorNamesLineAndColumn) {
  try {
    dercoord::parse_case("{\n  \"format\": NaN\n}");
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(e.path(), "<input>");
    EXPECT_NE(std::string(e.what()).find("<input>: parse error at line 2, column"), std::string::npos)
        << e.what();
  }
}

TEST(CaseIo, NumberOverflowNamesItsPosition) {
  try {
    dercoord::parse_case("{\"format\": \"dercoord-case\",\n \"f_hz\": 1e999}");
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(e.path(), "<input>");
    EXPECT_NE(std::string(e.what()).find("line 2, column 10"), std::string::npos) << e.what();
  }
}

TEST(CaseIo, DuplicateKeyNamesItsPath) {
  const std::string text = R"({"format": "dercoord-case", "version": 1,
    "nodes": [{"id": 0, "vn_kv": 0.4}, {"id": 1, "vn_kv": 0.4, "meta": {"a": [1, {}]}, "id": 2}]})";
  try {
    dercoord::parse_case(text);
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_STREQ(e.what(), "nodes[1].id: duplicate key");
  }
}

TEST(CaseIo, MissingFileCannotBeOpened) {
  const std::string path = kData + "/no_such_case.json";
  try {
    dercoord::read_case_file(path);
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(e.path(), path);
    EXPECT_NE(std::string(e.what()).find("cannot open file"), std::string::npos);
  }
  try {
    dercoord::read_case_file(kData);
    FAIL() << "no error for a directory";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("cannot open file"), std::string::npos);
  }
}

TEST(CaseIo, LoopIsATopologyError) {
  json j = minimal_case();
  j["nodes"].push_back({{"id", 2}, {"vn_kv", 0.4}});
  j["lines"].push_back({{"id", 1}, {"from_node", 1}, {"to_node", 2}, {"r_ohm", 0.1}, {"x_ohm", 0.0}, {"i_max_a", 100}});
  j["lines"].push_back({{"id", 2}, {"from_node", 2}, {"to_node", 0}, {"r_ohm", 0.1}, {"x_ohm", 0.0}, {"i_max_a", 100}});
  EXPECT_THROW(dercoord::read_case(j), dercoord::TopologyError);
}

TEST(CaseIo, IslandIsATopologyError) {
  json j = minimal_case();
  j["nodes"].push_back({{"id", 2}, {"vn_kv", 0.4}});
  EXPECT_THROW(dercoord::read_case(j), dercoord::TopologyError);
}

TEST(CaseIo, CoordinationOptionsAreKeptRaw) {
  const json j = load_json(kData + "/cases/three_bus/case.json");
  const json raw = dercoord::read_coordination_options_raw(j);
  EXPECT_EQ(raw, j["coordination"]);
  EXPECT_EQ(dercoord::read_coordination_options_raw(minimal_case()), json::object());
  json bad = minimal_case();
  bad["coordination"] = 3;
  EXPECT_THROW(dercoord::read_coordination_options_raw(bad), InputError);
}

// Every file of tests/data/bad_input produces the error expected.json names for it, whether
// read from the file or parsed from text.
TEST(CaseIoBadInput, EveryFileProducesItsError) {
  const json expected = load_json(kData + "/bad_input/expected.json")["files"];
  ASSERT_GE(expected.size(), 40u);
  for (const auto& item : expected.items()) {
    SCOPED_TRACE(item.key());
    const std::string file = kData + "/bad_input/" + item.key();
    const json& want = item.value();
    ASSERT_EQ(want["error"], "InputError");
    const auto check = [&](auto&& read, const std::string& source) {
      try {
        read();
        ADD_FAILURE() << "accepted";
      } catch (const InputError& e) {
        const std::string path = want["path"].is_null() ? source : want["path"].get<std::string>();
        EXPECT_EQ(e.path(), path) << e.what();
        EXPECT_NE(std::string(e.what()).find(want["message"].get<std::string>()), std::string::npos)
            << e.what();
        EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << "not one line";
      }
    };
    check([&] { dercoord::read_case_file(file); }, file);
    check([&] { dercoord::parse_case(read_text(file)); }, "<input>");
  }
}

TEST(CaseIoBadInput, EveryFileIsListed) {
  const json expected = load_json(kData + "/bad_input/expected.json")["files"];
  for (const auto& entry : std::filesystem::directory_iterator(kData + "/bad_input")) {
    const std::string name = entry.path().filename().string();
    if (name != "expected.json") EXPECT_TRUE(expected.contains(name)) << name << " has no expectation";
  }
}

TEST(CaseIoBadInput, GoodCasesAreAccepted) {
  for (const char* name : {"two_bus", "three_bus"}) {
    SCOPED_TRACE(name);
    EXPECT_NO_THROW(dercoord::read_case_file(kData + "/cases/" + name + "/case.json"));
  }
}

// ---------------------------------------------------------------------------------------------
// Result writer.

struct Solved {
  dercoord::Case c;
  dercoord::Network net;
  dercoord::PowerFlowResult pf;
};

Solved solve_three_bus(const dercoord::PowerFlowOptions& opt) {
  dercoord::Case c = dercoord::read_case_file(kData + "/cases/three_bus/case.json");
  dercoord::Network net = dercoord::Network::build(c.network);
  std::vector<dercoord::HouseholdSetpoint> sp;
  for (const auto& h : c.households) sp.push_back(dercoord::scheduled_setpoint(h));
  dercoord::VectorXd p, q;
  dercoord::node_injections(net, c.households, sp, p, q);
  dercoord::PowerFlowResult pf = dercoord::solve_power_flow(net, p, q, opt);
  return {std::move(c), std::move(net), std::move(pf)};
}

TEST(ResultJson, ConvergedResultHasEveryNumber) {
  const Solved s = solve_three_bus({});
  ASSERT_TRUE(s.pf.converged());
  // A made-up violation on the transformer: element kind comes from the branch position.
  dercoord::Violation v{dercoord::ViolationKind::Overloading, 1, 0, 120.0, 100.0};
  const json j = dercoord::power_flow_result_to_json(s.net, s.pf, {v});
  EXPECT_EQ(j["format"], dercoord::kPowerFlowResultFormat);
  ASSERT_EQ(j["nodes"].size(), 3u);
  EXPECT_EQ(j["nodes"]["1"]["vm_pu"].get<double>(), s.pf.vm_pu[0]);
  EXPECT_EQ(j["nodes"]["3"]["va_deg"].get<double>(), s.pf.va_deg[2]);
  // Line 0 and transformer 0 share an id: separate objects keep both.
  EXPECT_EQ(j["lines"]["0"]["i_from_a"].get<double>(), s.pf.i_from_a[0]);
  EXPECT_EQ(j["transformers"]["0"]["p_from_kw"].get<double>(), s.pf.p_from_kw[1]);
  for (const char* k : {"i_from_a", "i_to_a", "loading_percent", "p_from_kw", "q_from_kvar",
                        "p_to_kw", "q_to_kvar"})
    EXPECT_TRUE(j["transformers"]["0"][k].is_number()) << k;
  const json& sum = j["summary"];
  EXPECT_EQ(sum["status"], "converged");
  EXPECT_EQ(sum["converged"], true);
  EXPECT_EQ(sum["losses_kw"].get<double>(), s.pf.losses_kw);
  EXPECT_EQ(sum["p_slack_kw"].get<double>(), s.pf.p_slack_kw);
  EXPECT_EQ(sum["q_slack_kvar"].get<double>(), s.pf.q_slack_kvar);
  EXPECT_EQ(sum["min_vm_pu"].get<double>(), std::min(s.pf.vm_pu[1], s.pf.vm_pu[2]));
  EXPECT_EQ(sum["max_vm_pu"].get<double>(), std::max(s.pf.vm_pu[1], s.pf.vm_pu[2]));
  EXPECT_EQ(sum["max_loading_percent"].get<double>(), s.pf.loading_percent.maxCoeff());
  ASSERT_EQ(sum["violations"].size(), 1u);
  EXPECT_EQ(sum["violations"][0],
            json({{"kind", "overloading"}, {"element", "transformer"}, {"id", 0}, {"value", 120.0},
                  {"limit", 100.0}}));
}

TEST(ResultJson, UnconvergedResultHasNoNumbers) {
  const Solved s = solve_three_bus({1e-15, 1});
  ASSERT_FALSE(s.pf.converged());
  const json j = dercoord::power_flow_result_to_json(s.net, s.pf, {});
  EXPECT_TRUE(j["nodes"].is_null());
  EXPECT_TRUE(j["lines"].is_null());
  EXPECT_TRUE(j["transformers"].is_null());
  const json& sum = j["summary"];
  EXPECT_EQ(sum["status"], dercoord::to_string(s.pf.status));
  EXPECT_EQ(sum["converged"], false);
  EXPECT_EQ(sum["iterations"], s.pf.iterations);
  for (const char* k : {"losses_kw", "p_slack_kw", "q_slack_kvar", "min_vm_pu", "max_vm_pu",
                        "max_loading_percent", "violations"})
    EXPECT_TRUE(sum[k].is_null()) << k;
}

// ---------------------------------------------------------------------------------------------
// Collect mode (case_problems) and the single read / validate / build (read_validated_case).

using dercoord::CaseProblem;
using dercoord::ProblemKind;

/// The minimal case with a household with an EV: every table the problems below touch.
json small_case() {
  json j = minimal_case();
  j["households"] = {{{"id", 7}, {"node", 1}, {"ev", {{"s_kva", 3.7}, {"p_sched_kw", 2.0}}}}};
  return j;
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
