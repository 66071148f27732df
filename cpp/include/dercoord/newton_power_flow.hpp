#pragma once
/// Newton-Raphson power flow on the bus admittance matrix, any topology (radial or meshed).
///
/// Model: Ybus from the same pi parameters the sweep uses (`BranchPu::z_pf_pu`, `y_from_pu`,
/// `y_to_pu`, and the ideal transformer `ratio` on the from side), so on a radial network both
/// engines solve the same equations. Polar formulation: unknowns are the angle and magnitude of
/// every non-slack node, interleaved per node (theta_1, |V|_1, theta_2, ...), so the real
/// Jacobian has the pattern of Ybus with 2x2 blocks. Constant-power injections.
///
/// Linear solves: KLU (SuiteSparse) through Eigen's KLUSupport. The Jacobian pattern does not
/// change with the operating point, so the symbolic analysis (ordering) is done once per
/// `NewtonSolver`, i.e. once per topology, and reused by every iteration and every time step of
/// a batch; each iteration then refactorises numerically with the previous pivot sequence
/// (`klu_refactor`) and falls back to a fresh pivoting factorisation when that loses accuracy.
///
/// Convergence: the largest power mismatch (pu on the 1 MVA base) or the last Newton update of
/// the voltages (pu, rad) is below `tol_pu`. `max_mismatch_pu` of the result is the largest
/// power mismatch at the final voltages. Non-convergence is a status, never an exception.
#include <memory>

#include <Eigen/SparseCore>

#include "dercoord/network.hpp"
#include "dercoord/power_flow.hpp"

namespace dercoord {

/// Complex sparse matrix with int indices, column-major (what KLU takes).
using SparseMatrixXc = Eigen::SparseMatrix<Complex, Eigen::ColMajor, int>;

/// The bus admittance matrix (pu) in internal node order (`Network::order()`).
SparseMatrixXc admittance_matrix(const Network& net);

/// The flat start (internal order): the slack voltage carried breadth-first through every
/// branch's ideal transformer (ratio and shift), V_to = V_from / ratio.
VectorXc flat_start_voltages(const Network& net);

/// What one Newton solve did.
struct NewtonOutcome {
  PowerFlowStatus status = PowerFlowStatus::Diverged;
  int iterations = 0;            ///< linear solves (0: the start already satisfied tol_pu)
  double max_mismatch_pu = 0.0;  ///< largest |dP|, |dQ| at the final voltages (pu)
};

/// A Newton-Raphson solver bound to one network: Ybus, Jacobian pattern and KLU's symbolic
/// analysis are built in the constructor and reused by every `solve`. Holds the last numeric
/// factorisation, so it is not thread-safe: use one per thread (the Network may be shared).
class NewtonSolver {
 public:
  explicit NewtonSolver(const Network& net);
  /// The same machinery on any bus admittance matrix whose first `n_fixed` nodes have a fixed
  /// voltage (the phase frame: the slack's three phases, phase_network.hpp); `flat_start_pu`
  /// holds one start voltage per node. The unknowns are the other nodes' polar voltages.
  NewtonSolver(SparseMatrixXc ybus, int n_fixed, VectorXc flat_start_pu);
  ~NewtonSolver();
  NewtonSolver(const NewtonSolver&) = delete;
  NewtonSolver& operator=(const NewtonSolver&) = delete;

  /// Flat start: flat_start_voltages(net), or the one given to the constructor.
  const VectorXc& flat_start_pu() const noexcept;
  /// Solve for injections `s_pu` (internal order, generation positive; the fixed nodes' entries
  /// are ignored) starting from `v_pu` (internal order), which is overwritten with the iterate.
  NewtonOutcome solve(const VectorXc& s_pu, VectorXc& v_pu, const PowerFlowOptions& opt);

  /// Diagnostics (tests, bench): KLU symbolic analyses, full and pivot-reusing factorisations.
  int n_symbolic() const noexcept;
  int n_factor() const noexcept;
  int n_refactor() const noexcept;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

/// One step by Newton (same inputs, checks and result as `solve_power_flow`).
PowerFlowResult solve_power_flow_newton(const Network& net,
                                        const Eigen::Ref<const VectorXd>& p_inj_kw,
                                        const Eigen::Ref<const VectorXd>& q_inj_kvar,
                                        const PowerFlowOptions& opt = {});

/// Many steps by Newton, each started from the previous step's voltages (a failed step is
/// retried from the flat start); one symbolic analysis for the whole batch.
PowerFlowBatchResult solve_power_flow_batch_newton(const Network& net,
                                                   const Eigen::Ref<const RowMatrixXd>& p_inj_kw,
                                                   const Eigen::Ref<const RowMatrixXd>& q_inj_kvar,
                                                   const PowerFlowOptions& opt = {});

}  // namespace dercoord
