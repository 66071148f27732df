#include "dercoord/step_io.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <map>
#include <unordered_map>
#include <utility>

#include "dercoord/errors.hpp"
#include "dercoord/ipopt_socp.hpp"
#include "dercoord/json_fields.hpp"
#include "dercoord/model_keys.hpp"

namespace dercoord {

using nlohmann::json;

namespace {

std::function<void(const json&, const std::string&)> positive(double& field) {
  return [&field](const json& v, const std::string& p) {
    const double x = option_number(v, p);
    if (!(x > 0.0)) throw InputError(p, "must be > 0");
    field = x;
  };
}

std::function<void(const json&, const std::string&)> non_negative(double& field) {
  return [&field](const json& v, const std::string& p) {
    const double x = option_number(v, p);
    if (x < 0.0) throw InputError(p, "must be >= 0");
    field = x;
  };
}

/// A number in (0, 0.5] (Ipopt's range for its bound pushes).
std::function<void(const json&, const std::string&)> fraction(double& field) {
  return [&field](const json& v, const std::string& p) {
    const double x = option_number(v, p);
    if (!(x > 0.0 && x <= 0.5)) throw InputError(p, "must be in (0, 0.5]");
    field = x;
  };
}

std::function<void(const json&, const std::string&)> boolean(bool& field) {
  return [&field](const json& v, const std::string& p) {
    if (!v.is_boolean()) throw InputError(p, "must be true or false");
    field = v.get<bool>();
  };
}

std::function<void(const json&, const std::string&)> integer(int& field, int lo, int hi) {
  return [&field, lo, hi](const json& v, const std::string& p) { field = option_int(v, p, lo, hi); };
}

std::function<void(const json&, const std::string&)> one_of(std::string& field,
                                                            std::vector<std::string> allowed) {
  return [&field, allowed](const json& v, const std::string& p) {
    const bool ok = v.is_string() &&
                    std::find(allowed.begin(), allowed.end(), v.get<std::string>()) != allowed.end();
    if (!ok) {
      std::string list;
      for (const std::string& a : allowed) list += (list.empty() ? "\"" : ", \"") + a + "\"";
      throw InputError(p, "must be one of " + list + ", got " + v.dump());
    }
    field = v.get<std::string>();
  };
}

std::function<void(const json&, const std::string&)> cone_form(ConeForm& field) {
  return [&field](const json& v, const std::string& p) {
    std::string name;
    one_of(name, {cone_form_name(ConeForm::Product), cone_form_name(ConeForm::QuadraticOverLinear)})(v, p);
    field = name == cone_form_name(ConeForm::Product) ? ConeForm::Product : ConeForm::QuadraticOverLinear;
  };
}

}  // namespace

json solver_point_to_json(const PrimalDualPoint& p) {
  return {{"format", kSolverPointFormat}, {"layout", p.layout}, {"grid", p.grid}, {"x", p.x},
          {"z_lo", p.z_lo},  {"z_hi", p.z_hi},  {"lambda", p.lambda},
          {"var_keys", p.var_keys}, {"row_keys", p.row_keys}};
}

namespace {

std::vector<double> read_number_array(const json& obj, const std::string& key,
                                      const std::string& path) {
  const std::string p = path + "." + key;
  if (!obj.contains(key)) throw InputError(p, "missing");
  const json& a = obj.at(key);
  if (!a.is_array()) throw InputError(p, "must be an array of numbers");
  std::vector<double> out;
  out.reserve(a.size());
  for (std::size_t k = 0; k < a.size(); ++k) {
    out.push_back(option_number(a[k], p + "[" + std::to_string(k) + "]"));
  }
  return out;
}

std::vector<std::uint64_t> read_key_array(const json& obj, const std::string& key,
                                          const std::string& path) {
  const std::string p = path + "." + key;
  if (!obj.contains(key)) throw InputError(p, "missing");
  const json& a = obj.at(key);
  if (!a.is_array()) throw InputError(p, "must be an array of non-negative integers");
  std::vector<std::uint64_t> out;
  out.reserve(a.size());
  for (std::size_t k = 0; k < a.size(); ++k) {
    if (!a[k].is_number_unsigned()) {
      throw InputError(p + "[" + std::to_string(k) + "]", "must be a non-negative integer");
    }
    out.push_back(a[k].get<std::uint64_t>());
  }
  return out;
}

}  // namespace

PrimalDualPoint solver_point_from_json(const json& j, const std::string& path) {
  if (!j.is_object()) throw InputError(path, "must be an object (a dercoord solver point)");
  const auto format = j.find("format");
  if (format == j.end() || !format->is_string() || format->get<std::string>() != kSolverPointFormat) {
    throw InputError(path + ".format", std::string("must be \"") + kSolverPointFormat + "\"");
  }
  if (!j.contains("layout") || !j.at("layout").is_number_unsigned()) {
    throw InputError(path + ".layout", "must be a non-negative integer");
  }
  PrimalDualPoint p;
  p.layout = j.at("layout").get<std::uint64_t>();
  if (!j.contains("grid") || !j.at("grid").is_number_unsigned()) {
    throw InputError(path + ".grid", "must be a non-negative integer");
  }
  p.grid = j.at("grid").get<std::uint64_t>();
  p.x = read_number_array(j, "x", path);
  p.z_lo = read_number_array(j, "z_lo", path);
  p.z_hi = read_number_array(j, "z_hi", path);
  p.lambda = read_number_array(j, "lambda", path);
  p.var_keys = read_key_array(j, "var_keys", path);
  p.row_keys = read_key_array(j, "row_keys", path);
  for (const auto& item : j.items())
    if (!is_solver_point_key(item.key())) throw InputError(path + "." + item.key(), "unknown field");
  check_solver_point(p, path);
  return p;
}

bool is_solver_point_key(const std::string& key) {
  for (const char* k : {"format", "layout", "grid", "x", "z_lo", "z_hi", "lambda", "var_keys", "row_keys"})
    if (key == k) return true;
  return false;
}

namespace {

/// A model key's kind (its top byte) must be one of SocpElement's.
bool known_kind(std::uint64_t key) {
  const std::uint64_t kind = key >> 56;
  return kind >= static_cast<std::uint64_t>(SocpElement::Pev) &&
         kind <= static_cast<std::uint64_t>(kLastSocpElement);
}

void check_keys(const std::vector<std::uint64_t>& keys, std::size_t expected_size,
                const char* sized_like, const std::string& path) {
  if (keys.size() != expected_size)
    throw InputError(path, "has " + std::to_string(keys.size()) + " entries, " + sized_like + " has " +
                               std::to_string(expected_size) + " (one key per entry)");
  std::unordered_map<std::uint64_t, std::size_t> first;
  first.reserve(keys.size());
  for (std::size_t k = 0; k < keys.size(); ++k) {
    const std::string at = path + "[" + std::to_string(k) + "]";
    if (!known_kind(keys[k])) throw InputError(at, "is not a model key (unknown element kind)");
    const auto [it, fresh] = first.emplace(keys[k], k);
    if (!fresh) throw InputError(at, "duplicate key (also [" + std::to_string(it->second) + "])");
  }
}

}  // namespace

void check_solver_point(const PrimalDualPoint& p, const std::string& path) {
  for (const auto& [name, v] : {std::pair<const char*, const std::vector<double>*>{"z_lo", &p.z_lo},
                                {"z_hi", &p.z_hi}})
    if (v->size() != p.x.size())
      throw InputError(path + "." + name, "has " + std::to_string(v->size()) + " entries, x has " +
                                              std::to_string(p.x.size()));
  check_keys(p.var_keys, p.x.size(), "x", path + ".var_keys");
  check_keys(p.row_keys, p.lambda.size(), "lambda", path + ".row_keys");
}

CoordinationOptions read_coordination_options(const json& obj, const std::string& path) {
  CoordinationOptions o;
  if (!obj.is_null()) update_coordination_options(obj, o, path);
  return o;
}

void update_coordination_options(const json& obj, CoordinationOptions& o, const std::string& path) {
  if (!obj.is_object()) throw InputError(path, "must be an object");
  const std::map<std::string, std::function<void(const json&, const std::string&)>> readers = {
      {"tol", positive(o.tol)},
      {"max_iter", integer(o.max_iter, 1, 1000000)},
      {"max_cpu_time_s", positive(o.max_cpu_time_s)},
      {"max_recheck_rounds", integer(o.max_recheck_rounds, 0, 100)},
      {"slack_penalty", positive(o.slack_penalty)},
      {"recheck_tol_vm_pu", non_negative(o.recheck_tol_vm_pu)},
      {"recheck_tol_loading_percent", non_negative(o.recheck_tol_loading_percent)},
      {"tighten_margin_vm_pu", non_negative(o.tighten_margin_vm_pu)},
      {"tighten_margin_loading_percent", non_negative(o.tighten_margin_loading_percent)},
      {"unmet_slack_tol", positive(o.unmet_slack_tol)},
      {"gap_tol_relative", positive(o.gap_tol_relative)},
      {"gap_loss_cost_factor", positive(o.gap_loss_cost_factor)},
      {"print_level", integer(o.print_level, 0, 12)},
      {"linear_solver", one_of(o.linear_solver, {kLinearSolverLdl, kLinearSolverMumps})},
      {"warm_start_bound_push", fraction(o.warm_start_bound_push)},
      {"recheck_warm_start_bound_push", fraction(o.recheck_warm_start_bound_push)},
      {"reduce_chains", boolean(o.reduce_chains)},
      {"cone_form", cone_form(o.cone_form)},
      {"mehrotra", boolean(o.mehrotra)},
      {"linear_bias_correction", boolean(o.linear_bias_correction)},
  };
  for (const auto& [key, value] : obj.items()) {
    if (key == "meta") continue;
    const auto it = readers.find(key);
    if (it == readers.end()) throw InputError(path + "." + key, "unknown field");
    it->second(value, path + "." + key);
  }
}

}  // namespace dercoord
