#pragma once
/// The result documents: one power flow (`dercoord_cli --power-flow`) and one step
/// (`dercoord_cli`, `dercoord.run_step`). One writer for both, so a violation or an element
/// label reads the same in each.
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "dercoord/limits.hpp"
#include "dercoord/network.hpp"
#include "dercoord/power_flow.hpp"

namespace dercoord {

struct Case;
struct StepResult;

/// The `format` field of the JSON written by `power_flow_result_to_json`.
inline constexpr const char* kPowerFlowResultFormat = "dercoord-power-flow-result";
inline constexpr const char* kStepResultFormat = "dercoord-step-result";

/// "line" or "transformer": the table of branch element `element` (lines, then transformers).
const char* branch_kind(const Network& net, Index element);
/// "node" for a voltage limit, else the branch table of `element`.
const char* element_kind(const Network& net, ViolationKind kind, Index element);

/// {kind, element, id, value, limit}: the fields every result document gives a violation.
nlohmann::json violation_json(const Network& net, const Violation& v);

/// One power-flow result as JSON: `nodes` and `lines` / `transformers` keyed by element id
/// (lines and transformers have separate id spaces, so they are separate objects), and a
/// `summary`. When the power flow did not converge, every computed number is null and
/// `summary.status` says why; its numbers are never presented as a result.
nlohmann::json power_flow_result_to_json(const Network& net, const PowerFlowResult& pf,
                                         const std::vector<Violation>& violations);

struct PowerFlowResult3;

/// One unbalanced power-flow result (docs/case_format.md, "Unbalanced power-flow result"):
/// the document of power_flow_result_to_json with a value per phase ([a, b, c]) for every
/// node and branch quantity, `vuf_percent` per node, and `phase_model: "unbalanced"`.
nlohmann::json power_flow_3ph_result_to_json(const Network& net, const PowerFlowResult3& pf,
                                             const std::vector<Violation>& violations);

/// The step result: households keyed by household id (set-points kW / kvar, curtailments kW),
/// grid state before / after, solver statistics, rounds, SOCP voltages / loadings, timings.
nlohmann::json step_result_to_json(const Network& net, const Case& c, const StepResult& r);

}  // namespace dercoord
