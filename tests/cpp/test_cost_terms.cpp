// The paper's cost terms (model.md section 4), checked against hand-computed values.
#include <gtest/gtest.h>

#include "dercoord/cost_terms.hpp"

namespace dercoord {
namespace {

TEST(CostTerms, EvCostFollowsThePaperFormula) {
  // c0 (1 - SoC) / (T_max - t + 1) = 1440 * 0.75 / (96 - 1 + 1) = 11.25
  EXPECT_DOUBLE_EQ(ev_curtailment_cost_eur_per_mwh(0.25, 1, 96, 1440.0), 11.25);
  // Last step before departure: the whole remaining weight, 1440 * 0.5 / 1.
  EXPECT_DOUBLE_EQ(ev_curtailment_cost_eur_per_mwh(0.5, 96, 96, 1440.0), 720.0);
}

TEST(CostTerms, EvCostIsZeroWhenFullAndClippedOutsideTheDay) {
  EXPECT_DOUBLE_EQ(ev_curtailment_cost_eur_per_mwh(1.0, 10, 96, 1440.0), 0.0);
  EXPECT_DOUBLE_EQ(ev_curtailment_cost_eur_per_mwh(1.2, 10, 96, 1440.0), 0.0);
  // After departure the denominator stays 1 instead of going to zero or negative.
  EXPECT_DOUBLE_EQ(ev_curtailment_cost_eur_per_mwh(0.0, 120, 96, 1440.0), 1440.0);
}

TEST(CostTerms, HpCostsUseTheNormalisedDeviation) {
  // dT = 2.5 / 5 = 0.5: up = max(10, 75) = 75, dn = max(10, -75) = 10.
  const HpRegulationCost warm = hp_regulation_cost(2.5, 5.0, 10.0, 150.0);
  EXPECT_DOUBLE_EQ(warm.up_eur_per_mwh, 75.0);
  EXPECT_DOUBLE_EQ(warm.dn_eur_per_mwh, 10.0);
  const HpRegulationCost cold = hp_regulation_cost(-4.0, 5.0, 10.0, 150.0);
  EXPECT_DOUBLE_EQ(cold.up_eur_per_mwh, 10.0);
  EXPECT_DOUBLE_EQ(cold.dn_eur_per_mwh, 120.0);
  const HpRegulationCost centred = hp_regulation_cost(0.0, 5.0, 10.0, 150.0);
  EXPECT_DOUBLE_EQ(centred.up_eur_per_mwh, 10.0);
  EXPECT_DOUBLE_EQ(centred.dn_eur_per_mwh, 10.0);
}

TEST(CostTerms, HpDeviationOutsideTheBandIsClipped) {
  EXPECT_DOUBLE_EQ(normalised_tank_deviation(-12.0, 5.0), -1.0);
  EXPECT_DOUBLE_EQ(hp_regulation_cost(-12.0, 5.0, 10.0, 150.0).dn_eur_per_mwh, 150.0);
}

TEST(CostTerms, HouseholdCostsOnlyForPresentDevices) {
  CostParams p;
  StepInfo step;
  step.t = 91;  // 6 steps left
  Household with_all, bare;
  with_all.ev = EvCharger{};
  with_all.ev->soc = 0.5;
  with_all.pv = PvSystem{};
  with_all.hp = HeatPump{};
  with_all.hp->temp_dev_degc = -5.0;
  const std::vector<HouseholdCosts> c = household_costs({with_all, bare}, p, step);
  EXPECT_DOUBLE_EQ(c[0].ev_eur_per_mwh, 1440.0 * 0.5 / 6.0);
  EXPECT_DOUBLE_EQ(c[0].pv_eur_per_mwh, 200.0);
  EXPECT_DOUBLE_EQ(c[0].hp_up_eur_per_mwh, 10.0);
  EXPECT_DOUBLE_EQ(c[0].hp_dn_eur_per_mwh, 150.0);
  EXPECT_DOUBLE_EQ(c[1].ev_eur_per_mwh + c[1].pv_eur_per_mwh + c[1].hp_up_eur_per_mwh +
                       c[1].hp_dn_eur_per_mwh,
                   0.0);
  EXPECT_DOUBLE_EQ(largest_cost_eur_per_mwh(c, p), 200.0);
}

TEST(CostTerms, EachEvWeighsWithItsOwnDeparture) {
  // c_ev_j = c0 (1 - SoC_j) / (T_dep_j - t + 1): at t = 10 an EV leaving at step 12 has 3
  // steps left, one leaving at 30 has 21; one without a departure uses t_max = 96 (87 left).
  const CostParams p;
  StepInfo step;
  step.t = 10;
  Household soon, late, unset;
  for (Household* h : {&soon, &late, &unset}) {
    h->ev = EvCharger{};
    h->ev->soc = 0.25;
  }
  soon.ev->departure_step = 12;
  late.ev->departure_step = 30;
  const std::vector<HouseholdCosts> c = household_costs({soon, late, unset}, p, step);
  EXPECT_DOUBLE_EQ(c[0].ev_eur_per_mwh, 1440.0 * 0.75 / 3.0);
  EXPECT_DOUBLE_EQ(c[1].ev_eur_per_mwh, 1440.0 * 0.75 / 21.0);
  EXPECT_DOUBLE_EQ(c[2].ev_eur_per_mwh, 1440.0 * 0.75 / 87.0);
  soon.ev->departure_step = 5;  // already past its departure: the full remaining weight
  EXPECT_DOUBLE_EQ(household_costs({soon}, p, step)[0].ev_eur_per_mwh, 1440.0 * 0.75);
}

}  // namespace
}  // namespace dercoord
