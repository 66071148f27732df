#include "dercoord/case.hpp"

#include <cmath>
#include <unordered_map>
#include <unordered_set>

#include "dercoord/errors.hpp"

namespace dercoord {
namespace {

bool finite_positive(double v) { return std::isfinite(v) && v > 0.0; }
bool power_factor(double pf) { return std::isfinite(pf) && pf > 0.0 && pf <= 1.0; }

// The path of one household's field ("households[3]" + ".pv" + ".s_kva"), made into a string
// only when a check fails: a closed loop validates every household at every step.
struct HouseholdPath {
  std::size_t index;
  const char* device;  // "", ".pv", ".ev" or ".hp"

  HouseholdPath of_device(const char* device_name) const { return {index, device_name}; }
};
std::string operator+(const HouseholdPath& path, const char* field) {
  return "households[" + std::to_string(path.index) + "]" + path.device + field;
}

template <class Base>
bool require_within(ProblemSink& sink, double v, double lo, double hi, const Base& base,
                    const char* field, const char* what) {
  const bool ok = std::isfinite(v) && v >= lo && v <= hi;
  if (!ok)
    sink.input(base + field, "must be within [" + std::to_string(lo) + ", " + std::to_string(hi) +
                                 "] (" + what + "), got " + std::to_string(v));
  return ok;
}

// Each device: a check that depends on a value reported bad is skipped (it would only echo it).

void validate_pv(const PvSystem& pv, const HouseholdPath& path, ProblemSink& sink) {
  const bool rated = sink.require(finite_positive(pv.s_kva), path, ".s_kva", "must be finite and > 0");
  const bool p_ok = rated && require_within(sink, pv.p_fore_kw, 0.0, pv.s_kva, path, ".p_fore_kw",
                                            "0 to the inverter rating s_kva");
  sink.require(power_factor(pv.pf_min), path, ".pf_min", "must be in (0, 1]");
  const bool q_ok = sink.require(std::isfinite(pv.q_sched_kvar), path, ".q_sched_kvar", "must be finite");
  if (p_ok && q_ok)
    sink.require(std::hypot(pv.p_fore_kw, pv.q_sched_kvar) <= pv.s_kva * (1.0 + 1e-9),
                 path, ".q_sched_kvar", "p_fore_kw and q_sched_kvar exceed the rating s_kva");
}

void validate_ev(const EvCharger& ev, const HouseholdPath& path, ProblemSink& sink) {
  const bool rated = sink.require(finite_positive(ev.s_kva), path, ".s_kva", "must be finite and > 0");
  const bool p_ok = rated && require_within(sink, ev.p_sched_kw, 0.0, ev.s_kva, path, ".p_sched_kw",
                                            "0 to the charger rating s_kva");
  sink.require(power_factor(ev.pf_min), path, ".pf_min", "must be in (0, 1]");
  require_within(sink, ev.soc, 0.0, 1.0, path, ".soc", "a state of charge");
  const bool q_ok = sink.require(std::isfinite(ev.q_sched_kvar), path, ".q_sched_kvar", "must be finite");
  if (p_ok && q_ok)
    sink.require(std::hypot(ev.p_sched_kw, ev.q_sched_kvar) <= ev.s_kva * (1.0 + 1e-9),
                 path, ".q_sched_kvar", "p_sched_kw and q_sched_kvar exceed the rating s_kva");
  sink.require(ev.departure_step >= 0, path, ".departure_step",
               "must be >= 0 (the EV's departure step; 0: step.t_max)");
}

void validate_hp(const HeatPump& hp, const HouseholdPath& path, ProblemSink& sink) {
  if (sink.require(finite_positive(hp.p_max_kw), path, ".p_max_kw", "must be finite and > 0"))
    require_within(sink, hp.p_set_kw, 0.0, hp.p_max_kw, path, ".p_set_kw", "0 to the capacity p_max_kw");
  sink.require(power_factor(hp.pf), path, ".pf", "must be in (0, 1]");
  sink.require(std::isfinite(hp.temp_dev_degc), path, ".temp_dev_degc", "must be finite");
  sink.require(finite_positive(hp.temp_band_degc), path, ".temp_band_degc", "must be finite and > 0");
}

void validate_household_values(const Household& h, const HouseholdPath& path, ProblemSink& sink) {
  sink.require(std::isfinite(h.p_load_kw), path, ".p_load_kw", "must be finite");
  sink.require(std::isfinite(h.q_load_kvar), path, ".q_load_kvar", "must be finite");
  if (h.pv) validate_pv(*h.pv, path.of_device(".pv"), sink);
  if (h.ev) validate_ev(*h.ev, path.of_device(".ev"), sink);
  if (h.hp) validate_hp(*h.hp, path.of_device(".hp"), sink);
}

void validate_households(const Case& c, ProblemSink& sink) {
  std::unordered_set<Id> node_ids;
  for (const Node& n : c.network.nodes) node_ids.insert(n.id);
  std::unordered_map<Id, std::size_t> seen;
  for (std::size_t k = 0; k < c.households.size(); ++k) {
    const Household& h = c.households[k];
    const HouseholdPath path{k, ""};
    const auto [it, fresh] = seen.emplace(h.id, k);
    if (!fresh)
      sink.input(path + ".id", "duplicate id " + std::to_string(h.id) + " (also households[" +
                                   std::to_string(it->second) + "])");
    // The message of Network::node_position, which the network built from these nodes gives.
    if (node_ids.count(h.node) == 0)
      sink.input(path + ".node", "unknown node id " + std::to_string(h.node));
    validate_household_values(h, path, sink);
  }
}

void validate_costs(const CostParams& c, ProblemSink& sink) {
  const std::pair<double, const char*> fields[] = {{c.c_loss, "costs.c_loss"},
                                                   {c.c_pv, "costs.c_pv"},
                                                   {c.c0_ev, "costs.c0_ev"},
                                                   {c.c_hp_min, "costs.c_hp_min"},
                                                   {c.c_hp_slope, "costs.c_hp_slope"}};
  for (const auto& [v, path] : fields)
    sink.require(std::isfinite(v) && v >= 0.0, path, "must be finite and >= 0 (EUR/MWh)");
}

void validate_step(const StepInfo& s, ProblemSink& sink) {
  if (sink.require(s.t_max >= 1, "step.t_max", "must be >= 1") && (s.t < 1 || s.t > s.t_max))
    sink.input("step.t", "must be within 1..t_max (" + std::to_string(s.t_max) + "), got " +
                             std::to_string(s.t));
}

void validate_case_settings(const Case& c, ProblemSink& sink) {
  sink.attempt([&] { validate_limits(c.limits, "limits"); });  // limits.cpp: first problem only
  if (c.limits.vuf_max_percent)
    sink.require(std::isfinite(*c.limits.vuf_max_percent) && *c.limits.vuf_max_percent > 0.0,
                 "limits.vuf_max_percent", "must be finite and > 0 (percent)");
  validate_costs(c.costs, sink);
  validate_step(c.step, sink);
  sink.require(std::isfinite(c.power_flow.tol_pu) && c.power_flow.tol_pu > 0.0, "power_flow.tol_pu",
               "must be finite and > 0");
  sink.require(c.power_flow.max_iter >= 1, "power_flow.max_iter", "must be >= 1");
}

}  // namespace

void validate_case_data(const Case& c, ProblemSink& sink) {
  validate_households(c, sink);
  validate_case_settings(c, sink);
}

void validate_step_values(const Case& c) {
  ProblemSink first_error;
  for (std::size_t k = 0; k < c.households.size(); ++k)
    validate_household_values(c.households[k], HouseholdPath{k, ""}, first_error);
  validate_case_settings(c, first_error);
}

std::string to_string(PhaseModel m) { return m == PhaseModel::Balanced ? "balanced" : "unbalanced"; }

PhaseModel parse_phase_model(const std::string& text, const std::string& path) {
  if (text == "balanced") return PhaseModel::Balanced;
  if (text == "unbalanced") return PhaseModel::Unbalanced;
  throw InputError(path, "must be \"balanced\" or \"unbalanced\", got \"" + text + "\"");
}

void validate_case_data(const Case& c) {
  ProblemSink first_error;
  validate_case_data(c, first_error);
}

void node_injections(const Network& net, const std::vector<Household>& households,
                     const std::vector<HouseholdSetpoint>& setpoints, VectorXd& p_kw,
                     VectorXd& q_kvar) {
  if (setpoints.size() != households.size())
    throw InputError("setpoints", "has " + std::to_string(setpoints.size()) +
                                      " entries, expected one per household (" +
                                      std::to_string(households.size()) + ")");
  p_kw = VectorXd::Zero(net.n_nodes());
  q_kvar = VectorXd::Zero(net.n_nodes());
  for (std::size_t k = 0; k < households.size(); ++k) {
    double p = 0.0, q = 0.0;
    household_injection(households[k], setpoints[k], p, q);
    const Index pos = net.position_of(households[k].node);
    if (pos < 0) net.node_position(households[k].node, "households[" + std::to_string(k) + "].node");
    p_kw[pos] += p;
    q_kvar[pos] += q;
  }
}

}  // namespace dercoord
