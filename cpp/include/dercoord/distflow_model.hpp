#pragma once
/// The DistFlow formulation of the coordination model of the paper, equations (1)-(19), as a
/// smooth QCQP for Ipopt (model.md section 3): its structure (built once per network and
/// household set), its per-step data (bounds, costs, starting point) and, in
/// distflow_solution.cpp, the readouts of a solution (set-points, objective parts, relaxation
/// gaps, the model's voltages and loadings, unmet limits) with `DistFlowModel`, the
/// formulation as the round loop of `coordinate` sees it (coordination_model.hpp).
/// No Ipopt in here: this header says *which* variables and constraints there are;
/// `qcqp_terms.hpp` stores them as terms, `ipopt_socp.hpp` says how Ipopt sees them and
/// `model_keys.hpp` what a solver point must match to be reused.
///
/// Per-unit (internal only): system base 1 MVA, so p_pu = p_kw / 1000; v = |V|^2 (pu^2, node
/// base = its nominal voltage); l = |I|^2 (pu^2 of the branch's current base at its from node);
/// r, x the series impedance of the power flow's pi model (`BranchPu::z_pf_pu`); l is the
/// squared current through it (pu; the from-node current for lines). A transformer's off-nominal ratio t enters as a = 1/|t|^2 on v_from
/// (a = 1 for lines and nominal taps, which gives the paper's equations unchanged).
///
/// Variables (only for the devices a household has):
///   household j: p_ev, q_ev (only if p_ev_sched > 0), p_pv, q_pv (only if p_pv_fore > 0),
///                p_hp_up, p_hp_dn; p_hp = p_set + p_hp_up - p_hp_dn is substituted
///                (q_hp = p_hp tan phi_hp). A device without headroom (schedule / forecast 0)
///                is pinned to p = q = 0 by (7)/(8) and the wedges, so it is left out: a
///                constant, not a variable. This, the substitution and the merged voltage
///                rows below leave the optimum exactly the paper's; they only shrink the
///                KKT system Ipopt factorises every iteration (docs/coordination.md).
///   branch b (from i to j): P_b, Q_b (sending end), l_b
///   node i: v_i (slack fixed at vm_slack^2)
///   soft limits: s_lo_i, s_hi_i (pu^2 of voltage squared) per non-slack node,
///                s_l_b (fraction of the branch's rating squared) per branch; all >= 0.
/// Constraints (rows), each written so that its values are of order one:
///   (12)/(13) node balance P and Q at every non-slack node j:
///        sum_k P_jk - P_ij + r l - sum p_pv + sum p_ev + sum (p_up - p_dn)
///                                                   = -p_load_j - sum p_set
///        sum_k Q_jk - Q_ij + x l - sum q_pv - sum q_ev + sum tan_hp (p_up - p_dn)
///                                                   = -q_load_j - sum tan_hp p_set
///   (14) voltage drop: v_j - a v_i + 2 (r P + x Q) - (r^2 + x^2) l = 0
///   (15) cone (the relaxation), divided by l_rating (ConeForm): (P^2 + Q^2 - a l v_i) / l_rating
///        <= 0, or the convex ((P^2 + Q^2) / (a v_i) - l) / l_rating <= 0
///   (16) v_min^2 <= v_j + s_lo_j - s_hi_j <= v_max^2 (one range row; same optimum as the
///        paper's two rows v + s_lo >= v_min^2, v - s_hi <= v_max^2)
///   (17) loading at both terminals, as a fraction of the rating squared:
///        |I_end|^2 / I_rated^2 - s_l <= (loading_max / 100)^2, with |I_end|^2 linear in
///        (l, P, Q, v) through the pi shunts y = g + jb (exact where the cone is tight):
///        from end |I_s + y_f V_i'|^2 = l + 2 (g_f P - b_f Q) + |y_f|^2 a v_i,
///        to end   |I_s - y_t V_j|^2  = l - 2 (g_t (P - r l) - b_t (Q - x l)) + |y_t|^2 v_j.
///        Both rows share the branch's slack s_l. Without shunts both reduce to l / l_rating.
///   (3),(5) disc: (p^2 + q^2) / S^2 <= 1 ; (4),(6) wedges: (+-q - p tan phi_max) / S <= 0
///   (10)/(11) HP: with p_hp substituted, 0 <= p_up <= p_max - p_set, 0 <= p_dn <= p_set
///        (the paper's p_up >= p_hp - p_set, p_dn >= p_set - p_hp, 0 <= p_hp <= p_max have the
///        same optimum: costs are >= 0, so at most one of p_up, p_dn is positive)
/// Bounds (7)-(9): 0 <= p_ev <= p_ev_sched, 0 <= p_pv <= p_pv_fore,
///   |q| <= S, l >= 0, v >= 0.
/// Objective (1) in EUR/h (costs EUR/MWh x powers MW): c_loss sum r l + sum_j (c_ev (p_ev_sched -
///   p_ev) + c_pv (p_pv_fore - p_pv) + c_up p_up + c_dn p_dn) + penalty (sum s_lo + s_hi + s_l).
///
/// Every constraint is linear terms plus products of two variables with constant coefficients
/// or quadratic-over-linear terms (the convex cone), so the model is stored as such terms once
/// per network + household set (`SocpStructure`, a `QcqpStructure` with the indices of what
/// each variable and row stands for); the Jacobian and the Hessian of the Lagrangian follow
/// exactly from them. What changes per step (bounds, schedules, costs, tightened limits) is
/// `SocpStepData`.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "dercoord/case.hpp"
#include "dercoord/coordination_model.hpp"
#include "dercoord/cost_terms.hpp"
#include "dercoord/qcqp_terms.hpp"

namespace dercoord {

// ---- structure (distflow_model.cpp) ----

struct ChainReductionCache;  // chain_reduction.hpp

/// Squared current at one branch terminal as a fraction of its rated current squared, linear
/// in the model's variables: c_l l + c_P P + c_Q Q + c_v v (row `row` of (17)).
struct TerminalCurrent {
  Index row = -1;
  Index v = -1;  ///< the squared-voltage variable of the terminal's node
  double c_l = 0.0, c_P = 0.0, c_Q = 0.0, c_v = 0.0;
};

/// Indices of one household's variables and device rows (-1 where the device is absent).
struct HouseholdVariables {
  Index p_ev = -1, q_ev = -1;
  Index p_pv = -1, q_pv = -1;
  Index p_hp_up = -1, p_hp_dn = -1;  ///< p_hp = p_set + p_hp_up - p_hp_dn (no variable)
  Index row_ev_disc = -1, row_ev_wedge_hi = -1, row_ev_wedge_lo = -1;
  Index row_pv_disc = -1, row_pv_wedge_hi = -1, row_pv_wedge_lo = -1;
  Index node = 0;       ///< internal node index it feeds
  double tan_hp = 0.0;  ///< q_hp / p_hp of the heat pump (fixed power factor)
};

/// A household's device variables (EV, PV: p and q while it has headroom; HP: p_up, p_dn) and
/// device rows (inverter disc and wedges), appended to a structure. Shared by every
/// formulation: the devices are the same whatever the grid model.
void add_household_variables(QcqpBuilder& sb, const Household& h, HouseholdVariables& hv);
void add_household_rows(QcqpBuilder& sb, const Household& h, HouseholdVariables& hv);
/// The household's device bounds, curtailment costs (EUR/MWh) and start at its schedules.
void fill_household_step_data(QcqpStepData& d, const Household& h, const HouseholdVariables& hv,
                              const HouseholdCosts& c);
/// Bounds of the inverter rows: disc <= 1, wedges <= 0 (unless the bounds dropped them).
void fill_inverter_rows(QcqpStepData& d, const std::vector<HouseholdVariables>& households);
/// Whether variables built for one device layout fit `households` (the same devices have
/// headroom): a structure kept from an earlier step is reusable only then.
bool household_layout_fits(const std::vector<HouseholdVariables>& vars,
                           const std::vector<Household>& households);
/// The devices' parts of the objective (1) at x (EUR/h): EV, PV, HP up / down.
void add_household_objective_parts(const std::vector<HouseholdVariables>& vars,
                                   const std::vector<Household>& households,
                                   const std::vector<HouseholdCosts>& costs,
                                   const std::vector<double>& x, ObjectiveParts& o);

/// The DistFlow model's terms and patterns (the `QcqpStructure` part, which the solver sees)
/// and what each variable and row stands for. Built once per network and household set
/// (device presence, ratings and power factors); immutable after.
struct SocpStructure : QcqpStructure {
  std::vector<HouseholdVariables> households;  ///< same order as the case's households
  std::vector<Index> var_P, var_Q, var_l;      ///< per branch
  std::vector<Index> var_v;                    ///< per internal node
  std::vector<Index> var_s_lo, var_s_hi;       ///< per internal node (-1 for the slack)
  std::vector<Index> var_s_l;                  ///< per branch

  std::vector<Index> row_balance_p, row_balance_q;  ///< per internal node (-1 for the slack)
  std::vector<Index> row_voltage_drop, row_cone;  ///< per branch
  std::vector<Index> row_v_band;               ///< per internal node (-1 for the slack)

  std::vector<double> r_pu, x_pu;      ///< per branch: series impedance (the power flow's pi model)
  std::vector<double> l_rating_sq_pu;  ///< per branch: (rating / current base)^2 at 100 %
  std::vector<double> v_from_factor;   ///< per branch: a = 1 / |ratio|^2
  std::vector<Index> var_v_from;       ///< per branch: v of its from node
  ConeForm cone_form = ConeForm::Product;  ///< how row (15) is written (coordination_model.hpp)
  std::vector<TerminalCurrent> loading_from, loading_to;  ///< per branch, rows (17)
  /// The chain-reduced model of the same network and households (chain_reduction.hpp), built
  /// by the first `coordinate` call that asks for it and shared by copies of this structure.
  std::shared_ptr<ChainReductionCache> chain_reduction;
};

/// Build the structure. Throws InputError if a household's node is unknown.
SocpStructure build_socp_structure(const Network& net, const std::vector<Household>& households,
                                   ConeForm cone_form = ConeForm::Product);

/// Headroom (kW) at or below which a device is left out of the model. A box [0, 1e-12 kW]
/// (seen in random tests) is numerically no box for an interior point: its barrier terms reach
/// 1e30 and Ipopt needed 76-126 iterations instead of ~20. 1 mW is far below any set-point
/// a DSO would send.
inline constexpr double kMinDeviceHeadroomKw = 1e-6;

/// Largest tan(phi_max) a wedge row is written with. The wedge |q| <= p tan phi_max differs
/// from |q| <= p kMaxWedgeTan only where p < |q| / kMaxWedgeTan <= S / 1e4 (under 1.1 W for an
/// 11 kVA charger), a corner an optimum reaches only when the device is curtailed to almost
/// nothing; without the clamp a valid pf_min of 1e-300 puts 1e300 into the Jacobian and sinks
/// the whole step (restoration failure), pf_min 1e-8 on every EV made Ipopt stop as infeasible.
inline constexpr double kMaxWedgeTan = 1e4;
/// tan(phi_max) of an inverter's wedge rows: sqrt(1 - pf_min^2) / pf_min, at most kMaxWedgeTan.
double wedge_tan(double pf_min) noexcept;

/// Floor of the cost scale (EUR/MWh). The case format allows every cost to be 0; the objective
/// scale (1 / the largest device cost) and the soft-limit penalty (slack_penalty x that cost)
/// were then infinite and zero, and Ipopt stopped "infeasible" on a feasible soft-limit
/// problem. Any realistic tariff is many orders above the floor, where it changes nothing.
inline constexpr double kMinCostScaleEurPerMwh = 1e-6;
/// Cap of the soft-limit penalty: finite even when slack_penalty x the largest cost overflows.
inline constexpr double kMaxPenaltyEurPerMwh = 1e300;
/// The cost the objective is scaled by and the penalty is relative to: the largest device or
/// loss cost, at least kMinCostScaleEurPerMwh.
double cost_scale_eur_per_mwh(const std::vector<HouseholdCosts>& costs, const CostParams& params);

/// Whether a device has variables in the model: an EV charging (p_sched > 1 mW), a PV
/// producing (p_fore > 1 mW). Without headroom the device is fixed at p = q = 0 and left out.
bool ev_in_model(const Household& h) noexcept;
bool pv_in_model(const Household& h) noexcept;

/// Whether `s` was built for households with the same devices in the model (a structure kept
/// from an earlier step is reusable only then; `coordinate` rebuilds otherwise).
bool socp_structure_fits(const SocpStructure& s, const std::vector<Household>& households);

/// (Loading / 100)^2 of branch b at x: the larger of its two terminals.
double socp_loading_fraction_sq(const SocpStructure& s, Index b, const double* x);

// ---- per-step data (distflow_model.cpp) ----

/// Limits the model enforces this solve, per internal node / branch. Start from the case's
/// limits (`effective_limits_from`); the re-check rounds tighten them.
struct EffectiveLimits {
  std::vector<double> vm_min_pu;            ///< per internal node
  std::vector<double> vm_max_pu;            ///< per internal node
  std::vector<double> loading_max_percent;  ///< per branch
};
EffectiveLimits effective_limits_from(const Network& net, const Limits& limits);

/// Everything that changes from step to step: bounds, costs, starting point.
using SocpStepData = QcqpStepData;

/// Fill bounds, objective and starting point for one step.
/// `slack_penalty` multiplies the largest device cost to give the soft-limit penalty
/// (EUR/h per unit of slack).
SocpStepData build_socp_step_data(const SocpStructure& s, const Network& net, const Case& c,
                                  const std::vector<HouseholdCosts>& costs,
                                  const EffectiveLimits& limits, double slack_penalty);

/// Same, with the loss weight of each branch given (EUR/MWh, per branch) instead of c_loss
/// everywhere: the re-check rounds raise it where the relaxation is not exact.
SocpStepData build_socp_step_data(const SocpStructure& s, const Network& net, const Case& c,
                                  const std::vector<HouseholdCosts>& costs,
                                  const EffectiveLimits& limits, double slack_penalty,
                                  const std::vector<double>& loss_cost_eur_per_mwh);

// ---- readouts of a solution x (distflow_solution.cpp) ----

/// Set-points (kW, kvar) of every household.
std::vector<HouseholdSetpoint> setpoints_from(const SocpStructure& s,
                                              const std::vector<Household>& households,
                                              const std::vector<double>& x);
/// The same from the household variables alone (every formulation's devices).
std::vector<HouseholdSetpoint> setpoints_from(const std::vector<HouseholdVariables>& vars,
                                              const std::vector<Household>& households,
                                              const std::vector<double>& x);

/// The objective (1) at x with the case's c_loss on every branch; the slack penalty with the
/// weights of `d`.
ObjectiveParts objective_parts(const SocpStructure& s, const SocpStepData& d, const Network& net,
                               const Case& c, const std::vector<HouseholdCosts>& costs,
                               const std::vector<double>& x);

/// a l v_from - P^2 - Q^2 of every branch (pu): zero where the relaxation is exact.
std::vector<double> relaxation_gaps(const SocpStructure& s, const Network& net,
                                    const std::vector<double>& x);

/// If some branch is inexact and the loss weights are still below `raised_cost`, raise them on
/// every branch to it; returns whether it did. `n_inexact`: the inexact branches (the
/// definition is in distflow_solution.cpp).
bool raise_loss_weights_if_inexact(const SocpStructure& s, const std::vector<double>& x,
                                   const std::vector<double>& gaps,
                                   const std::vector<double>& lambda, double tol_relative,
                                   double raised_cost, std::vector<double>& loss_cost,
                                   int& n_inexact);

/// The model's voltage per node (case order, sqrt(v)) and loading per branch position.
void socp_state(const SocpStructure& s, const Network& net, const std::vector<double>& x,
                VectorXd& vm_pu, VectorXd& loading_percent);

/// Soft limits whose slack exceeds `slack_tol` at x, with the model's value and the enforced
/// limit.
std::vector<UnmetLimit> unmet_limits(const SocpStructure& s, const Network& net,
                                     const EffectiveLimits& lim, const std::vector<double>& x,
                                     double slack_tol);

/// DistFlow as the round loop sees it (coordination_model.hpp). Starts from the case's limits
/// and c_loss on every branch; the rounds tighten the one or raise the other.
class DistFlowModel final : public CoordinationModel {
 public:
  /// `net`, `c`, `s` and `opt` must outlive the model; `s` must fit `c.households`.
  DistFlowModel(const Network& net, const Case& c, const SocpStructure& s,
                const CoordinationOptions& opt);

  const QcqpStructure& qcqp() const override { return s_; }
  QcqpStepData step_data() const override;
  std::vector<HouseholdSetpoint> setpoints(const std::vector<double>& x) const override;
  ObjectiveParts objective(const QcqpStepData& d, const std::vector<double>& x) const override;
  RelaxationGap relaxation_gap(const std::vector<double>& x) const override;
  std::vector<UnmetLimit> unmet(const std::vector<double>& x) const override;
  void state(const std::vector<double>& x, VectorXd& vm_pu,
             VectorXd& loading_percent) const override;
  /// Raises the loss weights (once) when some branch's relaxation is inexact: tightening a
  /// bound would then be met with more fictitious losses (coordination.hpp).
  bool raise_loss_weights(const std::vector<double>& x, const std::vector<double>& lambda,
                          int& n_inexact) override;
  void tighten(const std::vector<Violation>& violations) override;

 private:
  const Network& net_;
  const Case& c_;
  const SocpStructure& s_;
  const CoordinationOptions& opt_;
  std::vector<HouseholdCosts> costs_;
  EffectiveLimits lim_;
  std::vector<double> loss_cost_;  ///< EUR/MWh per branch
  double raised_loss_cost_;        ///< EUR/MWh once the relaxation is found inexact
};

}  // namespace dercoord
