#pragma once
/// Unbalanced (three-phase) power flow on the phase-frame model (phase_network.hpp).
///
/// Unknowns: the phase-to-neutral voltage of every phase of every non-slack node (3 (n - 1)
/// complex values, pu of vn_kv / sqrt(3)); constant-power phase-to-neutral injections.
///
/// Engines (the method of PowerFlowOptions, as in the balanced power flow):
/// - sweep (radial only): backward-forward sweep over the same breadth-first order as the
///   balanced sweep, each branch a 3x3 two-port. With the to end's equation solved exactly,
///   V_to = M V_from + N J_to and I_from = P V_from + Q J_to (J_to: what the far node draws;
///   M = -tt^-1 tf, N = -tt^-1, P = ff + ft M, Q = ft N), which for a plain line is the classic
///   V_to = V_from - Z J_to, I_from = J_to and also holds for a Dyn transformer, whose ft has no
///   zero sequence. The passes are templated on the block type (sweep_core.hpp).
/// - newton: the balanced Newton-Raphson machinery (NewtonSolver: polar Jacobian assembled on
///   a Ybus, KLU symbolic analysis once, pivot-reusing refactorisation) run on the 3 n x 3 n
///   phase-frame Ybus with the slack's three phases fixed; any topology.
/// - auto: sweep on radial networks with newton as the fallback of a step the sweep does not
///   converge, newton on meshed networks.
/// Results are per phase; non-convergence is a status (numbers NaN), never an exception.
#include <string>
#include <vector>

#include "dercoord/limits.hpp"
#include "dercoord/phase_network.hpp"

namespace dercoord {

/// One unbalanced operating point. Node arrays are nodes x 3 (NetworkData order, phases a, b,
/// c); branch arrays are branches x 3 (lines, then transformers; from = from_node / HV side).
/// Valid only when status == Converged (NaN otherwise).
struct PowerFlowResult3 {
  PowerFlowStatus status = PowerFlowStatus::Diverged;
  int iterations = 0;
  double max_mismatch_pu = 0.0;  ///< last voltage update (sweep) or power mismatch (newton), pu
  RowMatrixXd vm_pu;             ///< phase-to-neutral magnitude (pu of vn_kv / sqrt(3))
  RowMatrixXd va_deg;            ///< angle (deg), unwrapped: shifts included, b -120, c +120
  VectorXd vuf_percent;          ///< voltage unbalance factor |V2| / |V1| per node (%)
  RowMatrixXd i_from_a, i_to_a;  ///< conductor current at each end (A)
  RowMatrixXd loading_percent;   ///< max over ends of current / conductor rating (%)
  RowMatrixXd p_from_kw, q_from_kvar, p_to_kw, q_to_kvar;  ///< power into the branch per phase
  double losses_kw = 0.0, losses_kvar = 0.0;  ///< total over branches and phases
  double p_slack_kw = 0.0, q_slack_kvar = 0.0;  ///< what the source supplies (all phases)
  PowerFlowMethod method_used = PowerFlowMethod::Sweep;
  std::string method_reason;
  bool converged() const noexcept { return status == PowerFlowStatus::Converged; }
};

/// Solve one step. p_kw / q_kvar: nodes x 3 injections (NetworkData order, generation
/// positive); the slack's row is ignored. Throws InputError on wrong shapes or non-finite values,
/// TopologyError for method sweep on a meshed network.
PowerFlowResult3 solve_power_flow_3ph(const PhaseNetwork& net, const Eigen::Ref<const RowMatrixXd>& p_kw,
                                      const Eigen::Ref<const RowMatrixXd>& q_kvar,
                                      const PowerFlowOptions& opt = {});

/// Many steps: inputs steps x (nodes * 3), node-major (row t holds node 0's a, b, c, then node
/// 1's, ...: numpy's C order of a (steps, nodes, 3) array). Each step starts from the previous
/// step's voltages (a failed step is retried from the flat start, then, in auto, by newton).
struct PowerFlowBatchResult3 {
  std::vector<PowerFlowStatus> status;
  VectorXi iterations;
  RowMatrixXd vm_pu;            ///< steps x (nodes * 3)
  RowMatrixXd va_deg;           ///< steps x (nodes * 3)
  RowMatrixXd vuf_percent;      ///< steps x nodes
  RowMatrixXd loading_percent;  ///< steps x (branches * 3)
  VectorXd losses_kw;           ///< per step
  VectorXd p_slack_kw;          ///< per step
  int n_not_converged = 0;
  std::vector<PowerFlowMethod> method_used;
  std::string method_reason;
  int n_fallbacks = 0;  ///< auto: steps the sweep did not converge and newton re-solved
};

PowerFlowBatchResult3 solve_power_flow_3ph_batch(const PhaseNetwork& net,
                                                 const Eigen::Ref<const RowMatrixXd>& p_kw,
                                                 const Eigen::Ref<const RowMatrixXd>& q_kvar,
                                                 const PowerFlowOptions& opt = {});

/// Every violation of a converged result: v_min_pu / v_max_pu per phase of every non-slack
/// node, loading_max_percent per phase conductor, vuf_max_percent (when set) per non-slack node
/// (kind Unbalance, phase -1, value and limit in %).
std::vector<Violation> check_limits_3ph(const Network& net, const PowerFlowResult3& pf,
                                        const Limits& limits);

/// "a", "b", "c" or "" (unbalance).
std::string phase_name(int phase);

}  // namespace dercoord
