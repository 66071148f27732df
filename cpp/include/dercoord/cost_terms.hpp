#pragma once
/// Cost terms of the coordination objective (paper Table "Cost terms", model.md section 4).
///
/// All costs are in EUR/MWh. They weigh the deviation of each device from its schedule:
/// - c_ev_j = c0 (1 - SoC_j) / (T_dep_j - t + 1): an EV close to its own departure T_dep_j
///   with an empty battery is expensive to curtail. T_dep_j is the EV's `departure_step`, or
///   the case's T_max where it has none (the paper's single departure). SoC is clipped to
///   [0, 1]; the denominator is kept >= 1 so that a step at or after departure (t >= T_dep)
///   gets the full remaining weight c0 (1 - SoC).
/// - c_hp_up = max(c_min, slope dT), c_hp_dn = max(c_min, -slope dT), with the normalised tank
///   deviation dT = temp_dev / band clipped to [-1, 1]. The paper states dT in [-1, 1]; clipping
///   keeps a tank that has already left its band at the paper's largest weight instead of
///   letting the weight grow without bound (the comfort check in the driver reports the breach).
///   A warm tank (dT > 0) makes extra consumption (up) costly, a cold tank makes curtailment
///   (dn) costly.
/// - c_loss and c_pv are constants of the case.
#include <vector>

#include "dercoord/case.hpp"

namespace dercoord {

/// c_ev (EUR/MWh) of one EV at state of charge `soc` in step `t`, departing at `t_max`.
double ev_curtailment_cost_eur_per_mwh(double soc, int t, int t_max, double c0_eur_per_mwh);

/// The departure step the EV cost term uses for `ev`: its own, else the period's end.
int ev_departure_step(const EvCharger& ev, const StepInfo& step) noexcept;

/// Normalised tank deviation dT = temp_dev / band, clipped to [-1, 1].
double normalised_tank_deviation(double temp_dev_degc, double band_degc);

struct HpRegulationCost {
  double up_eur_per_mwh = 0.0;  ///< c_hp_up: cost of consuming more than scheduled
  double dn_eur_per_mwh = 0.0;  ///< c_hp_dn: cost of consuming less than scheduled
};

/// c_hp_up, c_hp_dn (EUR/MWh) of one heat pump from its tank deviation.
HpRegulationCost hp_regulation_cost(double temp_dev_degc, double band_degc,
                                    double c_min_eur_per_mwh, double slope_eur_per_mwh);

/// The cost weights of one household's devices (0 for an absent device).
struct HouseholdCosts {
  double ev_eur_per_mwh = 0.0;     ///< EV curtailment
  double pv_eur_per_mwh = 0.0;     ///< PV curtailment
  double hp_up_eur_per_mwh = 0.0;  ///< HP upward regulation
  double hp_dn_eur_per_mwh = 0.0;  ///< HP downward regulation
};

/// Cost weights of every household (same order as `households`).
std::vector<HouseholdCosts> household_costs(const std::vector<Household>& households,
                                            const CostParams& costs, const StepInfo& step);

/// The largest weight any term of the objective carries (EUR/MWh), at least c_loss; used to
/// scale the objective and to set the soft-limit penalty above every device cost.
double largest_cost_eur_per_mwh(const std::vector<HouseholdCosts>& per_household,
                                const CostParams& costs);

}  // namespace dercoord
