#pragma once
/// Households and their controllable devices, with one step's forecasts, schedules and states
/// (model.md sections 3, 5 and 6). Signs: every power here is positive in its natural direction
/// (consumption for load/EV/HP, generation for PV); reactive power of PV and EV is positive when
/// injected into the grid, HP reactive power follows its fixed (lagging) power factor.
#include <optional>
#include <string>
#include <vector>

#include "dercoord/types.hpp"

namespace dercoord {

/// Where a load or device is connected: one phase to neutral, or three-phase balanced (a
/// third of its power on each phase).
enum class Phase : std::uint8_t { A = 0, B = 1, C = 2, ABC = 3 };
std::string to_string(Phase p);
/// "a" | "b" | "c" | "abc"; throws InputError(path, ...) otherwise.
Phase parse_phase(const std::string& text, const std::string& path);

struct PvSystem {
  double s_kva = 4.5;          ///< inverter rating S_pv (kVA), > 0
  double p_fore_kw = 0.0;      ///< forecast of available active power this step (kW), 0 <= p <= s
  double pf_min = 0.9;         ///< minimum power factor cos(phi_max), in (0, 1]
  double q_sched_kvar = 0.0;   ///< reactive set-point the uncontrolled power flow uses (kvar)
  std::optional<Phase> phase;  ///< absent: the household's phase
};

struct EvCharger {
  double s_kva = 3.68;          ///< charger rating S_ev (kVA), > 0
  double p_sched_kw = 0.0;      ///< scheduled charging power this step p_ev_max (kW), 0 <= p <= s
  double pf_min = 0.9;          ///< minimum power factor cos(phi_max), in (0, 1]
  double soc = 0.0;             ///< state of charge (energy delivered / needed), in [0, 1]
  double q_sched_kvar = 0.0;    ///< reactive set-point the uncontrolled power flow uses (kvar)
  /// This EV's departure T_dep in the step frame of StepInfo (first step it is gone, 1..);
  /// 0: not given, the case's `step.t_max` stands for it (every EV leaves at the period's end).
  int departure_step = 0;
  std::optional<Phase> phase;   ///< absent: the household's phase
};

struct HeatPump {
  double p_max_kw = 0.0;        ///< electrical capacity p_hp_max (kW), > 0
  double p_set_kw = 0.0;        ///< scheduled power this step (kW), 0 <= p <= p_max
  double pf = 0.95;             ///< fixed power factor (lagging), in (0, 1]
  double temp_dev_degc = 0.0;   ///< tank temperature deviation from its reference (degC)
  double temp_band_degc = 5.0;  ///< allowed deviation either way (degC), > 0
  std::optional<Phase> phase;   ///< absent: the household's phase
};

struct Household {
  Id id = 0;
  std::string name;
  Id node = 0;                 ///< node id it is connected to
  double p_load_kw = 0.0;      ///< base (uncontrollable) load forecast (kW), may be negative
  double q_load_kvar = 0.0;    ///< base reactive load forecast (kvar)
  std::optional<PvSystem> pv;
  std::optional<EvCharger> ev;
  std::optional<HeatPump> hp;
  Phase phase = Phase::ABC;    ///< the base load's phase (and the devices' default)
};

/// Set-points of one household (engineering units, natural signs as above).
struct HouseholdSetpoint {
  double p_ev_kw = 0.0, q_ev_kvar = 0.0;
  double p_pv_kw = 0.0, q_pv_kvar = 0.0;
  double p_hp_kw = 0.0, q_hp_kvar = 0.0;
};

/// tan(acos(pf)): reactive per active power at power factor pf in (0, 1].
double tan_of_power_factor(double pf);

/// The schedules as they stand, without control: EV at its schedule, PV at its forecast,
/// HP at its set-point with its fixed power factor.
HouseholdSetpoint scheduled_setpoint(const Household& h);

/// Net injection (kW, kvar, generation positive) of one household at given set-points.
void household_injection(const Household& h, const HouseholdSetpoint& sp, double& p_kw,
                         double& q_kvar);

}  // namespace dercoord
