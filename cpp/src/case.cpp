#include "dercoord/case.hpp"

#include <cmath>
#include <unordered_map>

#include "dercoord/errors.hpp"

namespace dercoord {
namespace {

void require(bool ok, const std::string& path, const char* reason) {
  if (!ok) throw InputError(path, reason);
}

void require_finite(double v, const std::string& path) {
  require(std::isfinite(v), path, "must be finite");
}

void require_positive(double v, const std::string& path) {
  require(std::isfinite(v) && v > 0.0, path, "must be finite and > 0");
}

void require_power_factor(double pf, const std::string& path) {
  require(std::isfinite(pf) && pf > 0.0 && pf <= 1.0, path, "must be in (0, 1]");
}

void require_within(double v, double lo, double hi, const std::string& path,
                    const std::string& what) {
  if (!std::isfinite(v) || v < lo || v > hi)
    throw InputError(path, "must be within [" + std::to_string(lo) + ", " + std::to_string(hi) +
                               "] (" + what + "), got " + std::to_string(v));
}

void validate_pv(const PvSystem& pv, const std::string& path) {
  require_positive(pv.s_kva, path + ".s_kva");
  require_within(pv.p_fore_kw, 0.0, pv.s_kva, path + ".p_fore_kw", "0 to the inverter rating s_kva");
  require_power_factor(pv.pf_min, path + ".pf_min");
  require_finite(pv.q_sched_kvar, path + ".q_sched_kvar");
  require(std::hypot(pv.p_fore_kw, pv.q_sched_kvar) <= pv.s_kva * (1.0 + 1e-9),
          path + ".q_sched_kvar", "p_fore_kw and q_sched_kvar exceed the rating s_kva");
}

void validate_ev(const EvCharger& ev, const std::string& path) {
  require_positive(ev.s_kva, path + ".s_kva");
  require_within(ev.p_sched_kw, 0.0, ev.s_kva, path + ".p_sched_kw", "0 to the charger rating s_kva");
  require_power_factor(ev.pf_min, path + ".pf_min");
  require_within(ev.soc, 0.0, 1.0, path + ".soc", "a state of charge");
  require_finite(ev.q_sched_kvar, path + ".q_sched_kvar");
  require(std::hypot(ev.p_sched_kw, ev.q_sched_kvar) <= ev.s_kva * (1.0 + 1e-9),
          path + ".q_sched_kvar", "p_sched_kw and q_sched_kvar exceed the rating s_kva");
}

void validate_hp(const HeatPump& hp, const std::string& path) {
  require_positive(hp.p_max_kw, path + ".p_max_kw");
  require_within(hp.p_set_kw, 0.0, hp.p_max_kw, path + ".p_set_kw", "0 to the capacity p_max_kw");
  require_power_factor(hp.pf, path + ".pf");
  require_finite(hp.temp_dev_degc, path + ".temp_dev_degc");
  require_positive(hp.temp_band_degc, path + ".temp_band_degc");
}

void validate_costs(const CostParams& c) {
  const std::pair<double, const char*> fields[] = {{c.c_loss, "costs.c_loss"},
                                                   {c.c_pv, "costs.c_pv"},
                                                   {c.c0_ev, "costs.c0_ev"},
                                                   {c.c_hp_min, "costs.c_hp_min"},
                                                   {c.c_hp_slope, "costs.c_hp_slope"}};
  for (const auto& [v, path] : fields)
    require(std::isfinite(v) && v >= 0.0, path, "must be finite and >= 0 (EUR/MWh)");
}

}  // namespace

void validate_case_data(const Case& c, const Network& net) {
  std::unordered_map<Id, std::size_t> seen;
  for (std::size_t k = 0; k < c.households.size(); ++k) {
    const Household& h = c.households[k];
    const std::string path = "households[" + std::to_string(k) + "]";
    const auto [it, fresh] = seen.emplace(h.id, k);
    if (!fresh)
      throw InputError(path + ".id", "duplicate id " + std::to_string(h.id) + " (also households[" +
                                         std::to_string(it->second) + "])");
    net.node_position(h.node, path + ".node");
    require_finite(h.p_load_kw, path + ".p_load_kw");
    require_finite(h.q_load_kvar, path + ".q_load_kvar");
    if (h.pv) validate_pv(*h.pv, path + ".pv");
    if (h.ev) validate_ev(*h.ev, path + ".ev");
    if (h.hp) validate_hp(*h.hp, path + ".hp");
  }
  validate_limits(c.limits, "limits");
  validate_costs(c.costs);
  require(c.step.t_max >= 1, "step.t_max", "must be >= 1");
  if (c.step.t < 1 || c.step.t > c.step.t_max)
    throw InputError("step.t", "must be within 1..t_max (" + std::to_string(c.step.t_max) +
                                   "), got " + std::to_string(c.step.t));
  require(std::isfinite(c.power_flow.tol_pu) && c.power_flow.tol_pu > 0.0, "power_flow.tol_pu",
          "must be finite and > 0");
  require(c.power_flow.max_iter >= 1, "power_flow.max_iter", "must be >= 1");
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
    const Index pos = net.node_position(households[k].node, "households[" + std::to_string(k) + "].node");
    p_kw[pos] += p;
    q_kvar[pos] += q;
  }
}

}  // namespace dercoord
