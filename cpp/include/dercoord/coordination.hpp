#pragma once
/// Coordination: solve the SOCP of one step, re-check its set-points with the AC power flow,
/// tighten the limits the power flow still sees violated and solve again (model.md section 3).
///
/// Steps of `coordinate`:
/// 1. structure (once per network + household set) and cost terms of the step;
/// 2. round 0: solve with the case's limits;
/// 3. apply the set-points in `solve_power_flow`, check the case's limits (violations smaller
///    than `recheck_tol_*` count as met: they are solver tolerance, not grid problems);
/// 4. a violation the SOCP already could not meet (its soft-limit slack is active) is
///    reported, not chased. Any other one comes from the relaxation or the neglected shunts:
///    tighten that element's bound by the observed error plus a margin,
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
/// Units of the result: set-points kW / kvar; objective parts EUR/h (cost rate of the step's
/// deviations: EUR/MWh x MW; multiply by the step length in hours for EUR per step).
#include <string>
#include <vector>

#include "dercoord/case.hpp"
#include "dercoord/ipopt_socp.hpp"
#include "dercoord/limits.hpp"
#include "dercoord/power_flow.hpp"
#include "dercoord/socp_model.hpp"

namespace dercoord {

struct CoordinationOptions {
  double tol = 1e-10;               ///< Ipopt tol (scaled objective, see socp_model.cpp)
  int max_iter = 500;               ///< Ipopt iteration cap per solve
  double max_cpu_time_s = 60.0;     ///< Ipopt CPU-time cap per solve
  int max_recheck_rounds = 3;       ///< re-solves after the first one
  double slack_penalty = 1e5;       ///< soft-limit penalty, multiple of the largest device cost
  double recheck_tol_vm_pu = 1e-6;  ///< power-flow voltage violations below this are met
  double recheck_tol_loading_percent = 1e-4;  ///< same for loading
  double tighten_margin_vm_pu = 1e-5;         ///< extra voltage tightening per round
  double tighten_margin_loading_percent = 1e-3;  ///< extra loading tightening per round
  double unmet_slack_tol = 1e-7;    ///< a soft-limit slack above this means "limit not met"
  /// A branch whose relaxation gap (a l v - P^2 - Q^2) exceeds this fraction of its squared
  /// rating, and whose cone row is inactive by the primal-dual indicator (scaled gap larger
  /// than the row's multiplier: an interior point leaves gap ~ mu / multiplier on exact,
  /// active cones), is "not exact" (docs/coordination.md).
  double gap_tol_relative = 1e-5;
  /// Re-check rounds weigh the losses of inexact branches with this multiple of the largest
  /// device cost (see the header block).
  double gap_loss_cost_factor = 2.0;
  int print_level = 0;              ///< Ipopt print_level
  /// "ldl" (default: SuiteSparse LDL' behind Ipopt's MA27 hook, no lock; a failed solve is
  /// retried with MUMPS) or "mumps" (Debian's MUMPS; solves serialised by a process-wide lock).
  std::string linear_solver = "ldl";
  /// Warm starts only: how far Ipopt moves the given point and multipliers inside their bounds
  /// (its warm_start_*bound_push; docs/coordination.md, "Warm start").
  double warm_start_bound_push = 3e-2;
};

/// Deviation of one household from its schedules (kW, all >= 0).
struct HouseholdCurtailment {
  double p_ev_dn_kw = 0.0;  ///< EV charging curtailed
  double p_pv_dn_kw = 0.0;  ///< PV curtailed
  double p_hp_up_kw = 0.0;  ///< HP consuming more than scheduled
  double p_hp_dn_kw = 0.0;  ///< HP consuming less than scheduled
};

/// The objective (1) split into its terms, EUR/h.
struct ObjectiveParts {
  double loss_eur_per_h = 0.0;
  double ev_eur_per_h = 0.0;
  double pv_eur_per_h = 0.0;
  double hp_up_eur_per_h = 0.0;
  double hp_dn_eur_per_h = 0.0;
  double slack_penalty_eur_per_h = 0.0;  ///< soft limits; 0 when every limit is met
  double total_eur_per_h = 0.0;
};

/// A limit the SOCP could not meet (its slack is active), with the SOCP's value.
struct UnmetLimit {
  ViolationKind kind = ViolationKind::UnderVoltage;
  Index element = 0;     ///< node position / branch position (lines then transformers)
  Id id = 0;             ///< the element's user id
  double value = 0.0;    ///< SOCP vm_pu or loading_percent
  double limit = 0.0;    ///< the limit enforced in that solve, same unit
  double excess() const noexcept { return value > limit ? value - limit : limit - value; }
};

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
  PowerFlowResult power_flow;                ///< at the returned set-points
  std::vector<Violation> remaining_violations;  ///< of that power flow (beyond recheck_tol_*)
  std::vector<RoundReport> rounds;
  CoordinationTimings timings;
  /// Where the solver stopped in the round the set-points come from: the warm start of the
  /// next step (empty if no solve was usable).
  PrimalDualPoint solver_point;
  /// Why a given warm start was not used (empty if it was, or if none was given).
  std::string warm_start_note;
};

/// Solve + re-check rounds for one step. Throws InputError only for bad input (e.g. a
/// household at an unknown node); solver trouble is a status.
/// `warm_start` (may be null): the solver point of an earlier solve, see the header block.
CoordinationResult coordinate(const Network& net, const Case& c, const CoordinationOptions& opt,
                              const PrimalDualPoint* warm_start = nullptr);

/// Same, with a structure built earlier for this network and household set (saves the build).
CoordinationResult coordinate(const Network& net, const Case& c, const SocpStructure& structure,
                              const CoordinationOptions& opt,
                              const PrimalDualPoint* warm_start = nullptr);

/// Violations of `pf` beyond the re-check tolerances of `opt`.
std::vector<Violation> significant_violations(const Network& net, const PowerFlowResult& pf,
                                              const Limits& limits,
                                              const CoordinationOptions& opt);

/// Smallest / largest voltage over the non-slack nodes and largest loading of a power flow.
void power_flow_extremes(const Network& net, const PowerFlowResult& pf, double& vm_min_pu,
                         double& vm_max_pu, double& loading_max_percent);

}  // namespace dercoord
