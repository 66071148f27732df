#pragma once
/// One real-time operation step (model.md section 6):
/// 1. power flow on the schedules (`scheduled_setpoint` of every household);
/// 2. check the limits;
/// 3. no violation: return the schedules unchanged -- no model is built, nothing is solved;
/// 4. violation (or a power flow that does not converge): `coordinate` (SOCP + re-check rounds)
///    and return its set-points with the grid state before and after.
/// `run_step` is the one-off form; `StepSession` (step_session.hpp) binds a case once and
/// steps it with new inputs, keeping the model structure and the solver point.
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
  std::vector<Violation> violations;  ///< every violation of the case's limits
};

struct StepTimings {
  double power_flow_before_s = 0.0;
  double model_build_s = 0.0;
  double solve_s = 0.0;
  double recheck_s = 0.0;
  double total_s = 0.0;
};

struct StepResult {
  bool coordinated = false;                    ///< whether the SOCP was solved
  std::vector<HouseholdSetpoint> setpoints;    ///< per household: what to implement
  std::vector<HouseholdCurtailment> curtailments;
  GridState before;                            ///< at the schedules
  GridState after;                             ///< at `setpoints` (== before if not coordinated)
  PowerFlowResult power_flow_before;
  PowerFlowResult power_flow_after;
  CoordinationResult coordination;             ///< status NotRun when not coordinated
  StepTimings timings;
  /// What became of StepOptions::warm_start: "none" (none given), "not needed" (no
  /// coordination), "used", or "not used: <why>" (another layout, or the warm solve failed
  /// and the cold start answered).
  std::string warm_start = "none";
  /// Instrumentation: power flows this step solved (1 at the schedules + 1 per re-check
  /// round) and coordination-model structures it built (0 when a kept one fitted).
  int power_flow_solves = 0;
  int structure_builds = 0;
};

/// One-off step: builds the model structure when it coordinates (`StepSession` keeps it
/// between steps; both run the same code).
StepResult run_step(const Network& net, const Case& c, const StepOptions& opt = {});

/// The summary of one power flow against `limits` (violations empty if it did not converge).
/// Every violation counts, however small (this is what triggers coordination).
GridState grid_state(const Network& net, const PowerFlowResult& pf, const Limits& limits);

/// Same, ignoring violations below the re-check tolerances of `opt` (after coordination: a
/// voltage 1e-9 pu below its limit is the solver's tolerance, not a grid problem).
GridState grid_state(const Network& net, const PowerFlowResult& pf, const Limits& limits,
                     const CoordinationOptions& opt);

}  // namespace dercoord
