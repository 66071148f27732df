#pragma once
/// Reading cases from JSON and writing power-flow results to JSON (docs/case_format.md).
///
/// The reader is the JSON-level half of validation; the other half lives with the structs:
/// - here: JSON syntax (NaN literals, overflowing numbers, duplicate keys), `format`/`version`,
///   presence of required fields, JSON types (number / integer / string / object / array),
///   finiteness of every number, integers that fit their C++ type, unknown keys (any key named
///   `meta` is allowed everywhere and ignored);
/// - `Network::build`: value ranges of nodes / lines / transformers / slack, duplicate ids,
///   node references, topology (TopologyError);
/// - `validate_case_data`: value ranges of households, limits, costs, step; household ids and
///   node references.
/// Every error is an `InputError` whose path is the JSON path of the field, e.g.
/// `households[12].ev.s_kva`; the reader stops at the first error.
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "dercoord/case.hpp"
#include "dercoord/limits.hpp"
#include "dercoord/network.hpp"
#include "dercoord/power_flow.hpp"

namespace dercoord {

/// The value of the case's `format` field and the only `version` this reader accepts.
inline constexpr const char* kCaseFormat = "dercoord-case";
inline constexpr int kCaseVersion = 1;
/// The `format` field of the JSON written by `power_flow_result_to_json`.
inline constexpr const char* kPowerFlowResultFormat = "dercoord-power-flow-result";

/// Convert a parsed case document into a validated `Case`. Throws InputError (JSON path) for
/// bad input and lets Network::build's TopologyError propagate.
Case read_case(const nlohmann::json& j);

/// Parse JSON text with the reader's syntax rules, without reading it as a case: NaN/Infinity
/// literals, overflowing numbers (1e999) and duplicate keys are InputError(source, "parse error
/// at line L, column C: ...") / InputError("<json path>", "duplicate key"). For callers that
/// need the document too (e.g. read_coordination_options_raw after read_case).
nlohmann::json parse_case_json(const std::string& text, const std::string& source = "<input>");

/// Parse JSON text and read it. Syntax errors become InputError("<input>", "parse error at
/// line L, column C: ...").
Case parse_case(const std::string& text);

/// Read a case file. An unreadable file is InputError(path, "cannot open file"); syntax errors
/// are reported like parse_case's, with the file path instead of "<input>".
Case read_case_file(const std::string& path);

/// The JSON document in the file at `path` (a case, a solver point), parsed like
/// parse_case_json with the path as its source. Throws InputError(path, ...) if the file cannot
/// be opened or read (a directory included).
nlohmann::json read_json_file(const std::string& path);

/// The `coordination` object of a case document (its keys belong to the coordination code), or
/// an empty object when the case has none. Throws InputError("coordination", ...) when present
/// but not an object.
nlohmann::json read_coordination_options_raw(const nlohmann::json& case_json);

/// One power-flow result as JSON: `nodes` and `lines` / `transformers` keyed by element id
/// (lines and transformers have separate id spaces, so they are separate objects), and a
/// `summary`. When the power flow did not converge, every computed number is null and
/// `summary.status` says why; its numbers are never presented as a result.
nlohmann::json power_flow_result_to_json(const Network& net, const PowerFlowResult& pf,
                                         const std::vector<Violation>& violations);

}  // namespace dercoord
