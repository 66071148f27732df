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
#include <limits>
#include <string>
#include <vector>

#include "dercoord/network.hpp"

namespace dercoord {

/// Which engine solves: the sweep (radial only), Newton-Raphson on the bus admittance matrix
/// (any topology; newton_power_flow.hpp), or auto = sweep on radial networks, Newton on meshed
/// ones and when the sweep does not converge.
enum class PowerFlowMethod : std::uint8_t { Auto = 0, Sweep = 1, Newton = 2 };
std::string to_string(PowerFlowMethod m);
/// "auto" | "sweep" | "newton"; throws InputError(path, ...) otherwise.
PowerFlowMethod parse_power_flow_method(const std::string& text, const std::string& path);

struct PowerFlowOptions {
  double tol_pu = 1e-10;  ///< convergence: max |V(k) - V(k-1)| (pu); Newton also stops when the
                          ///< largest power mismatch is below it (pu on the 1 MVA base)
  int max_iter = 100;     ///< iteration cap
  PowerFlowMethod method = PowerFlowMethod::Auto;  ///< used by the *_auto entry points
  bool verify = false;    ///< *_auto: also solve with the other engine, report the largest |dV|
  bool allow_meshed = false;  ///< the case's network may have loops (Topology::AllowMeshed)
};

/// The topology a case's network is built with, from its power-flow options.
inline Topology topology_of(const PowerFlowOptions& opt) {
  return opt.allow_meshed ? Topology::AllowMeshed : Topology::RadialOnly;
}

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
  PowerFlowMethod method_used = PowerFlowMethod::Sweep;  ///< the engine of these numbers
  std::string method_reason;     ///< why it ran, e.g. "auto: meshed network (2 loops)"
  double verify_max_dv_pu = std::numeric_limits<double>::quiet_NaN();  ///< options.verify:
                                 ///< max |V_sweep - V_newton| over nodes (pu); NaN if not run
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
  std::vector<PowerFlowMethod> method_used;  ///< per step (auto may fall back on some steps)
  std::string method_reason;            ///< why, for the whole batch (fallbacks counted)
  VectorXd verify_max_dv_pu;            ///< per step, options.verify (NaN where not run)
  int n_fallbacks = 0;                  ///< auto: steps the sweep failed and Newton solved
};

PowerFlowBatchResult solve_power_flow_batch(const Network& net,
                                            const Eigen::Ref<const RowMatrixXd>& p_inj_kw,
                                            const Eigen::Ref<const RowMatrixXd>& q_inj_kvar,
                                            const PowerFlowOptions& opt = {});

/// The entry points that honour `opt.method` and `opt.verify` (power_flow_dispatch.cpp): the
/// sweep on radial networks, Newton on meshed ones (auto), the sweep's failures retried with
/// Newton from a flat start (auto), both engines when verifying. Sweep on a meshed network
/// throws TopologyError naming a branch on a loop.
PowerFlowResult solve_power_flow_auto(const Network& net, const Eigen::Ref<const VectorXd>& p_inj_kw,
                                      const Eigen::Ref<const VectorXd>& q_inj_kvar,
                                      const PowerFlowOptions& opt = {});
PowerFlowBatchResult solve_power_flow_batch_auto(const Network& net,
                                                 const Eigen::Ref<const RowMatrixXd>& p_inj_kw,
                                                 const Eigen::Ref<const RowMatrixXd>& q_inj_kvar,
                                                 const PowerFlowOptions& opt = {});

}  // namespace dercoord
