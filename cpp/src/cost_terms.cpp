#include "dercoord/cost_terms.hpp"

#include <algorithm>

namespace dercoord {

double ev_curtailment_cost_eur_per_mwh(double soc, int t, int t_max, double c0_eur_per_mwh) {
  const double soc_clipped = std::clamp(soc, 0.0, 1.0);
  // Steps left until departure, this one included; never below one (see header).
  const int steps_left = std::max(1, t_max - t + 1);
  return c0_eur_per_mwh * (1.0 - soc_clipped) / static_cast<double>(steps_left);
}

int ev_departure_step(const EvCharger& ev, const StepInfo& step) noexcept {
  return ev.departure_step > 0 ? ev.departure_step : step.t_max;
}

double normalised_tank_deviation(double temp_dev_degc, double band_degc) {
  return std::clamp(temp_dev_degc / band_degc, -1.0, 1.0);
}

HpRegulationCost hp_regulation_cost(double temp_dev_degc, double band_degc,
                                    double c_min_eur_per_mwh, double slope_eur_per_mwh) {
  const double dt = normalised_tank_deviation(temp_dev_degc, band_degc);
  HpRegulationCost c;
  c.up_eur_per_mwh = std::max(c_min_eur_per_mwh, slope_eur_per_mwh * dt);
  c.dn_eur_per_mwh = std::max(c_min_eur_per_mwh, -slope_eur_per_mwh * dt);
  return c;
}

std::vector<HouseholdCosts> household_costs(const std::vector<Household>& households,
                                            const CostParams& costs, const StepInfo& step) {
  std::vector<HouseholdCosts> out(households.size());
  for (std::size_t k = 0; k < households.size(); ++k) {
    const Household& h = households[k];
    HouseholdCosts& c = out[k];
    if (h.ev) {
      c.ev_eur_per_mwh = ev_curtailment_cost_eur_per_mwh(h.ev->soc, step.t,
                                                         ev_departure_step(*h.ev, step), costs.c0_ev);
    }
    if (h.pv) c.pv_eur_per_mwh = costs.c_pv;
    if (h.hp) {
      const HpRegulationCost hp = hp_regulation_cost(h.hp->temp_dev_degc, h.hp->temp_band_degc,
                                                     costs.c_hp_min, costs.c_hp_slope);
      c.hp_up_eur_per_mwh = hp.up_eur_per_mwh;
      c.hp_dn_eur_per_mwh = hp.dn_eur_per_mwh;
    }
  }
  return out;
}

double largest_cost_eur_per_mwh(const std::vector<HouseholdCosts>& per_household,
                                const CostParams& costs) {
  double largest = costs.c_loss;
  for (const HouseholdCosts& c : per_household) {
    largest = std::max({largest, c.ev_eur_per_mwh, c.pv_eur_per_mwh, c.hp_up_eur_per_mwh,
                        c.hp_dn_eur_per_mwh});
  }
  return largest;
}

}  // namespace dercoord
