#include "dercoord/household.hpp"

#include <cmath>

#include "dercoord/errors.hpp"

namespace dercoord {

std::string to_string(Phase p) {
  switch (p) {
    case Phase::A: return "a";
    case Phase::B: return "b";
    case Phase::C: return "c";
    case Phase::ABC: return "abc";
  }
  return "unknown";
}

Phase parse_phase(const std::string& text, const std::string& path) {
  if (text == "a") return Phase::A;
  if (text == "b") return Phase::B;
  if (text == "c") return Phase::C;
  if (text == "abc") return Phase::ABC;
  throw InputError(path, "must be \"a\", \"b\", \"c\" or \"abc\", got \"" + text + "\"");
}

double tan_of_power_factor(double pf) { return std::sqrt(std::max(0.0, 1.0 - pf * pf)) / pf; }

HouseholdSetpoint scheduled_setpoint(const Household& h) {
  HouseholdSetpoint sp;
  if (h.pv) {
    sp.p_pv_kw = h.pv->p_fore_kw;
    sp.q_pv_kvar = h.pv->q_sched_kvar;
  }
  if (h.ev) {
    sp.p_ev_kw = h.ev->p_sched_kw;
    sp.q_ev_kvar = h.ev->q_sched_kvar;
  }
  if (h.hp) {
    sp.p_hp_kw = h.hp->p_set_kw;
    sp.q_hp_kvar = h.hp->p_set_kw * tan_of_power_factor(h.hp->pf);
  }
  return sp;
}

void household_injection(const Household& h, const HouseholdSetpoint& sp, double& p_kw,
                         double& q_kvar) {
  p_kw = sp.p_pv_kw - h.p_load_kw - sp.p_ev_kw - sp.p_hp_kw;
  q_kvar = sp.q_pv_kvar + sp.q_ev_kvar - sp.q_hp_kvar - h.q_load_kvar;
}

}  // namespace dercoord
