#pragma once
/// A grid and its households bound once, stepped many times (the closed loop, a DSO's
/// 15-minute cycle). What does not change between steps is built once: the network, the
/// households' ratings, power factors and nodes, limits, costs and options, the coordination
/// model's structure for the current device layout (rebuilt only when a device starts or
/// stops having headroom, i.e. when `socp_structure_fits` fails) and the last solver point.
/// Each step carries only what changes, as arrays in household order (`StepInputs`), and
/// returns the same typed `StepResult` as `run_step`, whose one-off path is the same code.
///
/// Work per step: one power flow at the schedules; when a limit is violated, the coordination
/// rounds, each followed by one re-check power flow. `StepResult::power_flow_solves` and
/// `structure_builds` count them (instrumentation, no global state).
///
/// An unbalanced case (`phase_model: "unbalanced"`) is stepped on the three-phase model
/// (`coordinate_3ph`), its phase-frame network built once with the session.
///
/// Not thread-safe: one session per thread (the `Network` inside is immutable and could be
/// shared, the structure and the solver point are not).
#include <optional>
#include <vector>

#include "dercoord/lindist3flow_model.hpp"
#include "dercoord/step.hpp"

namespace dercoord {

/// What changes from step to step, one entry per household (case household order). Values of
/// a device the household does not have are ignored. Units: kW, kvar, degC; SoC in [0, 1].
struct StepInputs {
  VectorXd p_load_kw;         ///< base load forecast
  VectorXd q_load_kvar;       ///< base reactive load forecast
  VectorXd pv_p_fore_kw;      ///< PV available power forecast, 0 <= p <= inverter rating
  VectorXd ev_p_sched_kw;     ///< EV scheduled charging power, 0 <= p <= charger rating
  VectorXd ev_soc;            ///< EV state of charge (delivered / needed)
  VectorXd hp_p_set_kw;       ///< HP scheduled power, 0 <= p <= p_max
  VectorXd hp_temp_dev_degc;  ///< tank deviation from its reference
  /// Each EV's departure step (EvCharger::departure_step; 0: the period's end). Empty: every
  /// EV keeps the case's.
  VectorXi ev_departure_step;
  StepInfo step;              ///< t, t_max of the EV cost term
};

struct ImplementedState {
  PowerFlowResult power_flow;         ///< balanced case
  PowerFlowResult3 power_flow_3ph;    ///< unbalanced case
  GridState state;
};

class StepSession {
 public:
  /// `c` must be valid for `net` (as the case reader returns them). Throws InputError for an
  /// unbalanced case the three-phase model does not take (a YNyn transformer, named).
  StepSession(Network net, Case c);

  /// Start every coordinated step whose options carry no warm start from the solver point of
  /// the session's last coordinated step (same optimum to the solver's tolerance, fewer
  /// iterations; docs/coordination.md, "Warm start"), and reuse the Ipopt application of the
  /// session's last solve where the model's sparsity is the same (KeptSolver).
  void set_warm_start_from_last(bool on) noexcept { warm_from_last_ = on; }

  /// One step on `in`. Throws InputError (path `households[k].<field>` or `step_inputs.<name>`)
  /// for inputs that do not fit the case; the session is unchanged then.
  StepResult step(const StepInputs& in, const StepOptions& opt = {});
  /// One step on the households' values as they stand (the case's own, or the last inputs).
  StepResult step(const StepOptions& opt = {});

  /// The grid state of what was implemented: the households' actual base loads with the given
  /// set-points (where a forecast was wrong, this differs from the step's `after`), checked
  /// against `limits` with the re-check tolerances of `opt`. One power flow; the session is
  /// unchanged.
  ImplementedState implemented(const VectorXd& p_load_kw, const VectorXd& q_load_kvar,
                               const std::vector<HouseholdSetpoint>& setpoints,
                               const Limits& limits, const CoordinationOptions& opt = {}) const;

  const Network& network() const noexcept { return net_; }
  /// The static case with the last step's inputs written into its households.
  const Case& current_case() const noexcept { return case_; }
  /// Structures built over the session's life (one per device layout met, at most).
  int structure_builds() const noexcept { return structure_builds_; }
  const PrimalDualPoint& last_solver_point() const noexcept { return last_point_; }
  /// Solves that reused the session's Ipopt application and with it the LDL' ordering and
  /// symbolic analysis of an earlier solve (KeptSolver, ipopt_socp.hpp): only a session that
  /// warm starts keeps one.
  int solver_reuses() const noexcept { return kept_solver_.reuses(); }

 private:
  Network net_;
  Case case_;
  std::optional<PhaseNetwork> pnet_;  ///< unbalanced cases only
  SocpStructure structure_;
  Lin3Structure structure_3ph_;
  bool has_structure_ = false;
  int structure_builds_ = 0;
  bool warm_from_last_ = false;
  PrimalDualPoint last_point_;
  KeptSolver kept_solver_;  ///< the balanced model's last LDL' solve

  const SocpStructure& structure_for_step(int& builds);
  const Lin3Structure& structure_3ph_for_step(int& builds);
  StepResult run(const StepOptions& opt);
};

/// The households of `households` with the values of `in` written in (sizes checked).
void apply_step_inputs(const StepInputs& in, std::vector<Household>& households);

/// Per-household values of many steps (steps x households, row-major), at the schedules.
struct ScheduleRows {
  RowMatrixXd p_load_kw, q_load_kvar, pv_p_fore_kw, ev_p_sched_kw, hp_p_set_kw;
};

/// Node injections (steps x nodes, kW / kvar, generation positive) of every step with each
/// device at its schedule (`scheduled_setpoint`, `household_injection`): the input of a
/// batched power flow over a year. Throws InputError naming a matrix of the wrong shape.
void scheduled_node_injections(const Network& net, const std::vector<Household>& households,
                               const ScheduleRows& rows, RowMatrixXd& p_kw, RowMatrixXd& q_kvar);

}  // namespace dercoord
