#pragma once
/// The three-phase coordination model (docs/coordination.md, "Three-phase model
/// (LinDist3Flow)"): the linearised unbalanced branch flow with the 120-degree assumption, as a
/// convex QCQP in the term store of `qcqp_terms.hpp` (linear rows, the losses' PSD quadratic as
/// product terms in an epigraph row, the current rows as quadratic-over-linear terms), with the
/// balanced model's device variables and rows (`add_household_variables` / `_rows`).
///
/// Per unit: the phase frame of `phase_network.hpp` (a phase's power base is 1/3 MVA, so a
/// per-phase power in pu is 3 kW / 1000; impedance and current bases are the balanced ones).
/// Device variables stay in MW of the device (pu of 1 MVA) as in the balanced model; a
/// single-phase device enters its phase's rows with weight 3, an "abc" device every phase with
/// weight 1 (a third of its power per phase).
///
/// Variables (layout order): households; per branch b and phase p (index 3 b + p) P, Q;
/// per node i and phase (3 i + p) w = |V|^2 (the slack's fixed); per branch the loss epigraph
/// L_b (per-phase pu); per non-slack node and phase s_lo, s_hi; per branch and phase s_l.
/// Rows: balances P, Q per non-slack node and phase (lossless, shunts linear in w); the
/// voltage drop per branch and phase; the current rows at both ends per branch and phase;
/// the loss row per branch; the voltage band per non-slack node and phase; device rows.
///
/// With `limits.vuf_max_percent` (k = vuf / 100), per non-slack node the linearised VUF row
/// |V2| <= k V1 + s_vuf under the 120-degree assumption with |V_p| = (1 + w_p) / 2:
/// u_re = (w_a - w_b / 2 - w_c / 2) / 6, u_im = sqrt(3) (w_b - w_c) / 12 (Re, Im of V2),
/// d = k (3 + w_a + w_b + w_c) / 6 + s_vuf (linear rows defining the three variables) and the
/// convex row u_re^2 / d + u_im^2 / d - d <= 0. k sits in the structure's coefficients.
///
/// Not in this model: YNyn transformers (an InputError names the transformer) and the chain
/// reduction. `Lin3Model` is the formulation as the round loop of `coordinate_3ph` sees it
/// (re-checked in the unbalanced power flow).
#include <vector>

#include "dercoord/case.hpp"
#include "dercoord/distflow_model.hpp"
#include "dercoord/phase_network.hpp"
#include "dercoord/power_flow_3ph.hpp"

namespace dercoord {

/// One branch of the linear model in the LV frame (pu): series impedance, shunts at each end
/// (the from one behind the ratio), a = 1 / |ratio|^2, squared conductor rating.
struct Lin3Branch {
  Matrix3c z, y_from, y_to;
  double a = 1.0;
  double rating_sq_pu = 0.0;
};

/// The branches of `pnet` in the LV frame: Dyn transformers' series and shunts from their
/// sequence two-ports, every branch on the HV side of a Dyn with its zero sequence projected
/// out (Pi Z Pi, Pi = I - 1 1^T / 3). Throws InputError for a YNyn transformer.
std::vector<Lin3Branch> lin3_branches(const PhaseNetwork& pnet);

struct Lin3Structure : QcqpStructure {
  std::vector<HouseholdVariables> households;  ///< same order as the case's households
  std::vector<Lin3Branch> branches;            ///< per branch
  std::vector<Index> var_P, var_Q, var_s_l;    ///< 3 b + p
  std::vector<Index> var_w;                    ///< 3 i + p
  std::vector<Index> var_s_lo, var_s_hi;       ///< 3 i + p (-1 for the slack)
  std::vector<Index> var_loss;                 ///< per branch
  std::vector<Index> row_balance_p, row_balance_q, row_band;  ///< 3 i + p (-1 for the slack)
  std::vector<Index> row_drop, row_current_from, row_current_to;  ///< 3 b + p
  std::vector<Index> row_loss;                 ///< per branch
  /// VUF (only with limits.vuf_max_percent; per internal node, -1 for the slack or without)
  std::vector<Index> var_vuf_re, var_vuf_im, var_vuf_d, var_s_vuf;
  std::vector<Index> row_vuf_re, row_vuf_im, row_vuf_d, row_vuf;
  double vuf_max = 0.0;  ///< k = vuf_max_percent / 100, 0 without the limit
};

/// Build the structure (radial networks only). Throws InputError if a household's node is
/// unknown.
Lin3Structure build_lin3_structure(const PhaseNetwork& pnet, const Case& c);

/// Limits enforced this solve: per node and phase, per branch and phase (3 k + p).
struct Lin3Limits {
  std::vector<double> vm_min_pu, vm_max_pu, loading_max_percent;
};
Lin3Limits lin3_limits_from(const PhaseNetwork& pnet, const Limits& limits);

/// Bounds, objective (EUR/h; scaled by 1 / the largest cost) and a start for one step.
QcqpStepData build_lin3_step_data(const Lin3Structure& s, const PhaseNetwork& pnet, const Case& c,
                                  const std::vector<HouseholdCosts>& costs,
                                  const Lin3Limits& limits, double slack_penalty);

/// The model's voltages |V| = sqrt(w) (nodes x 3, NetworkData node order).
RowMatrixXd lin3_vm_pu(const Lin3Structure& s, const PhaseNetwork& pnet, const std::vector<double>& x);

/// The linear model's state with every household at `setpoints` (no optimisation: the
/// lossless flows summed up the tree, then the linear drops down it; the shunts' draw at the
/// voltages of the pass before). Per internal node and phase (3 i + p) w, per branch and
/// phase (3 b + p) the flow P + j Q into the series element (per-phase pu).
struct Lin3State {
  std::vector<double> w;
  std::vector<Complex> s;
};
Lin3State lin3_state_at(const Lin3Structure& s, const PhaseNetwork& pnet, const Case& c,
                        const std::vector<HouseholdSetpoint>& setpoints);

/// Whether `s` was built for households with the same devices in the model.
bool lin3_structure_fits(const Lin3Structure& s, const std::vector<Household>& households);

/// LinDist3Flow as the round loop sees it (coordination_model.hpp). Starts from the case's
/// limits on every phase; the rounds tighten the bound of the violated phase (voltage of node
/// j phase p, conductor p of branch b). The linear model has no relaxation gap, so the
/// loss-weight rule never applies. A VUF violation of the power flow is not chased (its row's
/// limit is part of the structure): it stays reported.
class Lin3Model final : public CoordinationModel {
 public:
  /// `pnet`, `c`, `s` and `opt` must outlive the model; `s` must fit `c.households`.
  Lin3Model(const PhaseNetwork& pnet, const Case& c, const Lin3Structure& s,
            const CoordinationOptions& opt);

  const QcqpStructure& qcqp() const override { return s_; }
  QcqpStepData step_data() const override;
  std::vector<HouseholdSetpoint> setpoints(const std::vector<double>& x) const override;
  ObjectiveParts objective(const QcqpStepData& d, const std::vector<double>& x) const override;
  RelaxationGap relaxation_gap(const std::vector<double>&) const override { return {}; }
  std::vector<UnmetLimit> unmet(const std::vector<double>& x) const override;
  /// Per node and phase (3 pos + p) and per branch position and phase.
  void state(const std::vector<double>& x, VectorXd& vm_pu,
             VectorXd& loading_percent) const override;
  bool raise_loss_weights(const std::vector<double>&, const std::vector<double>&,
                          int& n_inexact) override {
    n_inexact = 0;
    return false;
  }
  void tighten(const std::vector<Violation>& violations) override;
  /// The first-order correction of `linear_bias_correction` from the power flow at the
  /// households' schedules (ignored unless converged).
  void correct_bias(const PowerFlowResult3& at_schedules);

 private:
  const PhaseNetwork& pnet_;
  const Case& c_;
  const Lin3Structure& s_;
  const CoordinationOptions& opt_;
  std::vector<HouseholdCosts> costs_;
  Lin3Limits lim_;

  /// (Loading / 100)^2 of conductor p of branch b with flow s2 = |P + j Q|^2 and squared
  /// voltages w_from, w_to at its ends: the larger of its two ends.
  double loading_fraction_sq(Index b, double s2, double w_from, double w_to) const;
  double loading_fraction_sq(Index b, int p, const std::vector<double>& x) const;
  /// The model's VUF (%) at internal node i: |V2| / V1 of its linearised sequence voltages.
  double vuf_percent(Index i, const std::vector<double>& x) const;
};

}  // namespace dercoord
