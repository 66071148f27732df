#include "dercoord/case_io.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>

#include "dercoord/json_fields.hpp"

namespace dercoord {
namespace {

using nlohmann::json;

// ---------------------------------------------------------------------------------------------
// The elements. Field names, required fields and defaults follow docs/case_format.md; the
// defaults themselves are the structs' member initialisers, so they live in one place.

Node read_node(const json& j, const std::string& path, ProblemSink& sink) {
  const Fields f(j, path, {"id", "vn_kv", "name"}, sink);
  Node n;
  f.req("id", n.id);
  f.req("vn_kv", n.vn_kv);
  f.opt("name", n.name);
  return n;
}

/// A 3x3 array of numbers, symmetric within 1e-9 relative (phase-frame line data).
Matrix3d to_symmetric_3x3(const json& v, const std::string& path) {
  const char* shape = "must be a symmetric 3x3 array of numbers (rows of 3)";
  if (!v.is_array() || v.size() != 3) throw InputError(path, std::string(shape) + ", got " + v.dump());
  Matrix3d m;
  for (std::size_t i = 0; i < 3; ++i) {
    const json& row = v[i];
    if (!row.is_array() || row.size() != 3)
      throw InputError(path, std::string(shape) + ", got row " + std::to_string(i) + " = " + row.dump());
    for (std::size_t k = 0; k < 3; ++k) m(i, k) = to_number(row[k], element_path(element_path(path, i), k));
  }
  for (int i = 0; i < 3; ++i)
    for (int k = i + 1; k < 3; ++k)
      if (std::abs(m(i, k) - m(k, i)) > 1e-9 * std::max(std::abs(m(i, k)), std::abs(m(k, i))))
        throw InputError(path, std::string(shape) + ": entry [" + std::to_string(i) + "][" +
                                   std::to_string(k) + "] differs from [" + std::to_string(k) +
                                   "][" + std::to_string(i) + "]");
  return m;
}

template <class T>
void opt_value(const Fields& f, const char* key, std::optional<T>& out) {
  T v{};
  if (f.find(key) == nullptr) return;
  const std::size_t before = f.sink().count();
  f.opt(key, v);
  if (f.sink().count() == before) out = v;
}

void opt_matrix(const Fields& f, const char* key, std::optional<Matrix3d>& out) {
  if (const json* v = f.find(key)) f.sink().attempt([&] { out = to_symmetric_3x3(*v, f.path_of(key)); });
}

void opt_phase(const Fields& f, const char* key, std::optional<Phase>& out) {
  std::optional<std::string> text;
  opt_value(f, key, text);
  if (text) f.sink().attempt([&] { out = parse_phase(*text, f.path_of(key)); });
}

/// The line's three-phase fields and their combination rules (docs/case_format.md).
void read_line_phase_data(const Fields& f, Line& l) {
  opt_value(f, "r0_ohm", l.r0_ohm);
  opt_value(f, "x0_ohm", l.x0_ohm);
  opt_value(f, "g0_us", l.g0_us);
  opt_value(f, "b0_us", l.b0_us);
  opt_matrix(f, "r_abc_ohm", l.r_abc_ohm);
  opt_matrix(f, "x_abc_ohm", l.x_abc_ohm);
  opt_matrix(f, "b_abc_us", l.b_abc_us);
  ProblemSink& sink = f.sink();
  const bool r_abc = f.find("r_abc_ohm") != nullptr, x_abc = f.find("x_abc_ohm") != nullptr;
  if (r_abc != x_abc)
    sink.input(f.path_of(r_abc ? "x_abc_ohm" : "r_abc_ohm"),
               "required with " + std::string(r_abc ? "r_abc_ohm" : "x_abc_ohm") +
                   " (the phase-frame impedance is given by both or neither)");
  for (const char* seq : {"r0_ohm", "x0_ohm"})
    if ((r_abc || x_abc) && f.find(seq) != nullptr)
      sink.input(f.path_of(seq), "not allowed together with r_abc_ohm / x_abc_ohm (the phase-frame "
                                 "impedance already holds the zero sequence)");
  if (f.find("b_abc_us") != nullptr && !r_abc)
    sink.input(f.path_of("b_abc_us"), "only allowed together with r_abc_ohm and x_abc_ohm");
}

Line read_line(const json& j, const std::string& path, ProblemSink& sink) {
  const Fields f(j, path,
                 {"id", "from_node", "to_node", "r_ohm", "x_ohm", "g_us", "b_us", "i_max_a", "name",
                  "r0_ohm", "x0_ohm", "g0_us", "b0_us", "r_abc_ohm", "x_abc_ohm", "b_abc_us"},
                 sink);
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
  read_line_phase_data(f, l);
  return l;
}

Transformer read_transformer(const json& j, const std::string& path, ProblemSink& sink) {
  const Fields f(j, path,
                 {"id", "hv_node", "lv_node", "sn_kva", "vn_hv_kv", "vn_lv_kv", "vk_percent",
                  "vkr_percent", "pfe_kw", "i0_percent", "shift_deg", "tap_ratio", "name",
                  "vector_group", "vk0_percent", "vkr0_percent"},
                 sink);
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
  std::optional<std::string> group;
  opt_value(f, "vector_group", group);
  if (group) sink.attempt([&] { t.vector_group = parse_vector_group(*group, f.path_of("vector_group")); });
  opt_value(f, "vk0_percent", t.vk0_percent);
  opt_value(f, "vkr0_percent", t.vkr0_percent);
  return t;
}

Slack read_slack(const json& j, const std::string& path, ProblemSink& sink) {
  const Fields f(j, path, {"node", "vm_pu", "va_deg"}, sink);
  Slack s;
  f.req("node", s.node);
  f.opt("vm_pu", s.vm_pu);
  f.opt("va_deg", s.va_deg);
  return s;
}

PvSystem read_pv(const json& j, const std::string& path, ProblemSink& sink) {
  const Fields f(j, path, {"s_kva", "p_fore_kw", "pf_min", "q_sched_kvar", "phase"}, sink);
  PvSystem pv;
  opt_phase(f, "phase", pv.phase);
  f.opt("s_kva", pv.s_kva);
  f.opt("p_fore_kw", pv.p_fore_kw);
  f.opt("pf_min", pv.pf_min);
  f.opt("q_sched_kvar", pv.q_sched_kvar);
  return pv;
}

EvCharger read_ev(const json& j, const std::string& path, ProblemSink& sink) {
  const Fields f(j, path, {"s_kva", "p_sched_kw", "pf_min", "soc", "q_sched_kvar",
                           "departure_step", "phase"}, sink);
  EvCharger ev;
  opt_phase(f, "phase", ev.phase);
  f.opt("s_kva", ev.s_kva);
  f.opt("p_sched_kw", ev.p_sched_kw);
  f.opt("pf_min", ev.pf_min);
  f.opt("soc", ev.soc);
  f.opt("q_sched_kvar", ev.q_sched_kvar);
  f.opt("departure_step", ev.departure_step);
  return ev;
}

HeatPump read_hp(const json& j, const std::string& path, ProblemSink& sink) {
  const Fields f(j, path, {"p_max_kw", "p_set_kw", "pf", "temp_dev_degc", "temp_band_degc", "phase"},
                 sink);
  HeatPump hp;
  opt_phase(f, "phase", hp.phase);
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
  if (const json* v = f.find(key))
    f.sink().attempt([&] { out = read_one(*v, f.path_of(key), f.sink()); });
}

Household read_household(const json& j, const std::string& path, ProblemSink& sink) {
  const Fields f(j, path, {"id", "name", "node", "p_load_kw", "q_load_kvar", "pv", "ev", "hp", "phase"},
                 sink);
  Household h;
  std::optional<Phase> phase;
  opt_phase(f, "phase", phase);
  if (phase) h.phase = *phase;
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
  if (const json* v = top.find(key))
    top.sink().attempt([&] { read_fields(*v, top.path_of(key), out, top.sink()); });
}

void read_limits(const json& j, const std::string& path, Limits& l, ProblemSink& sink) {
  const Fields f(j, path, {"v_min_pu", "v_max_pu", "loading_max_percent", "vuf_max_percent"}, sink);
  opt_value(f, "vuf_max_percent", l.vuf_max_percent);
  f.opt("v_min_pu", l.v_min_pu);
  f.opt("v_max_pu", l.v_max_pu);
  f.opt("loading_max_percent", l.loading_max_percent);
}

void read_costs(const json& j, const std::string& path, CostParams& c, ProblemSink& sink) {
  const Fields f(j, path, {"c_loss", "c_pv", "c0_ev", "c_hp_min", "c_hp_slope"}, sink);
  f.opt("c_loss", c.c_loss);
  f.opt("c_pv", c.c_pv);
  f.opt("c0_ev", c.c0_ev);
  f.opt("c_hp_min", c.c_hp_min);
  f.opt("c_hp_slope", c.c_hp_slope);
}

void read_step(const json& j, const std::string& path, StepInfo& s, ProblemSink& sink) {
  const Fields f(j, path, {"t", "t_max"}, sink);
  f.opt("t", s.t);
  f.opt("t_max", s.t_max);
}

/// A boolean field of the power_flow object (Fields converts numbers and strings only).
void read_power_flow_flag(const Fields& f, const char* key, bool& out) {
  const json* v = f.find(key);
  if (v == nullptr) return;
  if (f.sink().require(v->is_boolean(), f.path_of(key), expected("a boolean", *v))) out = v->get<bool>();
}

void read_power_flow(const json& j, const std::string& path, PowerFlowOptions& o, ProblemSink& sink) {
  const Fields f(j, path, {"tol_pu", "max_iter", "method", "verify", "allow_meshed"}, sink);
  f.opt("tol_pu", o.tol_pu);
  f.opt("max_iter", o.max_iter);
  std::string method = to_string(o.method);
  f.opt("method", method);
  sink.attempt([&] { o.method = parse_power_flow_method(method, f.path_of("method")); });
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

/// The typed case, every field that could be read; problems go to `sink`.
Case read_case_fields(const json& j, ProblemSink& sink) {
  Case c;
  if (!sink.attempt([&] { check_format_and_version(j); })) return c;  // not a case at all
  const Fields f(j, "",
                 {"format", "version", "name", "f_hz", "nodes", "slack", "lines", "transformers",
                  "households", "limits", "costs", "step", "power_flow", "coordination",
                  "phase_model"},
                 sink);
  f.opt("name", c.name);
  std::optional<std::string> phase_model;
  opt_value(f, "phase_model", phase_model);
  if (phase_model) sink.attempt([&] { c.phase_model = parse_phase_model(*phase_model, "phase_model"); });
  f.opt("f_hz", c.network.f_hz);
  c.network.nodes = read_array<Node>(f, "nodes", true, read_node);
  sink.attempt([&] { c.network.slack = read_slack(f.require("slack"), "slack", sink); });
  c.network.lines = read_array<Line>(f, "lines", false, read_line);
  c.network.transformers = read_array<Transformer>(f, "transformers", false, read_transformer);
  c.households = read_array<Household>(f, "households", false, read_household);
  read_section(f, "limits", c.limits, read_limits);
  read_section(f, "costs", c.costs, read_costs);
  read_section(f, "step", c.step, read_step);
  read_section(f, "power_flow", c.power_flow, read_power_flow);
  // Only its type: its keys belong to the coordination code (read_coordination_options).
  sink.attempt([&] { read_coordination_options_raw(j); });
  return c;
}

/// Read, then build the network and check the values; nullopt when `sink` got a problem.
std::optional<ValidatedCase> read_checked(const json& j, ProblemSink& sink) {
  const std::size_t before = sink.count();
  Case c = read_case_fields(j, sink);
  if (sink.count() > before) return std::nullopt;  // unread fields hold defaults: check no values
  std::optional<Network> net = Network::build_checked(c.network, topology_of(c.power_flow), sink);
  validate_case_data(c, sink);
  if (!net || sink.count() > before) return std::nullopt;
  return ValidatedCase{std::move(c), std::move(*net), read_coordination_options_raw(j)};
}

}  // namespace

ValidatedCase read_validated_case(const json& j) {
  ProblemSink first_error;  // throws at the first problem, so the optional is always set
  return std::move(*read_checked(j, first_error));
}

ValidatedCase parse_validated_case(const std::string& text, const std::string& source) {
  return read_validated_case(parse_json(text, source));
}

ValidatedCase read_validated_case_file(const std::string& path) {
  return read_validated_case(read_json_file(path));
}

ValidatedCase read_validated_case_file(const std::string& path, std::size_t max_bytes) {
  return read_validated_case(read_json_file(path, max_bytes));
}

std::vector<CaseProblem> case_problems(const std::string& text, const std::string& source) {
  ProblemSink sink(ProblemSink::Mode::Collect);
  json doc;
  if (sink.attempt([&] { doc = parse_json(text, source); })) read_checked(doc, sink);
  return sink.problems();
}

Case read_case(const json& j) { return read_validated_case(j).case_data; }

Case parse_case(const std::string& text) { return parse_validated_case(text).case_data; }

Case read_case_file(const std::string& path) { return read_validated_case_file(path).case_data; }

json parse_case_json(const std::string& text, const std::string& source) {
  return parse_json(text, source);
}

std::size_t default_max_input_bytes() {
  const char* env = std::getenv(kMaxInputEnv);
  if (env == nullptr || *env == '\0') return kDefaultMaxInputMib << 20;
  return max_input_mib_to_bytes(env, kMaxInputEnv);
}

std::size_t max_input_mib_to_bytes(const std::string& text, const std::string& what) {
  // Digits only: no sign, no space, no hex (strtoull would take " 0x10").
  const bool digits = !text.empty() && text.size() <= 9 &&
                      std::all_of(text.begin(), text.end(), [](char ch) { return ch >= '0' && ch <= '9'; });
  const unsigned long long mib = digits ? std::strtoull(text.c_str(), nullptr, 10) : 0;
  if (mib < 1 || mib > kMaxInputMibLimit)
    throw InputError(what, "expected a whole number of MiB in [1, " + std::to_string(kMaxInputMibLimit) +
                               "], got '" + text + "'");
  return static_cast<std::size_t>(mib) << 20;
}

namespace {

/// A JSON syntax check that builds nothing: a stream that cannot be a JSON document is refused
/// after its first bytes, not after reading all of it (/dev/zero, /dev/urandom never end).
struct SyntaxOnly : nlohmann::json_sax<json> {
  std::size_t error_at = 0;
  bool failed = false;
  bool null() override { return true; }
  bool boolean(bool) override { return true; }
  bool number_integer(number_integer_t) override { return true; }
  bool number_unsigned(number_unsigned_t) override { return true; }
  bool number_float(number_float_t, const string_t&) override { return true; }
  bool string(string_t&) override { return true; }
  bool binary(binary_t&) override { return true; }
  bool start_object(std::size_t) override { return true; }
  bool key(string_t&) override { return true; }
  bool end_object() override { return true; }
  bool start_array(std::size_t) override { return true; }
  bool end_array() override { return true; }
  bool parse_error(std::size_t position, const std::string&, const nlohmann::detail::exception&) override {
    failed = true;
    error_at = position;
    return false;
  }
};

const char* json_type_of_first_byte(char ch) {
  switch (ch) {
    case '[': return "array";
    case '"': return "string";
    case 't': case 'f': return "boolean";
    case 'n': return "null";
    default: return (ch == '-' || (ch >= '0' && ch <= '9')) ? "number" : nullptr;
  }
}

/// Checks on the first chunk of a document that has not ended: its first non-blank byte must
/// start an object, and its bytes so far must be JSON (an error before their end is final).
void check_prefix(const std::string& prefix, const std::string& path) {
  const auto first = prefix.find_first_not_of(" \t\r\n");
  if (first == std::string::npos) return;  // blanks so far
  if (prefix[first] != '{') {
    if (const char* type = json_type_of_first_byte(prefix[first]))
      throw InputError("<root>", std::string("expected an object, got ") + type);
    char hex[8];
    std::snprintf(hex, sizeof hex, "0x%02x", static_cast<unsigned>(static_cast<unsigned char>(prefix[first])));
    throw InputError(path, "not a JSON document: byte " + std::string(hex) + " at offset " +
                               std::to_string(first) + " cannot start one (a case starts with '{')");
  }
  SyntaxOnly sax;
  json::sax_parse(prefix, &sax, json::input_format_t::json, false);
  // The error at the end of the prefix is only where the prefix was cut.
  if (sax.failed && sax.error_at < prefix.size()) {
    parse_json(prefix, path);  // throws the message the whole text would give (same position)
  }
}

std::string too_large(std::size_t max_bytes) {
  return "larger than the input size cap of " + std::to_string(max_bytes >> 20) + " MiB (raise it with --max-input-mib or " +
         kMaxInputEnv + ")";
}

}  // namespace

std::string read_text_file(const std::string& path, std::size_t max_bytes) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw InputError(path, "cannot open file: is a directory");
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw InputError(path, std::string("cannot open file: ") + std::strerror(errno));
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat st {};
  std::string text;
  if (::fstat(fd, &st) == 0 && S_ISREG(st.st_mode)) {
    if (static_cast<unsigned long long>(st.st_size) > max_bytes) throw InputError(path, too_large(max_bytes));
    text.reserve(static_cast<std::size_t>(st.st_size));
  }
  constexpr std::size_t kChunk = 1 << 16;
  bool prefix_checked = false;
  for (;;) {
    const std::size_t old = text.size();
    text.resize(old + kChunk);
    const ssize_t n = ::read(fd, text.data() + old, kChunk);
    if (n < 0 && errno == EINTR) {
      text.resize(old);
      continue;
    }
    if (n < 0) throw InputError(path, std::string("cannot read file: ") + std::strerror(errno));
    text.resize(old + static_cast<std::size_t>(n));
    if (n == 0) break;
    if (text.size() > max_bytes) throw InputError(path, too_large(max_bytes));
    if (!prefix_checked && text.size() >= kChunk) {
      check_prefix(text, path);
      prefix_checked = true;
    }
  }
  text.shrink_to_fit();
  return text;
}

json read_json_file(const std::string& path, std::size_t max_bytes) {
  return parse_json(read_text_file(path, max_bytes), path);
}

json read_json_file(const std::string& path) { return read_json_file(path, default_max_input_bytes()); }

json read_coordination_options_raw(const json& case_json) {
  if (!case_json.is_object()) return json::object();
  const auto it = case_json.find("coordination");
  if (it == case_json.end()) return json::object();
  if (!it->is_object()) throw InputError("coordination", expected("an object", *it));
  return *it;
}

}  // namespace dercoord
