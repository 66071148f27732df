#include "dercoord/json_fields.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <set>

namespace dercoord {

using nlohmann::json;

std::string child_path(const std::string& parent, const std::string& key) {
  return parent.empty() ? key : parent + "." + key;
}

std::string element_path(const std::string& array_path, std::size_t i) {
  return array_path + "[" + std::to_string(i) + "]";
}

std::string expected(const char* what, const json& v) {
  return std::string("expected ") + what + ", got " + v.type_name();
}

namespace {

enum class NumberCheck : std::uint8_t { Ok, NotANumber, NotFinite };

/// The one number check behind both wordings.
NumberCheck check_number(const json& v, double& out) {
  // nlohmann's is_number() is false for booleans, so `true` is rejected here as JSON intends.
  if (!v.is_number()) return NumberCheck::NotANumber;
  out = v.get<double>();
  // Parsed text cannot hold NaN/inf, but a document built in C++ (or by a binding) can.
  return std::isfinite(out) ? NumberCheck::Ok : NumberCheck::NotFinite;
}

}  // namespace

double to_number(const json& v, const std::string& path) {
  double x = 0.0;
  switch (check_number(v, x)) {
    case NumberCheck::NotANumber: throw InputError(path, expected("a number", v));
    case NumberCheck::NotFinite: throw InputError(path, "must be a finite number");
    case NumberCheck::Ok: break;
  }
  return x;
}

double option_number(const json& v, const std::string& path) {
  double x = 0.0;
  switch (check_number(v, x)) {
    case NumberCheck::NotANumber: throw InputError(path, "must be a number");
    case NumberCheck::NotFinite: throw InputError(path, "must be finite");
    case NumberCheck::Ok: break;
  }
  return x;
}

std::int64_t to_integer(const json& v, const std::string& path) {
  if (v.is_number_unsigned()) {
    if (v.get<std::uint64_t>() > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()))
      throw InputError(path, "integer out of range");
    return v.get<std::int64_t>();
  }
  if (v.is_number_integer()) return v.get<std::int64_t>();
  if (v.is_number_float()) {
    // JSON has one number type; 3.0 is the integer 3 (JSON Schema agrees), 3.5 is not.
    const double x = v.get<double>();
    if (!std::isfinite(x) || std::floor(x) != x) throw InputError(path, "expected an integer, got " + v.dump());
    // 2^63 is exactly representable; anything at or beyond it does not fit an int64.
    if (x < -9223372036854775808.0 || x >= 9223372036854775808.0)
      throw InputError(path, "integer out of range");
    return static_cast<std::int64_t>(x);
  }
  throw InputError(path, expected("an integer", v));
}

int to_int(const json& v, const std::string& path) {
  const std::int64_t x = to_integer(v, path);
  if (x < std::numeric_limits<int>::min() || x > std::numeric_limits<int>::max())
    throw InputError(path, "integer out of range");
  return static_cast<int>(x);
}

int option_int(const json& v, const std::string& path, int lo, int hi) {
  if (!v.is_number_integer()) throw InputError(path, "must be an integer");
  const auto x = v.get<std::int64_t>();
  if (x < lo || x > hi)
    throw InputError(path, "must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return static_cast<int>(x);
}

std::string to_string_value(const json& v, const std::string& path) {
  if (!v.is_string()) throw InputError(path, expected("a string", v));
  return v.get<std::string>();
}

// ---------------------------------------------------------------------------------------------
// Fields

Fields::Fields(const json& j, std::string path, std::initializer_list<const char*> known,
               ProblemSink& sink)
    : j_(j), path_(std::move(path)), sink_(sink) {
  if (!j_.is_object()) throw InputError(path_.empty() ? "<root>" : path_, expected("an object", j_));
  for (const auto& item : j_.items()) check_key(item.key(), item.value(), known);
}

const json* Fields::find(const char* key) const {
  const auto it = j_.find(key);
  return it == j_.end() ? nullptr : &*it;
}

const json& Fields::require(const char* key) const {
  const json* v = find(key);
  if (v == nullptr) throw InputError(path_of(key), "required field missing");
  return *v;
}

void Fields::check_key(const std::string& key, const json& value,
                       std::initializer_list<const char*> known) const {
  if (key == "meta") {
    // Free-form provenance (e.g. the pandapower table and index); ignored by the engine.
    if (!value.is_object()) sink_.input(child_path(path_, key), expected("an object", value));
    return;
  }
  for (const char* k : known)
    if (key == k) return;
  sink_.input(child_path(path_, key), "unknown field");
}

// ---------------------------------------------------------------------------------------------
// Parsing. nlohmann keeps the last of duplicate keys silently; a document with two `r_ohm` is
// ambiguous, so the SAX handler below tracks the JSON path and rejects them.

namespace {

/// nlohmann's DOM builder behind a SAX handler that tracks the JSON path, refuses duplicate
/// keys and deep nesting while the document is parsed. (Not a parser callback: nlohmann's
/// callback parser scans the parent container at every object end, which is quadratic in the
/// length of an array of objects: 93 s for a 132 MB case.)
class CheckedDomBuilder {
 public:
  explicit CheckedDomBuilder(json& result) : dom_(result, true) {}

  /// The JSON path of the value the parser is reading: the current key of the innermost
  /// object, or the next element of the innermost array ("" at the root).
  std::string path_of_current_value() const {
    if (frames_.empty()) return "";
    const Frame& f = frames_.back();
    const std::string top = path_of_top();
    return f.is_array ? element_path(top, f.index) : (f.key.empty() ? top : child_path(top, f.key));
  }

  bool null() { return value(dom_.null()); }
  bool boolean(bool v) { return value(dom_.boolean(v)); }
  bool number_integer(json::number_integer_t v) { return value(dom_.number_integer(v)); }
  bool number_unsigned(json::number_unsigned_t v) { return value(dom_.number_unsigned(v)); }
  bool number_float(json::number_float_t v, const json::string_t& s) { return value(dom_.number_float(v, s)); }
  bool string(json::string_t& v) { return value(dom_.string(v)); }
  bool binary(json::binary_t& v) { return value(dom_.binary(v)); }
  bool start_object(std::size_t n) {
    enter(false);
    return dom_.start_object(n);
  }
  bool key(json::string_t& k) {
    on_key(k);
    return dom_.key(k);
  }
  bool end_object() {
    frames_.pop_back();
    return dom_.end_object();
  }
  bool start_array(std::size_t n) {
    enter(true);
    return dom_.start_array(n);
  }
  bool end_array() {
    frames_.pop_back();
    return dom_.end_array();
  }
  template <class Exception>
  bool parse_error(std::size_t position, const std::string& token, const Exception& ex) {
    return dom_.parse_error(position, token, ex);  // throws ex
  }

 private:
  struct Frame {
    bool is_array = false;
    std::size_t index = 0;  // elements seen so far (arrays)
    std::string key;        // current key (objects)
    std::set<std::string> keys;
  };

  bool value(bool ok) {
    next_element();
    return ok;
  }
  void next_element() {
    if (!frames_.empty() && frames_.back().is_array) ++frames_.back().index;
  }
  void enter(bool is_array) {
    next_element();
    // Deeper documents are refused here, while they are parsed: nlohmann copies and destroys
    // values recursively, and a million nested arrays overflow the stack.
    if (frames_.size() >= kMaxJsonNesting)
      throw InputError(path_of_top().empty() ? "<input>" : path_of_top(),
                       "nested deeper than " + std::to_string(kMaxJsonNesting) +
                           " levels (a case needs at most 5)");
    frames_.push_back(Frame{is_array, 0, {}, {}});
  }
  void on_key(const std::string& key) {
    Frame& f = frames_.back();
    if (!f.keys.insert(key).second) throw InputError(child_path(path_of_top(), key), "duplicate key");
    f.key = key;
  }
  /// Path of the innermost open container.
  std::string path_of_top() const {
    std::string path;
    for (std::size_t i = 0; i + 1 < frames_.size(); ++i) {
      const Frame& f = frames_[i];
      path = f.is_array ? element_path(path, f.index - 1) : child_path(path, f.key);
    }
    return path;
  }

  nlohmann::detail::json_sax_dom_parser<json> dom_;
  std::vector<Frame> frames_;
};

/// "[json.exception.parse_error.101] parse error at line 1, ..." -> "parse error at line 1, ...".
std::string without_exception_tag(const char* what) {
  const char* end = std::strstr(what, "] ");
  return end == nullptr ? std::string(what) : std::string(end + 2);
}

/// nlohmann reports an overflowing number (1e999) without a position; find its text to name one.
std::string overflow_message(const std::string& text, const std::string& reason) {
  const auto open = reason.find('\'');
  const auto close = reason.rfind('\'');
  if (open == std::string::npos || close <= open) return reason;
  const std::string token = reason.substr(open + 1, close - open - 1);
  const auto at = text.find(token);
  if (at == std::string::npos) return reason;
  const auto line_start = text.rfind('\n', at);
  const std::size_t line = 1 + static_cast<std::size_t>(std::count(text.begin(), text.begin() + at, '\n'));
  const std::size_t column = line_start == std::string::npos ? at + 1 : at - line_start;
  return "parse error at line " + std::to_string(line) + ", column " + std::to_string(column) +
         ": " + reason + " (numbers must be finite)";
}

}  // namespace

json parse_json(const std::string& text, const std::string& source) {
  // RFC 8259: no byte order mark. nlohmann would skip it; Python's json refuses it; one rule.
  if (text.rfind("\xEF\xBB\xBF", 0) == 0)
    throw InputError(source, "parse error at line 1, column 1: a UTF-8 byte order mark is not "
                             "allowed (save the file as UTF-8 without BOM)");
  json result;
  CheckedDomBuilder check(result);
  try {
    json::sax_parse(text, &check);
    return result;
  } catch (const json::parse_error& e) {
    const std::string message = without_exception_tag(e.what());
    // A \uD800 escape without its pair is not Unicode: name the field, as Python does for a
    // lone surrogate in a dict (dercoord.case).
    if (message.find("surrogate") != std::string::npos) {
      const std::string path = check.path_of_current_value();
      const auto colon = message.find(": ");
      throw InputError(path.empty() ? "<root>" : path,
                       std::string(kLoneSurrogateReason) + " (" +
                           (colon == std::string::npos ? message : message.substr(0, colon)) + ")");
    }
    // NaN / Infinity literals land here too: JSON has no such literal.
    throw InputError(source, message);
  } catch (const json::out_of_range& e) {
    throw InputError(source, overflow_message(text, without_exception_tag(e.what())));
  }
}

}  // namespace dercoord
