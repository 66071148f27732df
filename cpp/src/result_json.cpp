#include "dercoord/result_json.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "dercoord/case.hpp"
#include "dercoord/coordination.hpp"
#include "dercoord/power_flow_3ph.hpp"
#include "dercoord/step.hpp"

namespace dercoord {

using nlohmann::json;

const char* branch_kind(const Network& net, Index element) {
  return element < net.n_lines() ? "line" : "transformer";
}

const char* element_kind(const Network& net, ViolationKind kind, Index element) {
  return kind == ViolationKind::Overloading ? branch_kind(net, element) : "node";
}

namespace {

/// Limits of an unbalanced result carry their phase ("a" | "b" | "c"; null for unbalance, a
/// node's); balanced ones have no "phase" key.
void add_phase(ViolationKind kind, int phase, json& o) {
  if (phase >= 0 || kind == ViolationKind::Unbalance) {
    o["phase"] = phase < 0 ? json(nullptr) : json(phase_name(phase));
  }
}

}  // namespace

json violation_json(const Network& net, const Violation& v) {
  json o = {{"kind", to_string(v.kind)}, {"element", element_kind(net, v.kind, v.element)},
            {"id", v.id}, {"value", v.value}, {"limit", v.limit}};
  add_phase(v.kind, v.phase, o);
  return o;
}

namespace {

/// A number, or null when it is not finite (JSON has no NaN / Inf).
json number(double x) { return std::isfinite(x) ? json(x) : json(nullptr); }

// ---------------------------------------------------------------------------------------------
// The power-flow document.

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
  // Over the non-slack nodes (the ones the limits apply to); infinite, so null, when none.
  double vm_min_pu = 0.0, vm_max_pu = 0.0, loading_max_percent = 0.0;
  power_flow_extremes(net, pf, vm_min_pu, vm_max_pu, loading_max_percent);
  s["min_vm_pu"] = number(vm_min_pu);
  s["max_vm_pu"] = number(vm_max_pu);
  s["max_loading_percent"] = pf.loading_percent.size() > 0 ? json(loading_max_percent) : json(nullptr);
  json list = json::array();
  for (const Violation& v : violations) list.push_back(violation_json(net, v));
  s["violations"] = std::move(list);
  return s;
}

// ---------------------------------------------------------------------------------------------
// The step document.

/// The step document's violations: the common fields and how far beyond the limit.
json violations_json(const Network& net, const std::vector<Violation>& vs) {
  json out = json::array();
  for (const Violation& v : vs) {
    json o = violation_json(net, v);
    o["excess"] = v.excess();
    out.push_back(std::move(o));
  }
  return out;
}

json unmet_json(const Network& net, const std::vector<UnmetLimit>& us) {
  json out = json::array();
  for (const UnmetLimit& u : us) {
    json o = {{"kind", to_string(u.kind)}, {"element", element_kind(net, u.kind, u.element)},
              {"id", u.id}, {"socp_value", u.value}, {"limit", u.limit}, {"excess", u.excess()}};
    add_phase(u.kind, u.phase, o);
    out.push_back(std::move(o));
  }
  return out;
}

json after_unmet_json(const std::vector<AfterUnmet>& us) {
  json out = json::array();
  for (const AfterUnmet& u : us) {
    if (!u.has_violation) {
      out.push_back({{"kind", "power_flow_not_converged"}, {"element", nullptr}, {"id", nullptr},
                     {"value", nullptr}, {"limit", nullptr}, {"excess", nullptr},
                     {"cause", to_string(u.cause)}});
      continue;
    }
    const Violation& v = u.violation;
    json o = {{"kind", to_string(v.kind)}, {"element", u.element}, {"id", v.id},
              {"value", v.value}, {"limit", v.limit}, {"excess", v.excess()},
              {"cause", to_string(u.cause)}};
    add_phase(v.kind, v.phase, o);
    out.push_back(std::move(o));
  }
  return out;
}

/// A grid state; an unbalanced one also gives its largest VUF.
json grid_state_json(const Network& net, const GridState& g, bool unbalanced) {
  const bool ok = g.status == PowerFlowStatus::Converged;
  json o = {{"power_flow_status", to_string(g.status)},
            {"vm_min_pu", ok ? number(g.vm_min_pu) : json(nullptr)},
            {"vm_max_pu", ok ? number(g.vm_max_pu) : json(nullptr)},
            {"loading_max_percent", ok ? number(g.loading_max_percent) : json(nullptr)},
            {"losses_kw", ok ? number(g.losses_kw) : json(nullptr)},
            {"violations", violations_json(net, g.violations)}};
  if (unbalanced) o["vuf_max_percent"] = ok ? number(g.vuf_max_percent) : json(nullptr);
  return o;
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
/// Value k of a model readout: one number per element, or [a, b, c] of a three-phase model.
json element_value(const VectorXd& v, Index k, int per_element) {
  if (per_element == 1) return v[k];
  return {v[3 * k], v[3 * k + 1], v[3 * k + 2]};
}

json socp_state_json(const Network& net, const CoordinationResult& cr, int per_element) {
  json nodes = json::object(), lines = json::object(), trafos = json::object();
  if (cr.socp_vm_pu.size() == per_element * net.n_nodes()) {
    for (Index k = 0; k < net.n_nodes(); ++k) {
      nodes[std::to_string(net.data().nodes[k].id)] = element_value(cr.socp_vm_pu, k, per_element);
    }
  }
  if (cr.socp_loading_percent.size() == per_element * net.n_branches()) {
    for (Index k = 0; k < net.n_lines(); ++k) {
      lines[std::to_string(net.data().lines[k].id)] =
          element_value(cr.socp_loading_percent, k, per_element);
    }
    for (Index k = 0; k < net.n_transformers(); ++k) {
      trafos[std::to_string(net.data().transformers[k].id)] =
          element_value(cr.socp_loading_percent, net.n_lines() + k, per_element);
    }
  }
  return {{"vm_pu", nodes}, {"line_loading_percent", lines}, {"transformer_loading_percent", trafos}};
}

}  // namespace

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

namespace {

json phases(const RowMatrixXd& m, Eigen::Index row) { return {m(row, 0), m(row, 1), m(row, 2)}; }

json node_results_3ph(const Network& net, const PowerFlowResult3& pf) {
  json nodes = json::object();
  const auto& d = net.data();
  for (std::size_t i = 0; i < d.nodes.size(); ++i) {
    const auto k = static_cast<Eigen::Index>(i);
    nodes[std::to_string(d.nodes[i].id)] = {{"vm_pu", phases(pf.vm_pu, k)},
                                            {"va_deg", phases(pf.va_deg, k)},
                                            {"vuf_percent", pf.vuf_percent[k]}};
  }
  return nodes;
}

json branch_result_3ph(const PowerFlowResult3& pf, Eigen::Index b) {
  return {{"i_from_a", phases(pf.i_from_a, b)},     {"i_to_a", phases(pf.i_to_a, b)},
          {"loading_percent", phases(pf.loading_percent, b)},
          {"p_from_kw", phases(pf.p_from_kw, b)},   {"q_from_kvar", phases(pf.q_from_kvar, b)},
          {"p_to_kw", phases(pf.p_to_kw, b)},       {"q_to_kvar", phases(pf.q_to_kvar, b)}};
}

void branch_results_3ph(const Network& net, const PowerFlowResult3& pf, json& out) {
  const auto& d = net.data();
  json lines = json::object(), transformers = json::object();
  for (std::size_t i = 0; i < d.lines.size(); ++i)
    lines[std::to_string(d.lines[i].id)] = branch_result_3ph(pf, static_cast<Eigen::Index>(i));
  for (std::size_t i = 0; i < d.transformers.size(); ++i)
    transformers[std::to_string(d.transformers[i].id)] =
        branch_result_3ph(pf, static_cast<Eigen::Index>(d.lines.size() + i));
  out["lines"] = std::move(lines);
  out["transformers"] = std::move(transformers);
}

/// Extremes over the non-slack nodes' phases (the ones the limits apply to); null when none.
void summary_extremes_3ph(const Network& net, const PowerFlowResult3& pf, json& s) {
  const Index slack = net.order()[0];
  double vm_min = std::numeric_limits<double>::infinity(), vm_max = -vm_min, vuf_max = -vm_min;
  for (Index i = 0; i < net.n_nodes(); ++i) {
    if (i == slack) continue;
    vm_min = std::min(vm_min, pf.vm_pu.row(i).minCoeff());
    vm_max = std::max(vm_max, pf.vm_pu.row(i).maxCoeff());
    vuf_max = std::max(vuf_max, pf.vuf_percent[i]);
  }
  s["min_vm_pu"] = number(vm_min);
  s["max_vm_pu"] = number(vm_max);
  s["max_vuf_percent"] = number(vuf_max);
  s["max_loading_percent"] =
      pf.loading_percent.size() > 0 ? json(pf.loading_percent.maxCoeff()) : json(nullptr);
}

json summary_json_3ph(const Network& net, const PowerFlowResult3& pf,
                      const std::vector<Violation>& violations) {
  json s = {{"status", to_string(pf.status)}, {"converged", pf.converged()},
            {"iterations", pf.iterations}};
  if (!pf.converged()) {
    for (const char* k : {"losses_kw", "p_slack_kw", "q_slack_kvar", "min_vm_pu", "max_vm_pu",
                          "max_vuf_percent", "max_loading_percent", "violations"})
      s[k] = nullptr;
  } else {
    s["losses_kw"] = pf.losses_kw;
    s["p_slack_kw"] = pf.p_slack_kw;
    s["q_slack_kvar"] = pf.q_slack_kvar;
    summary_extremes_3ph(net, pf, s);
    json list = json::array();
    for (const Violation& v : violations) list.push_back(violation_json(net, v));
    s["violations"] = std::move(list);
  }
  s["method"] = to_string(pf.method_used);
  s["method_reason"] = pf.method_reason;
  return s;
}

}  // namespace

json power_flow_3ph_result_to_json(const Network& net, const PowerFlowResult3& pf,
                                   const std::vector<Violation>& violations) {
  json out = {{"format", kPowerFlowResultFormat}, {"version", 1}, {"phase_model", "unbalanced"}};
  if (pf.converged()) {
    out["nodes"] = node_results_3ph(net, pf);
    branch_results_3ph(net, pf, out);
  } else {
    out["nodes"] = nullptr;
    out["lines"] = nullptr;
    out["transformers"] = nullptr;
  }
  out["summary"] = summary_json_3ph(net, pf, violations);
  return out;
}

namespace {

/// The coordination model's size against the network's (the chain reduction's effect); zeros
/// when the step did not coordinate.
json model_size_json(const CoordinationResult& cr) {
  return {{"model_nodes", cr.model_nodes}, {"model_branches", cr.model_branches},
          {"network_nodes", cr.network_nodes}, {"network_branches", cr.network_branches}};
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
    gap_branch = {{"element", branch_kind(net, cr.gap_branch)},
                  {"id", cr.gap_branch_id}};
  }
  const bool unbalanced = c.phase_model == PhaseModel::Unbalanced;
  json out = {{"format", kStepResultFormat},
          {"case", c.name},
          {"coordinated", r.coordinated},
          {"status", to_string(cr.status)},
          {"ipopt_status", cr.ipopt_status},
          {"iterations", cr.iterations},
          {"objective_eur_per_h", objective_json(cr.objective)},
          {"relaxation_gap_max_pu", number(cr.relaxation_gap_max_pu)},
          {"relaxation_gap_branch", gap_branch},
          {"unmet_limits", unmet_json(net, cr.unmet_limits)},
          {"feasible", r.feasible},
          {"after_unmet", after_unmet_json(r.after_unmet)},
          {"households", households},
          {"before", grid_state_json(net, r.before, unbalanced)},
          {"after", grid_state_json(net, r.after, unbalanced)},
          {"rounds", rounds_json(net, cr.rounds)},
          {"warm_start", r.warm_start},
          {"model_size", model_size_json(cr)},
          {"socp", socp_state_json(net, cr, unbalanced ? 3 : 1)},
          {"timings_s",
           {{"power_flow_before", r.timings.power_flow_before_s},
            {"model_build", r.timings.model_build_s},
            {"solve", r.timings.solve_s},
            {"recheck", r.timings.recheck_s},
            {"total", r.timings.total_s}}}};
  if (unbalanced) out["phase_model"] = "unbalanced";
  return out;
}

}  // namespace dercoord
