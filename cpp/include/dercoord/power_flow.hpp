#pragma once
/// Backward-forward sweep power flow on a radial network (model.md section 2).
///
/// Steps, per iteration, on the breadth-first internal order of `Network`:
/// 1. backward: from the leaves to the slack, the current each node draws (constant-power
///    injections at the latest voltages) plus its children's branch currents gives the to-end
///    current of its parent branch; the pi shunts and the ideal transformer give the from-end one;
/// 2. forward: from the slack, V_to = V_from / ratio - z (I_to + y_to V_to).
/// 3. stop when the largest voltage change is below `tol_pu`.
/// The result does not depend on the numbering of the input (the internal order comes from the
/// topology alone). Non-convergence is a status, and its numbers are flagged as not valid.
#include <string>
#include <vector>

#include "dercoord/network.hpp"

namespace dercoord {

struct PowerFlowOptions {
  double tol_pu = 1e-10;  ///< convergence: max |V(k) - V(k-1)| (pu)
  int max_iter = 100;     ///< iteration cap
};

enum class PowerFlowStatus : std::uint8_t { Converged = 0, IterationLimit = 1, Diverged = 2 };
std::string to_string(PowerFlowStatus s);

/// One solved operating point. Node arrays follow NetworkData::nodes; branch arrays follow
/// lines first, then transformers (NetworkData order). Valid only when status == Converged.
struct PowerFlowResult {
  PowerFlowStatus status = PowerFlowStatus::Diverged;
  int iterations = 0;
  double max_mismatch_pu = 0.0;  ///< last voltage update (pu)
  VectorXd vm_pu;                ///< voltage magnitude per node (pu)
  VectorXd va_deg;               ///< voltage angle per node (deg, slack angle + shifts)
  VectorXd i_from_a;             ///< current at the from end (A); HV side for transformers
  VectorXd i_to_a;               ///< current at the to end (A); LV side for transformers
  VectorXd loading_percent;      ///< max over ends of current / rating (%)
  VectorXd p_from_kw;            ///< active power into the branch at the from end (kW)
  VectorXd q_from_kvar;          ///< reactive power into the branch at the from end (kvar)
  VectorXd p_to_kw;              ///< active power into the branch at the to end (kW)
  VectorXd q_to_kvar;            ///< reactive power into the branch at the to end (kvar)
  double losses_kw = 0.0;        ///< total active losses (kW), shunts included
  double losses_kvar = 0.0;      ///< total reactive losses (kvar)
  double p_slack_kw = 0.0;       ///< active power supplied by the slack (kW)
  double q_slack_kvar = 0.0;     ///< reactive power supplied by the slack (kvar)
  bool converged() const noexcept { return status == PowerFlowStatus::Converged; }
};

/// Solve one step. p_inj_kw / q_inj_kvar: net injection per node (NetworkData order, generation
/// positive, kW / kvar); the slack's own entry is ignored. Throws InputError on wrong sizes or
/// non-finite values.
PowerFlowResult solve_power_flow(const Network& net, const Eigen::Ref<const VectorXd>& p_inj_kw,
                                 const Eigen::Ref<const VectorXd>& q_inj_kvar,
                                 const PowerFlowOptions& opt = {});

/// Many steps of one network in one call; each step starts from the previous step's voltages.
/// Inputs are steps x nodes; outputs steps x nodes (vm, va) and steps x branches (the rest).
struct PowerFlowBatchResult {
  std::vector<PowerFlowStatus> status;  ///< per step
  VectorXi iterations;                  ///< per step
  RowMatrixXd vm_pu;                    ///< steps x nodes
  RowMatrixXd va_deg;                   ///< steps x nodes
  RowMatrixXd loading_percent;          ///< steps x branches
  RowMatrixXd i_from_a;                 ///< steps x branches
  RowMatrixXd i_to_a;                   ///< steps x branches
  RowMatrixXd p_from_kw;                ///< steps x branches
  RowMatrixXd q_from_kvar;              ///< steps x branches
  VectorXd losses_kw;                   ///< per step
  VectorXd p_slack_kw;                  ///< per step
  int n_not_converged = 0;
};

PowerFlowBatchResult solve_power_flow_batch(const Network& net,
                                            const Eigen::Ref<const RowMatrixXd>& p_inj_kw,
                                            const Eigen::Ref<const RowMatrixXd>& q_inj_kvar,
                                            const PowerFlowOptions& opt = {});

}  // namespace dercoord
