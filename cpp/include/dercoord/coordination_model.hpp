#pragma once
/// What the round loop of `coordinate` (coordination.hpp) asks of a formulation, and the
/// readouts every formulation returns in the same form.
///
/// The loop (solve -> set-points -> AC power flow -> violations -> tighten or re-weight ->
/// solve again) is written once against `CoordinationModel`; DistFlow (`DistFlowModel`,
/// distflow_model.hpp) implements it, and a three-phase LinDist3Flow implements the same
/// interface without a second loop. An abstract class rather than a template parameter: the
/// loop runs one to four rounds per step, each around an Ipopt solve of milliseconds, so a
/// virtual call costs nothing measurable; in exchange the loop is compiled once, in
/// coordination.cpp, without knowing any formulation's header or keeping a list of explicit
/// instantiations. (Templates stay where the arithmetic is hot: the power flow's phase tags.)
///
/// A model object lives for one `coordinate` call and owns what the rounds change in it (the
/// limits it enforces, its loss weights); the solver's structure and the case stay the
/// caller's and must outlive it.
#include <cstdint>
#include <string>
#include <vector>

#include "dercoord/household.hpp"
#include "dercoord/limits.hpp"
#include "dercoord/qcqp_terms.hpp"
#include "dercoord/types.hpp"

namespace dercoord {

/// How a relaxation writes its cone rows (DistFlow: row (15), distflow_model.hpp). Both forms
/// describe the same set for v_i > 0 (the voltage band keeps v near 1 pu) and have the same
/// optimum; they differ in what Ipopt sees (docs/coordination.md, "Cone form").
enum class ConeForm : std::uint8_t {
  /// (P^2 + Q^2 - a l v_i) / l_rating <= 0: products of two variables with a constant Hessian,
  /// but not a convex function of (P, Q, l, v): to Ipopt the program is non-convex.
  Product,
  /// ((P^2 + Q^2) / (a v_i) - l) / l_rating <= 0: quadratic over linear, convex for v_i > 0,
  /// so every inequality is a convex function <= 0.
  QuadraticOverLinear,
};

/// The options' names of the cone forms: "convex" (QuadraticOverLinear), "product".
inline const char* cone_form_name(ConeForm f) {
  return f == ConeForm::Product ? "product" : "convex";
}

struct CoordinationOptions {
  double tol = 1e-10;               ///< Ipopt tol (scaled objective, see distflow_model.cpp)
  int max_iter = 500;               ///< Ipopt iteration cap per solve
  double max_cpu_time_s = 60.0;     ///< Ipopt CPU-time cap per solve
  int max_recheck_rounds = 3;       ///< re-solves after the first one
  double slack_penalty = 1e5;       ///< soft-limit penalty, multiple of the largest device cost
  double recheck_tol_vm_pu = 1e-6;  ///< power-flow voltage violations below this are met
  double recheck_tol_loading_percent = 1e-4;  ///< same for loading
  double tighten_margin_vm_pu = 1e-5;         ///< extra voltage tightening per round
  double tighten_margin_loading_percent = 1e-3;  ///< extra loading tightening per round
  double unmet_slack_tol = 1e-7;    ///< a soft-limit slack above this means "limit not met"
  /// DistFlow only (a relaxation's options): a branch whose relaxation gap (a l v - P^2 - Q^2)
  /// exceeds this fraction of its squared rating, and whose cone row is inactive by the
  /// primal-dual indicator (scaled gap larger than the row's multiplier: an interior point
  /// leaves gap ~ mu / multiplier on exact, active cones), is "not exact"
  /// (docs/coordination.md).
  double gap_tol_relative = 1e-5;
  /// DistFlow only: re-check rounds weigh the losses of inexact branches with this multiple of
  /// the largest device cost (see coordination.hpp).
  double gap_loss_cost_factor = 2.0;
  /// DistFlow only: the cone row's form; both reach the same optimum. Product by default: in
  /// the convex form the currents have no curvature, and the LDL' (1x1 pivots) then needs
  /// Ipopt's regularisation late on the path, which left small feeders at "acceptable"
  /// (docs/coordination.md, "Cone form", "Barrier method").
  ConeForm cone_form = ConeForm::Product;
  int print_level = 0;              ///< Ipopt print_level
  /// Ipopt's Mehrotra predictor-corrector from the cost start point, and its filter line
  /// search for a solve Mehrotra does not end usable (IpoptSettings::mehrotra;
  /// docs/coordination.md, "Barrier method"). false: the line search only. DistFlow
  /// (balanced) model only: the three-phase model always solves with the line search.
  bool mehrotra = true;
  int mehrotra_max_iter = 200;  ///< IpoptSettings::mehrotra_max_iter

  /// "ldl" (default: SuiteSparse LDL' behind Ipopt's MA27 hook, no lock; a failed solve is
  /// retried with MUMPS) or "mumps" (Debian's MUMPS; solves serialised by a process-wide lock).
  std::string linear_solver = "ldl";
  /// Merge every injection-free chain of lines into one line of the model before Ipopt sees
  /// it (chain_reduction.hpp; docs/coordination.md, "Chain reduction"). Results are reported
  /// per element of the full network, which the re-check always runs on.
  bool reduce_chains = true;
  /// Three-phase model only: before round 0, shift every voltage bound by the linear model's
  /// error at the schedules (the unbalanced power flow's voltage there minus the model's) and
  /// scale every conductor's loading limit by the model's loading over the power flow's, so
  /// that round 0 already aims at the power flow's limits (docs/coordination.md, "Three-phase
  /// model"). The re-check rounds remove what is left.
  bool linear_bias_correction = true;
  /// Warm starts only: how far Ipopt moves the given point and multipliers inside their bounds
  /// (its warm_start_*bound_push; docs/coordination.md, "Warm start").
  double warm_start_bound_push = 3e-2;
  /// The same for the re-check rounds, each started where the round before stopped: only
  /// the violated bounds moved, a little, so the point may stay close to them (three-phase
  /// rural3 summer: the rounds after the first took 43 and 33 iterations at 3e-2, 21 and 15
  /// at 1e-4; docs/coordination.md, "Three-phase model").
  double recheck_warm_start_bound_push = 1e-4;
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
  double value = 0.0;    ///< SOCP vm_pu or loading_percent (vuf_percent for Unbalance)
  double limit = 0.0;    ///< the limit enforced in that solve, same unit
  int phase = -1;        ///< as Violation::phase: 0, 1, 2 in a three-phase model, else -1
  double excess() const noexcept { return value > limit ? value - limit : limit - value; }
  /// Whether the power flow's violation `v` is this limit (same kind, element and phase).
  bool is(const Violation& v) const noexcept {
    return kind == v.kind && element == v.element && phase == v.phase;
  }
};

/// The largest relaxation gap of a solution and where it is (a model without a relaxation
/// reports 0 at no branch).
struct RelaxationGap {
  double max_pu = 0.0;
  Index branch = -1;  ///< branch position (lines then transformers), -1 if none
  Id branch_id = 0;   ///< its user id
};

/// Schedules minus set-points, per household: the same for every formulation.
std::vector<HouseholdCurtailment> curtailments_from(const std::vector<Household>& households,
                                                    const std::vector<HouseholdSetpoint>& sp);

/// One formulation as the round loop sees it. Solution vectors are in the layout of `qcqp()`.
class CoordinationModel {
 public:
  CoordinationModel() = default;
  CoordinationModel(const CoordinationModel&) = delete;
  CoordinationModel& operator=(const CoordinationModel&) = delete;
  virtual ~CoordinationModel() = default;

  /// The structure the solver sees (sizes, terms, patterns, warm-start keys).
  virtual const QcqpStructure& qcqp() const = 0;
  /// Bounds, objective and start of the next solve, under the limits and weights as they are.
  virtual QcqpStepData step_data() const = 0;
  /// Set-points (kW, kvar) of every household, in the case's order.
  virtual std::vector<HouseholdSetpoint> setpoints(const std::vector<double>& x) const = 0;
  /// The objective's parts at x with the case's own costs, whatever weights the round used.
  virtual ObjectiveParts objective(const QcqpStepData& d, const std::vector<double>& x) const = 0;
  virtual RelaxationGap relaxation_gap(const std::vector<double>& x) const = 0;
  /// Limits the model itself could not meet at x (its soft-limit slacks are active).
  virtual std::vector<UnmetLimit> unmet(const std::vector<double>& x) const = 0;
  /// The model's own voltages (per node, case order) and loadings (per branch position); a
  /// three-phase model gives three values per element, node-major (3 k + phase).
  virtual void state(const std::vector<double>& x, VectorXd& vm_pu,
                     VectorXd& loading_percent) const = 0;
  /// Called when the power flow found violations the model did not see: whether the model
  /// changed its weights instead (then `tighten` is not called this round); `n_inexact`
  /// counts the elements that made it do so.
  virtual bool raise_loss_weights(const std::vector<double>& x, const std::vector<double>& lambda,
                                  int& n_inexact) = 0;
  /// Tighten the enforced limits by the errors the power flow observed at the round's
  /// solution x.
  virtual void tighten(const std::vector<Violation>& violations, const std::vector<double>& x) = 0;
};

}  // namespace dercoord
