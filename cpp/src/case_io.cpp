#include "dercoord/case_io.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <optional>
#include <set>
#include <sstream>
#include <type_traits>

#include "dercoord/errors.hpp"

namespace dercoord {
namespace {

using nlohmann::json;

// ---------------------------------------------------------------------------------------------
// Paths and scalar conversions. Each conversion names the field's path in its error.

std::string child_path(const std::string& parent, const std::string& key) {
  return parent.empty() ? key : parent + "." + key;
}

std::string element_path(const std::string& array_path, std::size_t i) {
  return array_path + "[" + std::to_string(i) + "]";
}

std::string expected(const char* what, const json& v) {
  return std::string("expected ") + what + ", got " + v.type_name();
}

double to_number(const json& v, const std::string& path) {
  // nlohmann's is_number() is false for booleans, so `true` is rejected here as JSON intends.
  if (!v.is_number()) throw InputError(path, expected("a number", v));
  const double x = v.get<double>();
  // Parsed text cannot hold NaN/inf, but a document built in C++ (or by a binding) can.
  if (!std::isfinite(x)) throw InputError(path, "must be a finite number");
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

std::string to_string_value(const json& v, const std::string& path) {
  if (!v.is_string()) throw InputError(path, expected("a string", v));
  return v.get<std::string>();
}

// ---------------------------------------------------------------------------------------------
// One JSON object of the case: checks it is an object with only known keys, then hands out its
// fields converted, with their paths. Unknown keys are checked before any field so a typo is
// reported as the typo, not as the "required field missing" it causes.

class Fields {
 public:
  Fields(const json& j, std::string path, std::initializer_list<const char*> known)
      : j_(j), path_(std::move(path)) {
    if (!j_.is_object()) throw InputError(path_.empty() ? "<root>" : path_, expected("an object", j_));
    for (const auto& item : j_.items()) check_key(item.key(), item.value(), known);
  }

  const std::string& path() const noexcept { return path_; }
  std::string path_of(const char* key) const { return child_path(path_, key); }
  const json* find(const char* key) const {
    const auto it = j_.find(key);
    return it == j_.end() ? nullptr : &*it;
  }
  const json& require(const char* key) const {
    const json* v = find(key);
    if (v == nullptr) throw InputError(path_of(key), "required field missing");
    return *v;
  }

  template <class T>
  void req(const char* key, T& out) const {
    out = convert<T>(require(key), path_of(key));
  }
  /// Leaves `out` at its default (the struct's) when the key is absent.
  template <class T>
  void opt(const char* key, T& out) const {
    if (const json* v = find(key)) out = convert<T>(*v, path_of(key));
  }

 private:
  template <class T>
  static T convert(const json& v, const std::string& path) {
    if constexpr (std::is_same_v<T, double>) return to_number(v, path);
    else if constexpr (std::is_same_v<T, std::int64_t>) return to_integer(v, path);
    else if constexpr (std::is_same_v<T, int>) return to_int(v, path);
    else return to_string_value(v, path);
  }

  void check_key(const std::string& key, const json& value,
                 std::initializer_list<const char*> known) const {
    if (key == "meta") {
      // Free-form provenance (e.g. the pandapower table and index); ignored by the engine.
      if (!value.is_object()) throw InputError(child_path(path_, key), expected("an object", value));
      return;
    }
    for (const char* k : known)
      if (key == k) return;
    throw InputError(child_path(path_, key), "unknown field");
  }

  const json& j_;
  std::string path_;
};

/// Read an array field element by element; an absent optional array is empty.
template <class T, class ReadOne>
std::vector<T> read_array(const Fields& f, const char* key, bool required, ReadOne read_one) {
  const json* v = required ? &f.require(key) : f.find(key);
  std::vector<T> out;
  if (v == nullptr) return out;
  const std::string path = f.path_of(key);
  if (!v->is_array()) throw InputError(path, expected("an array", *v));
  out.reserve(v->size());
  for (std::size_t i = 0; i < v->size(); ++i) out.push_back(read_one((*v)[i], element_path(path, i)));
  return out;
}

// ---------------------------------------------------------------------------------------------
// The elements. Field names, required fields and defaults follow docs/case_format.md; the
// defaults themselves are the structs' member initialisers, so they live in one place.

Node read_node(const json& j, const std::string& path) {
  const Fields f(j, path, {"id", "vn_kv", "name"});
  Node n;
  f.req("id", n.id);
  f.req("vn_kv", n.vn_kv);
  f.opt("name", n.name);
  return n;
}

Line read_line(const json& j, const std::string& path) {
  const Fields f(j, path,
                 {"id", "from_node", "to_node", "r_ohm", "x_ohm", "g_us", "b_us", "i_max_a", "name"});
  Line l;
  f.req("id", l.id);
  f.req("from_node", l.from_node);
  f.req("to_node", l.to_node);
  f.req("r_ohm", l.r_ohm);
  f.req("x_ohm", l.x_ohm);
  f.opt("g_us", l.g_us);
  f.opt("b_us", l.b_us);
  f.req("i_max_a", l.i_max_a);
  f.opt("name", l.name);
  return l;
}

Transformer read_transformer(const json& j, const std::string& path) {
  const Fields f(j, path,
                 {"id", "hv_node", "lv_node", "sn_kva", "vn_hv_kv", "vn_lv_kv", "vk_percent",
                  "vkr_percent", "pfe_kw", "i0_percent", "shift_deg", "tap_ratio", "name"});
  Transformer t;
  f.req("id", t.id);
  f.req("hv_node", t.hv_node);
  f.req("lv_node", t.lv_node);
  f.req("sn_kva", t.sn_kva);
  f.req("vn_hv_kv", t.vn_hv_kv);
  f.req("vn_lv_kv", t.vn_lv_kv);
  f.req("vk_percent", t.vk_percent);
  f.req("vkr_percent", t.vkr_percent);
  f.opt("pfe_kw", t.pfe_kw);
  f.opt("i0_percent", t.i0_percent);
  f.opt("shift_deg", t.shift_deg);
  f.opt("tap_ratio", t.tap_ratio);
  f.opt("name", t.name);
  return t;
}

Slack read_slack(const json& j, const std::string& path) {
  const Fields f(j, path, {"node", "vm_pu", "va_deg"});
  Slack s;
  f.req("node", s.node);
  f.opt("vm_pu", s.vm_pu);
  f.opt("va_deg", s.va_deg);
  return s;
}

PvSystem read_pv(const json& j, const std::string& path) {
  const Fields f(j, path, {"s_kva", "p_fore_kw", "pf_min", "q_sched_kvar"});
  PvSystem pv;
  f.opt("s_kva", pv.s_kva);
  f.opt("p_fore_kw", pv.p_fore_kw);
  f.opt("pf_min", pv.pf_min);
  f.opt("q_sched_kvar", pv.q_sched_kvar);
  return pv;
}

EvCharger read_ev(const json& j, const std::string& path) {
  const Fields f(j, path, {"s_kva", "p_sched_kw", "pf_min", "soc", "q_sched_kvar"});
  EvCharger ev;
  f.opt("s_kva", ev.s_kva);
  f.opt("p_sched_kw", ev.p_sched_kw);
  f.opt("pf_min", ev.pf_min);
  f.opt("soc", ev.soc);
  f.opt("q_sched_kvar", ev.q_sched_kvar);
  return ev;
}

HeatPump read_hp(const json& j, const std::string& path) {
  const Fields f(j, path, {"p_max_kw", "p_set_kw", "pf", "temp_dev_degc", "temp_band_degc"});
  HeatPump hp;
  f.req("p_max_kw", hp.p_max_kw);
  f.opt("p_set_kw", hp.p_set_kw);
  f.opt("pf", hp.pf);
  f.opt("temp_dev_degc", hp.temp_dev_degc);
  f.opt("temp_band_degc", hp.temp_band_degc);
  return hp;
}

/// An optional device object: absent means the household has no such device.
template <class T, class ReadOne>
void read_device(const Fields& f, const char* key, std::optional<T>& out, ReadOne read_one) {
  if (const json* v = f.find(key)) out = read_one(*v, f.path_of(key));
}

Household read_household(const json& j, const std::string& path) {
  const Fields f(j, path, {"id", "name", "node", "p_load_kw", "q_load_kvar", "pv", "ev", "hp"});
  Household h;
  f.req("id", h.id);
  f.opt("name", h.name);
  f.req("node", h.node);
  f.opt("p_load_kw", h.p_load_kw);
  f.opt("q_load_kvar", h.q_load_kvar);
  read_device(f, "pv", h.pv, read_pv);
  read_device(f, "ev", h.ev, read_ev);
  read_device(f, "hp", h.hp, read_hp);
  return h;
}

/// An optional top-level section: `read_fields` fills `out` from the section's Fields.
template <class T, class ReadFields>
void read_section(const Fields& top, const char* key, T& out, ReadFields read_fields) {
  if (const json* v = top.find(key)) read_fields(*v, top.path_of(key), out);
}

void read_limits(const json& j, const std::string& path, Limits& l) {
  const Fields f(j, path, {"v_min_pu", "v_max_pu", "loading_max_percent"});
  f.opt("v_min_pu", l.v_min_pu);
  f.opt("v_max_pu", l.v_max_pu);
  f.opt("loading_max_percent", l.loading_max_percent);
}

void read_costs(const json& j, const std::string& path, CostParams& c) {
  const Fields f(j, path, {"c_loss", "c_pv", "c0_ev", "c_hp_min", "c_hp_slope"});
  f.opt("c_loss", c.c_loss);
  f.opt("c_pv", c.c_pv);
  f.opt("c0_ev", c.c0_ev);
  f.opt("c_hp_min", c.c_hp_min);
  f.opt("c_hp_slope", c.c_hp_slope);
}

void read_step(const json& j, const std::string& path, StepInfo& s) {
  const Fields f(j, path, {"t", "t_max"});
  f.opt("t", s.t);
  f.opt("t_max", s.t_max);
}

/// A boolean field of the power_flow object (Fields converts numbers and strings only).
void read_power_flow_flag(const Fields& f, const char* key, bool& out) {
  const json* v = f.find(key);
  if (v == nullptr) return;
  if (!v->is_boolean()) throw InputError(f.path_of(key), expected("a boolean", *v));
  out = v->get<bool>();
}

void read_power_flow(const json& j, const std::string& path, PowerFlowOptions& o) {
  const Fields f(j, path, {"tol_pu", "max_iter", "method", "verify", "allow_meshed"});
  f.opt("tol_pu", o.tol_pu);
  f.opt("max_iter", o.max_iter);
  std::string method = to_string(o.method);
  f.opt("method", method);
  o.method = parse_power_flow_method(method, f.path_of("method"));
  read_power_flow_flag(f, "verify", o.verify);
  read_power_flow_flag(f, "allow_meshed", o.allow_meshed);
}

/// `format` and `version` first: a document of another kind or version would otherwise be
/// reported by its first unfamiliar field, which hides the real problem.
void check_format_and_version(const json& j) {
  if (!j.is_object()) throw InputError("<root>", expected("an object", j));
  const auto format = j.find("format");
  if (format == j.end()) throw InputError("format", "required field missing");
  if (to_string_value(*format, "format") != kCaseFormat)
    throw InputError("format", "must be \"" + std::string(kCaseFormat) + "\", got " + format->dump());
  const auto version = j.find("version");
  if (version == j.end()) throw InputError("version", "required field missing");
  const std::int64_t v = to_integer(*version, "version");
  if (v != kCaseVersion)
    throw InputError("version", "unsupported version " + std::to_string(v) +
                                    " (this reader supports " + std::to_string(kCaseVersion) + ")");
}

Case read_case_fields(const json& j) {
  check_format_and_version(j);
  const Fields f(j, "",
                 {"format", "version", "name", "f_hz", "nodes", "slack", "lines", "transformers",
                  "households", "limits", "costs", "step", "power_flow", "coordination"});
  Case c;
  f.opt("name", c.name);
  f.opt("f_hz", c.network.f_hz);
  c.network.nodes = read_array<Node>(f, "nodes", true, read_node);
  c.network.slack = read_slack(f.require("slack"), "slack");
  c.network.lines = read_array<Line>(f, "lines", false, read_line);
  c.network.transformers = read_array<Transformer>(f, "transformers", false, read_transformer);
  c.households = read_array<Household>(f, "households", false, read_household);
  read_section(f, "limits", c.limits, read_limits);
  read_section(f, "costs", c.costs, read_costs);
  read_section(f, "step", c.step, read_step);
  read_section(f, "power_flow", c.power_flow, read_power_flow);
  read_coordination_options_raw(j);  // only its type: its keys belong to the coordination code
  return c;
}

// ---------------------------------------------------------------------------------------------
// Parsing. nlohmann keeps the last of duplicate keys silently; a case with two `r_ohm` is
// ambiguous, so a parser callback tracks the JSON path and rejects them.

/// Deepest nesting of arrays and objects a case document may have.
constexpr std::size_t kMaxJsonNesting = 64;

class DuplicateKeyCheck {
 public:
  bool operator()(int /*depth*/, json::parse_event_t event, json& parsed) {
    using E = json::parse_event_t;
    switch (event) {
      case E::object_start: enter(false); break;
      case E::array_start: enter(true); break;
      case E::object_end:
      case E::array_end: frames_.pop_back(); break;
      case E::key: on_key(parsed.get<std::string>()); break;
      case E::value: next_element(); break;
    }
    return true;  // keep everything: this callback only checks
  }

 private:
  struct Frame {
    bool is_array = false;
    std::size_t index = 0;  // elements seen so far (arrays)
    std::string key;        // current key (objects)
    std::set<std::string> keys;
  };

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

json parse_json(const std::string& text, const std::string& source) {
  try {
    return json::parse(text, DuplicateKeyCheck{});
  } catch (const json::parse_error& e) {
    // NaN / Infinity literals land here too: JSON has no such literal.
    throw InputError(source, without_exception_tag(e.what()));
  } catch (const json::out_of_range& e) {
    throw InputError(source, overflow_message(text, without_exception_tag(e.what())));
  }
}

// ---------------------------------------------------------------------------------------------
// Result writing.

json node_results(const Network& net, const PowerFlowResult& pf) {
  json nodes = json::object();
  const auto& d = net.data();
  for (std::size_t i = 0; i < d.nodes.size(); ++i) {
    const auto k = static_cast<Eigen::Index>(i);
    nodes[std::to_string(d.nodes[i].id)] = {{"vm_pu", pf.vm_pu[k]}, {"va_deg", pf.va_deg[k]}};
  }
  return nodes;
}

json branch_result(const PowerFlowResult& pf, Eigen::Index b) {
  return {{"i_from_a", pf.i_from_a[b]},       {"i_to_a", pf.i_to_a[b]},
          {"loading_percent", pf.loading_percent[b]},
          {"p_from_kw", pf.p_from_kw[b]},     {"q_from_kvar", pf.q_from_kvar[b]},
          {"p_to_kw", pf.p_to_kw[b]},         {"q_to_kvar", pf.q_to_kvar[b]}};
}

/// Branch result arrays are lines first, then transformers (NetworkData order).
void branch_results(const Network& net, const PowerFlowResult& pf, json& out) {
  const auto& d = net.data();
  json lines = json::object(), transformers = json::object();
  for (std::size_t i = 0; i < d.lines.size(); ++i)
    lines[std::to_string(d.lines[i].id)] = branch_result(pf, static_cast<Eigen::Index>(i));
  for (std::size_t i = 0; i < d.transformers.size(); ++i)
    transformers[std::to_string(d.transformers[i].id)] =
        branch_result(pf, static_cast<Eigen::Index>(d.lines.size() + i));
  out["lines"] = std::move(lines);
  out["transformers"] = std::move(transformers);
}

json violation_json(const Network& net, const Violation& v) {
  const bool voltage = v.kind != ViolationKind::Overloading;
  const char* element = voltage ? "node" : (v.element < net.n_lines() ? "line" : "transformer");
  return {{"kind", to_string(v.kind)}, {"element", element}, {"id", v.id},
          {"value", v.value},          {"limit", v.limit}};
}

/// Extremes over the non-slack nodes (the ones the voltage limits apply to); null when none.
void voltage_extremes(const Network& net, const PowerFlowResult& pf, json& summary) {
  summary["min_vm_pu"] = nullptr;
  summary["max_vm_pu"] = nullptr;
  const Index slack = net.order().front();
  bool any = false;
  double lo = 0.0, hi = 0.0;
  for (Index i = 0; i < net.n_nodes(); ++i) {
    if (i == slack) continue;
    const double v = pf.vm_pu[i];
    lo = any ? std::min(lo, v) : v;
    hi = any ? std::max(hi, v) : v;
    any = true;
  }
  if (any) {
    summary["min_vm_pu"] = lo;
    summary["max_vm_pu"] = hi;
  }
}

json summary_json(const Network& net, const PowerFlowResult& pf,
                  const std::vector<Violation>& violations) {
  json s = {{"status", to_string(pf.status)}, {"converged", pf.converged()},
            {"iterations", pf.iterations}};
  if (!pf.converged()) {
    // The last iterate is not an operating point: report that it failed, not its numbers.
    for (const char* k : {"losses_kw", "p_slack_kw", "q_slack_kvar", "min_vm_pu", "max_vm_pu",
                          "max_loading_percent", "violations"})
      s[k] = nullptr;
    return s;
  }
  s["losses_kw"] = pf.losses_kw;
  s["p_slack_kw"] = pf.p_slack_kw;
  s["q_slack_kvar"] = pf.q_slack_kvar;
  voltage_extremes(net, pf, s);
  s["max_loading_percent"] =
      pf.loading_percent.size() > 0 ? json(pf.loading_percent.maxCoeff()) : json(nullptr);
  json list = json::array();
  for (const Violation& v : violations) list.push_back(violation_json(net, v));
  s["violations"] = std::move(list);
  return s;
}

}  // namespace

Case read_case(const json& j) {
  Case c = read_case_fields(j);
  const Network net = Network::build(c.network, topology_of(c.power_flow));  // ranges, ids, topology
  validate_case_data(c, net);                     // households, limits, costs, step
  return c;
}

nlohmann::json parse_case_json(const std::string& text, const std::string& source) {
  return parse_json(text, source);
}

Case parse_case(const std::string& text) { return read_case(parse_json(text, "<input>")); }

nlohmann::json read_json_file(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw InputError(path, "cannot open file: is a directory");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, std::string("cannot open file: ") + std::strerror(errno));
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw InputError(path, "cannot read file");
  return parse_json(text.str(), path);
}

Case read_case_file(const std::string& path) { return read_case(read_json_file(path)); }

json read_coordination_options_raw(const json& case_json) {
  if (!case_json.is_object()) return json::object();
  const auto it = case_json.find("coordination");
  if (it == case_json.end()) return json::object();
  if (!it->is_object()) throw InputError("coordination", expected("an object", *it));
  return *it;
}

json power_flow_result_to_json(const Network& net, const PowerFlowResult& pf,
                               const std::vector<Violation>& violations) {
  json out = {{"format", kPowerFlowResultFormat}, {"version", 1}};
  if (pf.converged()) {
    out["nodes"] = node_results(net, pf);
    branch_results(net, pf, out);
  } else {
    out["nodes"] = nullptr;
    out["lines"] = nullptr;
    out["transformers"] = nullptr;
  }
  out["summary"] = summary_json(net, pf, violations);
  return out;
}

}  // namespace dercoord
