// Tests of the reader's three-phase fields (docs/case_format.md, "Three-phase (unbalanced)
// cases"): every field read into its struct, the defaults leave a case as it was, and each
// bad value is an InputError naming its field, in first-error and collect mode alike.
#include <gtest/gtest.h>

#include <cmath>

#include <string>
#include <vector>

#include "dercoord/case_io.hpp"
#include "dercoord/errors.hpp"

namespace {

using namespace dercoord;
using nlohmann::json;

/// Slack -- Dyn transformer -- LV busbar -- line -- LV end, one household.
json base_case() {
  return json::parse(R"({
    "format": "dercoord-case", "version": 1,
    "nodes": [{"id": 1, "vn_kv": 20.0}, {"id": 2, "vn_kv": 0.4}, {"id": 3, "vn_kv": 0.4}],
    "slack": {"node": 1},
    "lines": [{"id": 0, "from_node": 2, "to_node": 3, "r_ohm": 0.06, "x_ohm": 0.025, "b_us": 0.8,
               "i_max_a": 142.0}],
    "transformers": [{"id": 0, "hv_node": 1, "lv_node": 2, "sn_kva": 250.0, "vn_hv_kv": 20.0,
                      "vn_lv_kv": 0.4, "vk_percent": 4.0, "vkr_percent": 1.2, "shift_deg": 150.0}],
    "households": [{"id": 10, "node": 3, "p_load_kw": 1.5,
                    "pv": {"s_kva": 4.5, "p_fore_kw": 3.0}, "ev": {"p_sched_kw": 2.0},
                    "hp": {"p_max_kw": 3.0}}]
  })");
}

/// The first problem's (path, reason) in collect mode, checked against first-error mode.
std::pair<std::string, std::string> problem_of(const json& j) {
  const std::vector<CaseProblem> all = case_problems(j.dump(), "<input>");
  if (all.empty()) {
    ADD_FAILURE() << "no problem for " << j.dump();
    return {};
  }
  try {
    read_case(j);
    ADD_FAILURE() << "read_case accepted " << j.dump();
  } catch (const InputError& e) {
    EXPECT_EQ(e.path(), all[0].path);
    EXPECT_EQ(e.reason(), all[0].reason);
  }
  return {all[0].path, all[0].reason};
}

void expect_problem(const json& j, const std::string& path, const std::string& reason_part) {
  const auto [p, reason] = problem_of(j);
  EXPECT_EQ(p, path) << reason;
  EXPECT_NE(reason.find(reason_part), std::string::npos) << p << ": " << reason;
}

TEST(CaseIo3ph, DefaultsLeaveTheCaseBalancedAndEveryOptionalEmpty) {
  const Case c = read_case(base_case());
  EXPECT_EQ(c.phase_model, PhaseModel::Balanced);
  const Line& l = c.network.lines[0];
  EXPECT_FALSE(l.r0_ohm || l.x0_ohm || l.g0_us || l.b0_us || l.r_abc_ohm || l.x_abc_ohm || l.b_abc_us);
  EXPECT_EQ(c.network.transformers[0].vector_group, VectorGroup::Dyn);
  EXPECT_FALSE(c.network.transformers[0].vk0_percent || c.network.transformers[0].vkr0_percent);
  EXPECT_EQ(c.households[0].phase, Phase::ABC);
  EXPECT_FALSE(c.households[0].pv->phase || c.households[0].ev->phase || c.households[0].hp->phase);
  EXPECT_FALSE(c.limits.vuf_max_percent);
}

TEST(CaseIo3ph, ReadsEveryThreePhaseField) {
  json j = base_case();
  j["phase_model"] = "unbalanced";
  j["lines"][0]["r0_ohm"] = 0.24;
  j["lines"][0]["x0_ohm"] = 0.1;
  j["lines"][0]["g0_us"] = 0.1;
  j["lines"][0]["b0_us"] = 0.5;
  j["transformers"][0]["vector_group"] = "YNyn";
  j["transformers"][0]["vk0_percent"] = 3.8;
  j["transformers"][0]["vkr0_percent"] = 1.0;
  j["households"][0]["phase"] = "b";
  j["households"][0]["ev"]["phase"] = "c";
  j["households"][0]["pv"]["phase"] = "abc";
  j["limits"] = {{"vuf_max_percent", 2.0}};
  const Case c = read_case(j);
  EXPECT_EQ(c.phase_model, PhaseModel::Unbalanced);
  EXPECT_EQ(*c.network.lines[0].r0_ohm, 0.24);
  EXPECT_EQ(*c.network.lines[0].x0_ohm, 0.1);
  EXPECT_EQ(*c.network.lines[0].g0_us, 0.1);
  EXPECT_EQ(*c.network.lines[0].b0_us, 0.5);
  EXPECT_EQ(c.network.transformers[0].vector_group, VectorGroup::YNyn);
  EXPECT_EQ(*c.network.transformers[0].vk0_percent, 3.8);
  EXPECT_EQ(*c.network.transformers[0].vkr0_percent, 1.0);
  EXPECT_EQ(c.households[0].phase, Phase::B);
  EXPECT_EQ(*c.households[0].ev->phase, Phase::C);
  EXPECT_EQ(*c.households[0].pv->phase, Phase::ABC);
  EXPECT_FALSE(c.households[0].hp->phase);
  EXPECT_EQ(*c.limits.vuf_max_percent, 2.0);

  json m = base_case();
  m["lines"][0]["r_abc_ohm"] = {{0.2, 0.05, 0.04}, {0.05, 0.2, 0.05}, {0.04, 0.05, 0.2}};
  m["lines"][0]["x_abc_ohm"] = {{0.1, 0.03, 0.02}, {0.03, 0.1, 0.03}, {0.02, 0.03, 0.1}};
  m["lines"][0]["b_abc_us"] = {{0.6, -0.1, -0.1}, {-0.1, 0.6, -0.1}, {-0.1, -0.1, 0.6}};
  const Case cm = read_case(m);
  EXPECT_EQ((*cm.network.lines[0].r_abc_ohm)(0, 2), 0.04);
  EXPECT_EQ((*cm.network.lines[0].x_abc_ohm)(2, 1), 0.03);
  EXPECT_EQ((*cm.network.lines[0].b_abc_us)(1, 0), -0.1);
}

TEST(CaseIo3ph, BadPhaseModelAndPhases) {
  json j = base_case();
  j["phase_model"] = "three_phase";
  expect_problem(j, "phase_model", "must be \"balanced\" or \"unbalanced\", got \"three_phase\"");
  j = base_case();
  j["households"][0]["phase"] = "ab";
  expect_problem(j, "households[0].phase", "must be \"a\", \"b\", \"c\" or \"abc\", got \"ab\"");
  for (const char* dev : {"pv", "ev", "hp"}) {
    j = base_case();
    j["households"][0][dev]["phase"] = "d";
    expect_problem(j, std::string("households[0].") + dev + ".phase",
                   "must be \"a\", \"b\", \"c\" or \"abc\", got \"d\"");
  }
  j = base_case();
  j["households"][0]["ev"]["phase"] = 1;
  expect_problem(j, "households[0].ev.phase", "expected a string");
}

TEST(CaseIo3ph, BadLineSequenceData) {
  for (const char* field : {"r0_ohm", "x0_ohm", "g0_us", "b0_us"}) {
    json j = base_case();
    j["lines"][0][field] = -1.0;
    expect_problem(j, std::string("lines[0].") + field, "must be finite and >= 0");
    j["lines"][0][field] = 2e6;
    expect_problem(j, std::string("lines[0].") + field, "must be within [0, 1e+06]");
    j["lines"][0][field] = "0.1";
    expect_problem(j, std::string("lines[0].") + field, "expected a number, got string");
  }
  json j = base_case();
  j["lines"][0]["r0_ohm"] = 0.0;
  j["lines"][0]["x0_ohm"] = 0.0;
  expect_problem(j, "lines[0].r0_ohm", "zero-sequence impedance r0_ohm + j x0_ohm is 0");
}

TEST(CaseIo3ph, BadPhaseFrameLineData) {
  const json good = {{0.2, 0.05, 0.04}, {0.05, 0.2, 0.05}, {0.04, 0.05, 0.2}};
  json j = base_case();
  j["lines"][0]["r_abc_ohm"] = {{0.2, 0.05, 0.04}, {0.06, 0.2, 0.05}, {0.04, 0.05, 0.2}};
  j["lines"][0]["x_abc_ohm"] = good;
  expect_problem(j, "lines[0].r_abc_ohm", "must be a symmetric 3x3 array");
  j["lines"][0]["r_abc_ohm"] = {{0.2, 0.05}, {0.05, 0.2}};
  expect_problem(j, "lines[0].r_abc_ohm", "must be a symmetric 3x3 array");
  j["lines"][0]["r_abc_ohm"] = 0.2;
  expect_problem(j, "lines[0].r_abc_ohm", "must be a symmetric 3x3 array");
  j["lines"][0]["r_abc_ohm"] = {{0.2, 0.05, "x"}, {0.05, 0.2, 0.05}, {0.04, 0.05, 0.2}};
  expect_problem(j, "lines[0].r_abc_ohm[0][2]", "expected a number, got string");

  j = base_case();
  j["lines"][0]["r_abc_ohm"] = good;
  expect_problem(j, "lines[0].x_abc_ohm", "required with r_abc_ohm");
  j["lines"][0]["x_abc_ohm"] = good;
  j["lines"][0]["r0_ohm"] = 0.2;
  expect_problem(j, "lines[0].r0_ohm", "not allowed together with r_abc_ohm");

  j = base_case();
  j["lines"][0]["b_abc_us"] = good;
  expect_problem(j, "lines[0].b_abc_us", "only allowed together with r_abc_ohm");

  j = base_case();
  j["lines"][0]["r_abc_ohm"] = {{-0.2, 0.0, 0.0}, {0.0, 0.2, 0.0}, {0.0, 0.0, 0.2}};
  j["lines"][0]["x_abc_ohm"] = good;
  expect_problem(j, "lines[0].r_abc_ohm", "self resistances (diagonal) must be >= 0");
  j["lines"][0]["r_abc_ohm"] = {{0.1, 0.1, 0.1}, {0.1, 0.1, 0.1}, {0.1, 0.1, 0.1}};
  j["lines"][0]["x_abc_ohm"] = {{0.1, 0.1, 0.1}, {0.1, 0.1, 0.1}, {0.1, 0.1, 0.1}};
  expect_problem(j, "lines[0].r_abc_ohm", "is singular");
  j["lines"][0]["x_abc_ohm"] = {{2e6, 0.0, 0.0}, {0.0, 0.1, 0.0}, {0.0, 0.0, 0.1}};
  expect_problem(j, "lines[0].x_abc_ohm", "every entry must be finite and within");
}

TEST(CaseIo3ph, BadTransformerPhaseData) {
  json j = base_case();
  j["transformers"][0]["vector_group"] = "Dyn5";
  expect_problem(j, "transformers[0].vector_group", "must be \"Dyn\" or \"YNyn\", got \"Dyn5\"");
  j = base_case();
  j["transformers"][0]["vk0_percent"] = 0.0;
  expect_problem(j, "transformers[0].vk0_percent", "must be finite and > 0");
  j["transformers"][0]["vk0_percent"] = 120.0;
  expect_problem(j, "transformers[0].vk0_percent", "must be within [0, 100] percent");
  j = base_case();
  j["transformers"][0]["vkr0_percent"] = -1.0;
  expect_problem(j, "transformers[0].vkr0_percent", "must be finite and >= 0");
  j["transformers"][0]["vkr0_percent"] = 5.0;  // above vk_percent (4), the default of vk0
  expect_problem(j, "transformers[0].vkr0_percent", "must be <= vk0_percent");
  j = base_case();
  j["transformers"][0]["vk0_percent"] = 1.0;  // below vkr_percent (1.2), the default of vkr0
  expect_problem(j, "transformers[0].vk0_percent", "must be >= vkr0_percent");
}

TEST(CaseIo3ph, BadUnbalanceLimit) {
  json j = base_case();
  j["limits"] = {{"vuf_max_percent", 0.0}};
  expect_problem(j, "limits.vuf_max_percent", "must be finite and > 0");
  j["limits"] = {{"vuf_max_percent", "2"}};
  expect_problem(j, "limits.vuf_max_percent", "expected a number, got string");
}

TEST(CaseIo3ph, CollectModeListsEveryThreePhaseProblem) {
  json j = base_case();
  j["phase_model"] = "x";
  j["households"][0]["phase"] = "d";
  j["lines"][0]["r0_ohm"] = -1.0;
  j["transformers"][0]["vector_group"] = "Yy";
  std::vector<std::string> paths;
  for (const CaseProblem& p : case_problems(j.dump(), "<input>")) paths.push_back(p.path);
  // Reading problems hide the value checks (an unread field holds its default), so r0_ohm's
  // range is not among them; the three unreadable strings are.
  EXPECT_EQ(paths, (std::vector<std::string>{"phase_model", "transformers[0].vector_group",
                                             "households[0].phase"}));
}

}  // namespace

// The entry points: the real-time step refuses an unbalanced case, the power-flow document
// carries a value per phase.
#include "dercoord/power_flow_3ph.hpp"
#include "dercoord/step.hpp"
#include "dercoord/step_session.hpp"

namespace {

using namespace dercoord;

TEST(Entry3ph, TheRealTimeStepOfAnUnbalancedCaseIsDecidedPerPhase) {
  json j = base_case();
  j["phase_model"] = "unbalanced";
  j["households"][0]["phase"] = "b";
  j["households"][0]["p_load_kw"] = 18.0;
  j["households"][0]["ev"]["p_sched_kw"] = 7.0;
  j["households"][0]["ev"]["s_kva"] = 7.4;
  j["limits"] = {{"v_min_pu", 0.98}};
  const ValidatedCase v = read_validated_case(j);
  const StepResult once = run_step(v.network, v.case_data);
  StepSession session(v.network, v.case_data);
  const StepResult kept = session.step();
  for (const StepResult* r : {&once, &kept}) {
    ASSERT_TRUE(r->coordinated);
    // Everything on phase b: only b is low, and only b's limits are in the result.
    ASSERT_FALSE(r->before.violations.empty());
    for (const Violation& x : r->before.violations) {
      EXPECT_EQ(x.kind, ViolationKind::UnderVoltage);
      EXPECT_EQ(x.phase, 1);
    }
    EXPECT_TRUE(r->feasible);
    EXPECT_GE(r->after.vm_min_pu, 0.98 - 1e-6);
    EXPECT_GT(r->curtailments[0].p_ev_dn_kw, 0.1);
    EXPECT_EQ(r->power_flow_after_3ph.vm_pu.rows(), 3);
    EXPECT_EQ(r->power_flow_after.vm_pu.size(), 0);
    EXPECT_TRUE(std::isfinite(r->after.vuf_max_percent));
  }
  EXPECT_EQ(once.setpoints[0].p_ev_kw, kept.setpoints[0].p_ev_kw);
  EXPECT_EQ(session.structure_builds(), 1);
  session.step();
  EXPECT_EQ(session.structure_builds(), 1);
  const ValidatedCase balanced = read_validated_case(base_case());
  EXPECT_TRUE(std::isnan(run_step(balanced.network, balanced.case_data).after.vuf_max_percent));
}

TEST(Entry3ph, PowerFlowDocumentHasPhaseArraysAndPhasedViolations) {
  json j = base_case();
  j["phase_model"] = "unbalanced";
  j["households"][0]["phase"] = "c";
  j["households"][0]["p_load_kw"] = 20.0;
  j["limits"] = {{"v_min_pu", 0.99}, {"vuf_max_percent", 0.01}};
  const ValidatedCase v = read_validated_case(j);
  std::vector<HouseholdSetpoint> sp;
  for (const Household& h : v.case_data.households) sp.push_back(scheduled_setpoint(h));
  RowMatrixXd p, q;
  phase_node_injections(v.network, v.case_data.households, sp, p, q);
  // Everything on phase c of node 3 (position 2): 3 kW PV - 20 kW load - 2 kW EV - HP 0 kW.
  EXPECT_DOUBLE_EQ(p(2, 2), -19.0);
  EXPECT_EQ(p(2, 0), 0.0);
  const PhaseNetwork pnet(v.network);
  const PowerFlowResult3 r = solve_power_flow_3ph(pnet, p, q);
  ASSERT_TRUE(r.converged());
  const json doc = power_flow_3ph_result_to_json(v.network, r, check_limits_3ph(v.network, r, v.case_data.limits));
  EXPECT_EQ(doc["phase_model"], "unbalanced");
  ASSERT_EQ(doc["nodes"]["3"]["vm_pu"].size(), 3u);
  EXPECT_EQ(doc["nodes"]["3"]["vm_pu"][2].get<double>(), r.vm_pu(2, 2));
  EXPECT_EQ(doc["lines"]["0"]["p_to_kw"].size(), 3u);
  EXPECT_EQ(doc["transformers"]["0"]["i_from_a"].size(), 3u);
  EXPECT_EQ(doc["summary"]["max_vuf_percent"].get<double>(), r.vuf_percent.maxCoeff());
  bool unbalance = false, phased_voltage = false;
  for (const json& x : doc["summary"]["violations"]) {
    if (x["kind"] == "unbalance") unbalance = x["phase"].is_null();
    if (x["kind"] == "under_voltage") phased_voltage = x["phase"].is_string();
  }
  EXPECT_TRUE(unbalance);
  EXPECT_TRUE(phased_voltage);
}

}  // namespace
