#pragma once
/// Strict reading of JSON documents, shared by the case reader (case_io), the coordination
/// options and the solver point (step_io):
/// - `parse_json`: the syntax rules (no NaN / Infinity literals, no overflowing numbers, no
///   duplicate keys, at most kMaxJsonNesting levels);
/// - scalar readers that name the field's path in their error;
/// - `Fields`: one JSON object with known keys, its fields converted with their paths.
/// Two wordings are published and tested: the case format's ("expected a number, got string")
/// and the option objects' ("must be a number"); both sit on one number check.
#include <cstdint>
#include <initializer_list>
#include <string>
#include <type_traits>
#include <vector>

#include <nlohmann/json.hpp>

#include "dercoord/errors.hpp"

namespace dercoord {

/// Deepest nesting of arrays and objects a document may have.
inline constexpr std::size_t kMaxJsonNesting = 64;

/// Parse JSON text. Syntax errors (NaN / Infinity literals included) are
/// InputError(source, "parse error at line L, column C: ..."), an overflowing number (1e999)
/// names its line and column too, a duplicate key is InputError("<json path>", "duplicate key").
nlohmann::json parse_json(const std::string& text, const std::string& source);

/// The reason for a string that is not valid Unicode (a lone UTF-16 surrogate), from the C++
/// reader (a \uD800 escape) and from Python's case dicts alike; the path names the field.
inline constexpr const char* kLoneSurrogateReason =
    "invalid string: a lone surrogate (U+D800..U+DFFF) is not valid Unicode";

/// "a.b" (or "b" at the root).
std::string child_path(const std::string& parent, const std::string& key);
/// "a[3]".
std::string element_path(const std::string& array_path, std::size_t i);
/// "expected <what>, got <JSON type of v>".
std::string expected(const char* what, const nlohmann::json& v);

// Case-format wording.
double to_number(const nlohmann::json& v, const std::string& path);
/// Integral floats (3.0) are integers, as in JSON Schema.
std::int64_t to_integer(const nlohmann::json& v, const std::string& path);
int to_int(const nlohmann::json& v, const std::string& path);
std::string to_string_value(const nlohmann::json& v, const std::string& path);

// Option-object wording (coordination options, solver point).
double option_number(const nlohmann::json& v, const std::string& path);
/// A JSON integer literal within [lo, hi].
int option_int(const nlohmann::json& v, const std::string& path, int lo, int hi);

/// One JSON object: checks it is an object with only known keys (any key named `meta` is
/// allowed, if it is an object, and ignored), then hands out its fields converted, with their
/// paths. Unknown keys are checked before any field so a typo is reported as the typo, not as
/// the "required field missing" it causes. Problems go to `sink`; a value that is not an
/// object throws, since none of its fields can be read.
class Fields {
 public:
  Fields(const nlohmann::json& j, std::string path, std::initializer_list<const char*> known,
         ProblemSink& sink);

  const std::string& path() const noexcept { return path_; }
  std::string path_of(const char* key) const { return child_path(path_, key); }
  ProblemSink& sink() const noexcept { return sink_; }
  const nlohmann::json* find(const char* key) const;
  /// Throws InputError("<path>.<key>", "required field missing") when absent.
  const nlohmann::json& require(const char* key) const;

  template <class T>
  void req(const char* key, T& out) const {
    sink_.attempt([&] { out = convert<T>(require(key), path_of(key)); });
  }
  /// Leaves `out` at its default (the struct's) when the key is absent.
  template <class T>
  void opt(const char* key, T& out) const {
    if (const nlohmann::json* v = find(key)) sink_.attempt([&] { out = convert<T>(*v, path_of(key)); });
  }

 private:
  template <class T>
  static T convert(const nlohmann::json& v, const std::string& path) {
    if constexpr (std::is_same_v<T, double>) return to_number(v, path);
    else if constexpr (std::is_same_v<T, std::int64_t>) return to_integer(v, path);
    else if constexpr (std::is_same_v<T, int>) return to_int(v, path);
    else return to_string_value(v, path);
  }
  void check_key(const std::string& key, const nlohmann::json& value,
                 std::initializer_list<const char*> known) const;

  const nlohmann::json& j_;
  std::string path_;
  ProblemSink& sink_;
};

/// An array field read element by element (an absent optional array is empty). An element
/// that cannot be read stays default-constructed in Collect mode, so later paths keep their
/// indices.
template <class T, class ReadOne>
std::vector<T> read_array(const Fields& f, const char* key, bool required, ReadOne read_one) {
  std::vector<T> out;
  f.sink().attempt([&] {
    const nlohmann::json* v = required ? &f.require(key) : f.find(key);
    if (v == nullptr) return;
    const std::string path = f.path_of(key);
    if (!v->is_array()) throw InputError(path, expected("an array", *v));
    out.resize(v->size());
    for (std::size_t i = 0; i < v->size(); ++i)
      f.sink().attempt([&] { out[i] = read_one((*v)[i], element_path(path, i), f.sink()); });
  });
  return out;
}

}  // namespace dercoord
