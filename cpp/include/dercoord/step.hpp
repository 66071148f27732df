#pragma once
/// One real-time operation step (model.md section 6):
/// 1. power flow on the schedules (`scheduled_setpoint` of every household);
/// 2. check the limits;
/// 3. no violation: return the schedules unchanged -- no model is built, nothing is solved;
/// 4. violation (or a power flow that does not converge): `coordinate` (SOCP + re-check rounds)
///    and return its set-points with the grid state before and after.
/// `run_step` is the one-off form; `StepSession` (step_session.hpp) binds a case once and
/// steps it with new inputs, keeping the model structure and the solver point.
#include <limits>
#include <string>
#include <vector>

#include "dercoord/coordination.hpp"

namespace dercoord {

struct StepOptions {
  CoordinationOptions coordination;
  /// Start of the coordination solve: the `coordination.solver_point` of an earlier step of
  /// the same grid and devices (empty: cold start). Only speed depends on it, never the result
  /// beyond the solver's tolerance.
  PrimalDualPoint warm_start;
  /// false: never coordinate (the schedules are implemented as they are; the grid state is
  /// still computed and checked). The uncontrolled runs of the closed loop use it.
  bool control = true;
};

/// Grid state of one power flow, summarised.
struct GridState {
  PowerFlowStatus status = PowerFlowStatus::Diverged;
  double vm_min_pu = 0.0;             ///< over non-slack nodes
  double vm_max_pu = 0.0;
  double loading_max_percent = 0.0;
  double losses_kw = 0.0;
  /// Largest voltage unbalance factor over the non-slack nodes (%); NaN for a balanced grid.
  double vuf_max_percent = std::numeric_limits<double>::quiet_NaN();
  std::vector<Violation> violations;  ///< every violation of the case's limits
};

struct StepTimings {
  double power_flow_before_s = 0.0;
  double model_build_s = 0.0;
  double solve_s = 0.0;
  double recheck_s = 0.0;
  double total_s = 0.0;
};

/// Why a limit is still violated in the after-state (StepResult::after_unmet).
enum class UnmetCause : std::uint8_t {
  SoftLimitSlack,         ///< the SOCP itself could not meet it (its soft-limit slack is active)
  RoundsExhausted,        ///< the relaxation / re-check rounds ran out before it was met
  SolverFailure,          ///< no usable solve: the schedules stand
  PowerFlowNotConverged,  ///< the after power flow did not converge: no state to check
  NotControlled,          ///< StepOptions::control was false: the schedules stand
};
std::string to_string(UnmetCause c);

/// One limit the after-state does not meet, and why.
struct AfterUnmet {
  UnmetCause cause = UnmetCause::RoundsExhausted;
  bool has_violation = false;  ///< false for PowerFlowNotConverged (no element, no value)
  Violation violation;
  std::string element;         ///< node | line | transformer ("" without a violation)
};

struct StepResult {
  bool coordinated = false;                    ///< whether the SOCP was solved
  std::vector<HouseholdSetpoint> setpoints;    ///< per household: what to implement
  std::vector<HouseholdCurtailment> curtailments;
  GridState before;                            ///< at the schedules
  GridState after;                             ///< at `setpoints` (== before if not coordinated)
  /// The power flows of `before` and `after`: balanced for a balanced case, else the `_3ph`
  /// ones (the other pair stays empty).
  PowerFlowResult power_flow_before;
  PowerFlowResult power_flow_after;
  PowerFlowResult3 power_flow_before_3ph;
  PowerFlowResult3 power_flow_after_3ph;
  CoordinationResult coordination;             ///< status NotRun when not coordinated
  StepTimings timings;
  /// What became of StepOptions::warm_start: "none" (none given), "not needed" (no
  /// coordination), "used", or "not used: <why>" (another layout, or the warm solve failed
  /// and the cold start answered).
  std::string warm_start = "none";
  /// Whether the step reached a feasible state: the after power flow converged and violates
  /// no limit (beyond the re-check tolerances when coordinated). False whenever after_unmet
  /// is not empty: a step result never looks clean while its after-state is violated.
  bool feasible = false;
  /// Every violation left in the after-state with its cause (one PowerFlowNotConverged entry
  /// when the after power flow did not converge); empty exactly when `feasible`.
  std::vector<AfterUnmet> after_unmet;
  /// Instrumentation: power flows this step solved (1 at the schedules + 1 per re-check
  /// round) and coordination-model structures it built (0 when a kept one fitted).
  int power_flow_solves = 0;
  int structure_builds = 0;
};

/// One-off step: builds the model structure when it coordinates (`StepSession` keeps it
/// between steps; both run the same code).
/// An unbalanced case (`phase_model: "unbalanced"`) is decided on the three-phase model
/// (`coordinate_3ph`) and checked in the unbalanced power flow: the `_3ph` power flows of the
/// result are set, GridState has `vuf_max_percent` and violations their phase.
StepResult run_step(const Network& net, const Case& c, const StepOptions& opt = {});
/// The same with the phase-frame network of `c`'s network built once by the caller
/// (`c` must be unbalanced).
StepResult run_step(const PhaseNetwork& pnet, const Case& c, const StepOptions& opt = {});

/// The summary of one power flow against `limits` (violations empty if it did not converge).
/// Every violation counts, however small (this is what triggers coordination).
GridState grid_state(const Network& net, const PowerFlowResult& pf, const Limits& limits);

/// Same, ignoring violations below the re-check tolerances of `opt` (after coordination: a
/// voltage 1e-9 pu below its limit is the solver's tolerance, not a grid problem).
GridState grid_state(const Network& net, const PowerFlowResult& pf, const Limits& limits,
                     const CoordinationOptions& opt);
/// The same for an unbalanced power flow: extremes over every phase, violations per phase.
GridState grid_state(const PhaseNetwork& pnet, const PowerFlowResult3& pf, const Limits& limits,
                     const CoordinationOptions& opt);

}  // namespace dercoord
