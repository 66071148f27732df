#include "dercoord/step_io.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <map>

#include "dercoord/errors.hpp"
#include "dercoord/ipopt_socp.hpp"

namespace dercoord {

namespace {

using nlohmann::json;

std::string element_kind(const Network& net, ViolationKind kind, Index element) {
  if (kind != ViolationKind::Overloading) return "node";
  return element < net.n_lines() ? "line" : "transformer";
}

json violation_json(const Network& net, const Violation& v) {
  return {{"kind", to_string(v.kind)}, {"element", element_kind(net, v.kind, v.element)},
          {"id", v.id}, {"value", v.value}, {"limit", v.limit}, {"excess", v.excess()}};
}

json violations_json(const Network& net, const std::vector<Violation>& vs) {
  json out = json::array();
  for (const Violation& v : vs) out.push_back(violation_json(net, v));
  return out;
}

json unmet_json(const Network& net, const std::vector<UnmetLimit>& us) {
  json out = json::array();
  for (const UnmetLimit& u : us) {
    out.push_back({{"kind", to_string(u.kind)}, {"element", element_kind(net, u.kind, u.element)},
                   {"id", u.id}, {"socp_value", u.value}, {"limit", u.limit},
                   {"excess", u.excess()}});
  }
  return out;
}

/// A number, or null when it is not finite (JSON has no NaN / Inf).
json number(double x) { return std::isfinite(x) ? json(x) : json(nullptr); }

json grid_state_json(const Network& net, const GridState& g) {
  const bool ok = g.status == PowerFlowStatus::Converged;
  return {{"power_flow_status", to_string(g.status)},
          {"vm_min_pu", ok ? number(g.vm_min_pu) : json(nullptr)},
          {"vm_max_pu", ok ? number(g.vm_max_pu) : json(nullptr)},
          {"loading_max_percent", ok ? number(g.loading_max_percent) : json(nullptr)},
          {"losses_kw", ok ? number(g.losses_kw) : json(nullptr)},
          {"violations", violations_json(net, g.violations)}};
}

json household_json(const Household& h, const HouseholdSetpoint& sp, const HouseholdCurtailment& k) {
  json o = json::object();
  if (h.ev) {
    o["p_ev_kw"] = sp.p_ev_kw;
    o["q_ev_kvar"] = sp.q_ev_kvar;
    o["p_ev_dn_kw"] = k.p_ev_dn_kw;
  }
  if (h.pv) {
    o["p_pv_kw"] = sp.p_pv_kw;
    o["q_pv_kvar"] = sp.q_pv_kvar;
    o["p_pv_dn_kw"] = k.p_pv_dn_kw;
  }
  if (h.hp) {
    o["p_hp_kw"] = sp.p_hp_kw;
    o["q_hp_kvar"] = sp.q_hp_kvar;
    o["p_hp_up_kw"] = k.p_hp_up_kw;
    o["p_hp_dn_kw"] = k.p_hp_dn_kw;
  }
  return o;
}

json objective_json(const ObjectiveParts& o) {
  return {{"loss", o.loss_eur_per_h},   {"ev", o.ev_eur_per_h},
          {"pv", o.pv_eur_per_h},       {"hp_up", o.hp_up_eur_per_h},
          {"hp_dn", o.hp_dn_eur_per_h}, {"slack_penalty", o.slack_penalty_eur_per_h},
          {"total", o.total_eur_per_h}};
}

json rounds_json(const Network& net, const std::vector<RoundReport>& rounds) {
  json out = json::array();
  for (const RoundReport& r : rounds) {
    const bool ok = r.pf_status == PowerFlowStatus::Converged;
    out.push_back({{"round", r.round},
                   {"status", to_string(r.status)},
                   {"iterations", r.iterations},
                   {"linear_solver", r.linear_solver},
                   {"warm_started", r.warm_started},
                   {"message", r.message.empty() ? json(nullptr) : json(r.message)},
                   {"objective_eur_per_h", number(r.objective_eur_per_h)},
                   {"relaxation_gap_max_pu", number(r.relaxation_gap_max_pu)},
                   {"inexact_branches", r.inexact_branches},
                   {"loss_weight_raised", r.loss_weight_raised},
                   {"power_flow_status", to_string(r.pf_status)},
                   {"pf_vm_min_pu", ok ? number(r.pf_vm_min_pu) : json(nullptr)},
                   {"pf_vm_max_pu", ok ? number(r.pf_vm_max_pu) : json(nullptr)},
                   {"pf_loading_max_percent", ok ? number(r.pf_loading_max_percent) : json(nullptr)},
                   {"violations", violations_json(net, r.violations)},
                   {"unmet_limits", unmet_json(net, r.unmet)},
                   {"solve_s", r.solve_s},
                   {"recheck_s", r.recheck_s}});
  }
  return out;
}

/// SOCP voltages per node id and loadings per line / transformer id (empty if not solved).
json socp_state_json(const Network& net, const CoordinationResult& cr) {
  json nodes = json::object(), lines = json::object(), trafos = json::object();
  if (cr.socp_vm_pu.size() == net.n_nodes()) {
    for (Index k = 0; k < net.n_nodes(); ++k) {
      nodes[std::to_string(net.data().nodes[k].id)] = cr.socp_vm_pu[k];
    }
  }
  if (cr.socp_loading_percent.size() == net.n_branches()) {
    for (Index k = 0; k < net.n_lines(); ++k) {
      lines[std::to_string(net.data().lines[k].id)] = cr.socp_loading_percent[k];
    }
    for (Index k = 0; k < net.n_transformers(); ++k) {
      trafos[std::to_string(net.data().transformers[k].id)] =
          cr.socp_loading_percent[net.n_lines() + k];
    }
  }
  return {{"vm_pu", nodes}, {"line_loading_percent", lines}, {"transformer_loading_percent", trafos}};
}

}  // namespace

json step_result_to_json(const Network& net, const Case& c, const StepResult& r) {
  const CoordinationResult& cr = r.coordination;
  json households = json::object();
  for (std::size_t k = 0; k < c.households.size(); ++k) {
    households[std::to_string(c.households[k].id)] =
        household_json(c.households[k], r.setpoints[k], r.curtailments[k]);
  }
  json gap_branch = nullptr;
  if (cr.gap_branch >= 0) {
    gap_branch = {{"element", cr.gap_branch < net.n_lines() ? "line" : "transformer"},
                  {"id", cr.gap_branch_id}};
  }
  return {{"format", kStepResultFormat},
          {"case", c.name},
          {"coordinated", r.coordinated},
          {"status", to_string(cr.status)},
          {"ipopt_status", cr.ipopt_status},
          {"iterations", cr.iterations},
          {"objective_eur_per_h", objective_json(cr.objective)},
          {"relaxation_gap_max_pu", number(cr.relaxation_gap_max_pu)},
          {"relaxation_gap_branch", gap_branch},
          {"unmet_limits", unmet_json(net, cr.unmet_limits)},
          {"households", households},
          {"before", grid_state_json(net, r.before)},
          {"after", grid_state_json(net, r.after)},
          {"rounds", rounds_json(net, cr.rounds)},
          {"warm_start", r.warm_start},
          {"socp", socp_state_json(net, cr)},
          {"timings_s",
           {{"power_flow_before", r.timings.power_flow_before_s},
            {"model_build", r.timings.model_build_s},
            {"solve", r.timings.solve_s},
            {"recheck", r.timings.recheck_s},
            {"total", r.timings.total_s}}}};
}

namespace {

double read_number(const json& v, const std::string& path) {
  if (!v.is_number()) throw InputError(path, "must be a number");
  const double x = v.get<double>();
  if (!std::isfinite(x)) throw InputError(path, "must be finite");
  return x;
}

int read_int(const json& v, const std::string& path, int lo, int hi) {
  if (!v.is_number_integer()) throw InputError(path, "must be an integer");
  const auto x = v.get<std::int64_t>();
  if (x < lo || x > hi) {
    throw InputError(path, "must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  }
  return static_cast<int>(x);
}

std::function<void(const json&, const std::string&)> positive(double& field) {
  return [&field](const json& v, const std::string& p) {
    const double x = read_number(v, p);
    if (!(x > 0.0)) throw InputError(p, "must be > 0");
    field = x;
  };
}

std::function<void(const json&, const std::string&)> non_negative(double& field) {
  return [&field](const json& v, const std::string& p) {
    const double x = read_number(v, p);
    if (x < 0.0) throw InputError(p, "must be >= 0");
    field = x;
  };
}

/// A number in (0, 0.5] (Ipopt's range for its bound pushes).
std::function<void(const json&, const std::string&)> fraction(double& field) {
  return [&field](const json& v, const std::string& p) {
    const double x = read_number(v, p);
    if (!(x > 0.0 && x <= 0.5)) throw InputError(p, "must be in (0, 0.5]");
    field = x;
  };
}

std::function<void(const json&, const std::string&)> integer(int& field, int lo, int hi) {
  return [&field, lo, hi](const json& v, const std::string& p) { field = read_int(v, p, lo, hi); };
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
    out.push_back(read_number(a[k], p + "[" + std::to_string(k) + "]"));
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
  return p;
}

CoordinationOptions read_coordination_options(const json& obj, const std::string& path) {
  CoordinationOptions o;
  if (obj.is_null()) return o;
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
  };
  for (const auto& [key, value] : obj.items()) {
    if (key == "meta") continue;
    const auto it = readers.find(key);
    if (it == readers.end()) throw InputError(path + "." + key, "unknown field");
    it->second(value, path + "." + key);
  }
  return o;
}

}  // namespace dercoord
