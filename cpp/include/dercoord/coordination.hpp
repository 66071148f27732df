#pragma once
/// Coordination: solve the SOCP of one step, re-check its set-points with the AC power flow,
/// tighten the limits the power flow still sees violated and solve again (model.md section 3).
///
/// Steps of `coordinate`:
/// 1. structure (once per network + household set) and cost terms of the step; with
///    `reduce_chains` (default) the model is that of the chain-reduced network
///    (chain_reduction.hpp) and every readout is mapped back to the full network's elements;
///    the re-check below always runs on the full network;
/// 2. round 0: solve with the case's limits;
/// 3. apply the set-points in `solve_power_flow`, check the case's limits (violations smaller
///    than `recheck_tol_*` count as met: they are solver tolerance, not grid problems);
/// 4. a violation the SOCP already could not meet (its soft-limit slack is active) is
///    reported, not chased. Any other one comes from the relaxation (a cone that is not tight)
///    or the solver's tolerances: tighten that element's bound by the observed error plus a margin,
///      vm_min <- vm_min + (v_min - vm_pf) + margin, vm_max <- vm_max - (vm_pf - v_max) - margin,
///      loading_max <- loading_max * limit / loading_pf - margin   (i.e. l_max * (.)^2),
///    and solve again, at most `max_recheck_rounds` times;
///    Exception (not in the paper): when the violation comes with an inexact relaxation
///    (branches whose gap a l v - P^2 - Q^2 is not ~0), tightening does not help: the SOCP
///    meets a tighter voltage bound with more fictitious losses, which are cheaper (c_loss)
///    than curtailing PV (c_pv) -- the classic failure of the relaxation under over-voltage.
///    Such a round instead raises the loss weight of every branch (once) to
///    gap_loss_cost_factor x the largest device cost, which makes fictitious losses dearer
///    than any curtailment, and leaves the bounds as they are; later rounds tighten as above.
///    The price: real losses weigh more in those rounds, so reactive absorption looks dearer. Round 0 is always the paper's
///    model; the objective parts are always evaluated with the paper's c_loss.
/// 5. the result holds the last round whose solve was usable; every round is reported.
/// A failed first solve leaves the schedules unchanged and says so in `status`.
/// Warm start: round 0 may start from the solver point of an earlier step (`warm_start`,
/// usually the previous step's `solver_point`); every later round starts from the round before.
/// A point that does not fit is not used (`warm_start_note` says why) and costs nothing else.
///
/// The loop is written once against `CoordinationModel` (coordination_model.hpp says why an
/// interface): `coordinate_rounds` runs it for any formulation; the `coordinate` overloads run
/// it for DistFlow (`DistFlowModel`).
///
/// Units of the result: set-points kW / kvar; objective parts EUR/h (cost rate of the step's
/// deviations: EUR/MWh x MW; multiply by the step length in hours for EUR per step).
#include <string>
#include <vector>

#include "dercoord/case.hpp"
#include "dercoord/coordination_model.hpp"
#include "dercoord/ipopt_socp.hpp"
#include "dercoord/limits.hpp"
#include "dercoord/power_flow.hpp"
#include "dercoord/power_flow_3ph.hpp"
#include "dercoord/socp_model.hpp"

namespace dercoord {

struct RoundReport {
  int round = 0;
  SolveStatus status = SolveStatus::NotRun;
  int iterations = 0;
  std::string linear_solver;           ///< the one that produced this round's solution
  bool warm_started = false;           ///< its solution came from a warm-started solve
  std::string message;                 ///< why a fallback solve ran (MUMPS, cold start), if one did
  double objective_eur_per_h = 0.0;
  double relaxation_gap_max_pu = 0.0;
  PowerFlowStatus pf_status = PowerFlowStatus::Diverged;
  double pf_vm_min_pu = 0.0;           ///< over non-slack nodes
  double pf_vm_max_pu = 0.0;
  double pf_loading_max_percent = 0.0;
  std::vector<Violation> violations;   ///< power-flow violations (beyond recheck_tol_*)
  std::vector<UnmetLimit> unmet;       ///< limits the SOCP itself could not meet
  int inexact_branches = 0;            ///< branches with a gap above gap_tol_relative
  bool loss_weight_raised = false;     ///< the next round raised loss weights (not bounds)
  double solve_s = 0.0;
  double recheck_s = 0.0;
};

struct CoordinationTimings {
  double model_build_s = 0.0;  ///< structure, costs, bounds (all rounds)
  double solve_s = 0.0;        ///< Ipopt (all rounds)
  double recheck_s = 0.0;      ///< power flow + limit check (all rounds)
  double total_s = 0.0;
};

struct CoordinationResult {
  SolveStatus status = SolveStatus::NotRun;  ///< of the round the set-points come from
  int ipopt_status = 0;                      ///< Ipopt's own code of that round
  std::vector<HouseholdSetpoint> setpoints;  ///< per household (case order)
  std::vector<HouseholdCurtailment> curtailments;
  ObjectiveParts objective;
  int iterations = 0;                        ///< Ipopt iterations, all rounds
  double relaxation_gap_max_pu = 0.0;        ///< max over branches of a l v_from - P^2 - Q^2
  Index gap_branch = -1;                     ///< branch position (lines then transformers)
  Id gap_branch_id = 0;
  std::vector<UnmetLimit> unmet_limits;      ///< soft limits the SOCP could not meet
  VectorXd socp_vm_pu;                       ///< per node (case order), sqrt(v)
  VectorXd socp_loading_percent;             ///< per branch (lines then transformers)
  PowerFlowResult power_flow;                ///< at the returned set-points (balanced)
  PowerFlowResult3 power_flow_3ph;           ///< the same, of `coordinate_3ph`
  std::vector<Violation> remaining_violations;  ///< of that power flow (beyond recheck_tol_*)
  std::vector<RoundReport> rounds;
  CoordinationTimings timings;
  /// Where the solver stopped in the round the set-points come from: the warm start of the
  /// next step (empty if no solve was usable).
  PrimalDualPoint solver_point;
  /// Why a given warm start was not used (empty if it was, or if none was given).
  std::string warm_start_note;
  /// Power flows this call ran: one per round whose solve was usable (its re-check).
  int power_flow_solves = 0;
  /// 1 when this call built a `SocpStructure` (none given, or the given one did not fit the
  /// households' devices), else 0. (The chain-reduced model a given structure carries is
  /// built by the first call that uses it and not counted here.)
  int structure_builds = 0;
  /// Size of the model Ipopt solved (after the chain reduction, if any) and of the network
  /// the re-check ran on.
  Index model_nodes = 0;
  Index model_branches = 0;
  Index network_nodes = 0;
  Index network_branches = 0;
};

/// Solve + re-check rounds for one step. Throws InputError only for bad input (e.g. a
/// household at an unknown node); solver trouble is a status.
/// `warm_start` (may be null): the solver point of an earlier solve, see the header block.
CoordinationResult coordinate(const Network& net, const Case& c, const CoordinationOptions& opt,
                              const PrimalDualPoint* warm_start = nullptr);

/// Same, with a structure built earlier for this network and household set (saves the build),
/// and (optional) the Ipopt application of an earlier solve to reuse where it fits (KeptSolver).
CoordinationResult coordinate(const Network& net, const Case& c, const SocpStructure& structure,
                              const CoordinationOptions& opt,
                              const PrimalDualPoint* warm_start = nullptr,
                              KeptSolver* kept = nullptr);

/// The rounds of `coordinate` for any formulation: `model` starts from the case's limits and
/// is changed by the rounds (tightened limits, raised weights). Does not fill
/// `structure_builds` nor time a structure build: the caller built the model.
CoordinationResult coordinate_rounds(CoordinationModel& model, const Network& net, const Case& c,
                                     const CoordinationOptions& opt,
                                     const PrimalDualPoint* warm_start = nullptr,
                                     KeptSolver* kept = nullptr);

struct Lin3Structure;  // lindist3flow_model.hpp

/// The three-phase coordination of an unbalanced case: the LinDist3Flow model
/// (lindist3flow_model.hpp), its set-points re-checked in the unbalanced power flow and the
/// violated phase's bound tightened, the same rounds as `coordinate`. `structure` (may be
/// null: built here) must have been built for this network; it is rebuilt if it does not fit
/// the households' devices. No chain reduction (model_nodes == network_nodes).
/// `at_schedules` (may be null): the unbalanced power flow with every household at its
/// schedules, for `linear_bias_correction`.
CoordinationResult coordinate_3ph(const PhaseNetwork& pnet, const Case& c,
                                  const Lin3Structure* structure, const CoordinationOptions& opt,
                                  const PrimalDualPoint* warm_start = nullptr,
                                  const PowerFlowResult3* at_schedules = nullptr);
/// The rounds for any formulation decided on the three-phase grid.
CoordinationResult coordinate_rounds_3ph(CoordinationModel& model, const PhaseNetwork& pnet,
                                         const Case& c, const CoordinationOptions& opt,
                                         const PrimalDualPoint* warm_start = nullptr);

/// Violations of `pf` beyond the re-check tolerances of `opt`.
std::vector<Violation> significant_violations(const Network& net, const PowerFlowResult& pf,
                                              const Limits& limits,
                                              const CoordinationOptions& opt);

/// Smallest / largest voltage over the non-slack nodes and largest loading of a power flow.
void power_flow_extremes(const Network& net, const PowerFlowResult& pf, double& vm_min_pu,
                         double& vm_max_pu, double& loading_max_percent);

}  // namespace dercoord
