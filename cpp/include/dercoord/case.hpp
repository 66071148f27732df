#pragma once
/// A case: the network, the households with one step's data, limits, costs and options.
/// This is what `dercoord_cli case.json` reads and what `dercoord.run_step` takes.
#include <string>
#include <vector>

#include "dercoord/errors.hpp"
#include "dercoord/household.hpp"
#include "dercoord/limits.hpp"
#include "dercoord/network.hpp"
#include "dercoord/power_flow.hpp"

namespace dercoord {

/// Cost parameters of the coordination objective (paper Table "Cost terms"), EUR/MWh.
struct CostParams {
  double c_loss = 32.0;     ///< losses
  double c_pv = 200.0;      ///< PV curtailment
  double c0_ev = 1440.0;    ///< EV curtailment scale: c_ev = c0 (1 - SoC) / (T_max - t + 1)
  double c_hp_min = 10.0;   ///< HP regulation floor: c_hp = max(c_hp_min, c_hp_slope * |dT|)
  double c_hp_slope = 150.0;
};

/// Where the step sits in the day (for the EV cost term).
struct StepInfo {
  int t = 1;       ///< step index, 1..t_max
  int t_max = 96;  ///< steps in the control period (departure at the end)
};

/// Which engines a case's power flow uses (docs/case_format.md, "Three-phase cases").
enum class PhaseModel : std::uint8_t { Balanced = 0, Unbalanced = 1 };
std::string to_string(PhaseModel m);
/// "balanced" | "unbalanced"; throws InputError(path, ...) otherwise.
PhaseModel parse_phase_model(const std::string& text, const std::string& path);

struct Case {
  std::string name;
  NetworkData network;
  std::vector<Household> households;
  Limits limits;
  CostParams costs;
  StepInfo step;
  PowerFlowOptions power_flow;
  PhaseModel phase_model = PhaseModel::Balanced;
};

/// Validate everything that is not the network (households, limits, costs, step, power-flow
/// options); household nodes must be ids of `c.network.nodes`. Problems go to `sink`, with the
/// field path, e.g. `households[12].ev.s_kva: must be finite and > 0`.
void validate_case_data(const Case& c, ProblemSink& sink);
/// The same, throwing InputError at the first problem.
void validate_case_data(const Case& c);
/// What a step can change, throwing InputError at the first problem: the households' values
/// (loads, forecasts, schedules, states), limits, costs, step and power-flow options; not the
/// household ids and nodes, which `validate_case_data` checked when the case was bound.
void validate_step_values(const Case& c);

/// Net node injections (kW, kvar; NetworkData node order) of all households at given set-points.
void node_injections(const Network& net, const std::vector<Household>& households,
                     const std::vector<HouseholdSetpoint>& setpoints, VectorXd& p_kw,
                     VectorXd& q_kvar);

}  // namespace dercoord
