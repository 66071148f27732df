#pragma once
/// Reading cases from JSON (docs/case_format.md). The only part of the core that knows files.
///
/// The reader is the one validator of the case format (Python's `Case` calls it through
/// `_core.case_problems`). Its checks, in the order they run:
/// - here (json_fields): JSON syntax (NaN literals, overflowing numbers, duplicate keys),
///   `format`/`version`, presence of required fields, JSON types (number / integer / string /
///   object / array), finiteness of every number, integers that fit their C++ type, unknown keys
///   (any key named `meta` is allowed everywhere and ignored);
/// - `Network::build`: value ranges of nodes / lines / transformers / slack, duplicate ids,
///   node references, then, when those tables are valid, the topology (TopologyError);
/// - `validate_case_data`: value ranges of households, limits, costs, step; household ids and
///   node references.
/// Problems found while reading hide the value checks: a field that could not be read holds
/// its default, which says nothing about the document.
/// Every input problem is an `InputError` whose path is the JSON path of the field, e.g.
/// `households[12].ev.s_kva`. The readers stop at the first problem; `case_problems` lists
/// every one, in the order the readers meet them.
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "dercoord/case.hpp"
#include "dercoord/errors.hpp"
#include "dercoord/network.hpp"
#include "dercoord/result_json.hpp"  // power_flow_result_to_json, for callers that included it here

namespace dercoord {

/// The value of the case's `format` field and the only `version` this reader accepts.
inline constexpr const char* kCaseFormat = "dercoord-case";
inline constexpr int kCaseVersion = 1;

/// A case read, validated and with its network built, once.
struct ValidatedCase {
  Case case_data;
  Network network;
  /// The case's `coordination` object (its keys belong to the coordination code; see
  /// read_coordination_options), or an empty object.
  nlohmann::json coordination_raw;
};

/// Read a parsed case document. Throws InputError (JSON path) for bad input and TopologyError
/// when the network cannot be handled.
ValidatedCase read_validated_case(const nlohmann::json& j);
/// Parse JSON text and read it; syntax errors are InputError(source, "parse error at line L,
/// column C: ...").
ValidatedCase parse_validated_case(const std::string& text, const std::string& source = "<input>");
/// Read a case file; errors of the file itself (open, size, syntax) name the path.
ValidatedCase read_validated_case_file(const std::string& path);
ValidatedCase read_validated_case_file(const std::string& path, std::size_t max_bytes);

/// The input size cap (docs/bad_input.md, "Input size"): files larger than this are refused
/// before they are parsed; the environment variable DERCOORD_MAX_INPUT_MIB (whole MiB,
/// 1..kMaxInputMibLimit) raises or lowers the default of 256 MiB.
inline constexpr std::size_t kDefaultMaxInputMib = 256;
inline constexpr std::size_t kMaxInputMibLimit = 1 << 20;  // 1 TiB
inline constexpr const char* kMaxInputEnv = "DERCOORD_MAX_INPUT_MIB";
/// The cap in bytes: DERCOORD_MAX_INPUT_MIB if set (InputError naming it if not a whole
/// number of MiB in range), else 256 MiB.
std::size_t default_max_input_bytes();
/// `text` (MiB, digits only) in bytes; InputError(what, ...) if not a whole number in range.
std::size_t max_input_mib_to_bytes(const std::string& text, const std::string& what);
/// The bytes of the file at `path`, at most `max_bytes` (InputError(path, "larger than the
/// input size cap ...") beyond; files, pipes and devices alike). A stream that has not ended
/// after its first 64 KiB is checked as it comes: a first byte that cannot start an object,
/// or a JSON syntax error, ends the read there (so /dev/zero is refused at once).
std::string read_text_file(const std::string& path, std::size_t max_bytes);

/// Every problem of the case in `text`, in the order the readers meet them; empty when the case
/// is valid. The first is the error parse_validated_case(text, source) throws. Reading stops
/// early only where the rest would mean nothing: bad syntax, another format or version, an
/// element that is not an object (that element only), a network with bad tables (its topology).
std::vector<CaseProblem> case_problems(const std::string& text, const std::string& source = "<input>");

/// The Case alone (the network built to validate it is dropped).
Case read_case(const nlohmann::json& j);
Case parse_case(const std::string& text);
Case read_case_file(const std::string& path);

/// Parse JSON text with the reader's syntax rules, without reading it as a case (see
/// parse_json in json_fields.hpp).
nlohmann::json parse_case_json(const std::string& text, const std::string& source = "<input>");

/// The JSON document in the file at `path` (a case, a solver point), parsed like
/// parse_case_json with the path as its source. Throws InputError(path, ...) if the file cannot
/// be opened or read (a directory included).
nlohmann::json read_json_file(const std::string& path);
/// Same, with an explicit size cap (bytes) instead of default_max_input_bytes().
nlohmann::json read_json_file(const std::string& path, std::size_t max_bytes);

/// The `coordination` object of a case document, or an empty object when the case has none.
/// Throws InputError("coordination", ...) when present but not an object.
nlohmann::json read_coordination_options_raw(const nlohmann::json& case_json);

}  // namespace dercoord
