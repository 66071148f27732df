#pragma once
/// The Ipopt adapter of the coordination model: `SocpTnlp` only translates between Ipopt's
/// TNLP callbacks (hs071 shape, C-style indices, lower-triangle Hessian) and the term store
/// (`qcqp_terms.hpp`), which owns the structure and all values. It sees no formulation: any
/// model stored as a `QcqpStructure` (DistFlow's `SocpStructure` is one) solves through it.
/// `solve_socp` creates one IpoptApplication per call (no global state), sets the options,
/// and turns every outcome, including exceptions thrown inside Ipopt, into a `SolveStatus`
/// (declared here: it is the adapter's answer, not a formulation's). The KKT systems are
/// solved by dercoord's own sparse LDL' (`sparse_ldl.hpp`, thread-safe, no lock) or by MUMPS
/// (one process-wide lock); an LDL' solve that fails numerically is repeated once with MUMPS
/// and `SocpSolution::linear_solver` says so (an iteration or time limit is not retried).
///
/// Warm start: a solve may start from the primal-dual point another solve of the same
/// structure ended at (the previous 15-minute step, or the previous re-check round). An
/// interior point started at a near-optimal point with a small barrier parameter needs a
/// fraction of a cold start's iterations (docs/coordination.md, "Warm start"). A point of
/// another layout is carried over element by element (point_in_layout); a warm solve that does
/// not converge fully (Ipopt's "acceptable" level included) is repeated from the cold start,
/// and the solution says so.
#include <cstdint>
#include <string>
#include <vector>

#include "IpIpoptApplication.hpp"
#include "IpTNLP.hpp"
#include "dercoord/qcqp_terms.hpp"

namespace dercoord {

/// How a solve ended (Ipopt's ApplicationReturnStatus, condensed). Append new values at the
/// end only: integer casts are stored in results.
enum class SolveStatus : std::uint8_t {
  NotRun = 0,             ///< no solve was needed or attempted
  Solved = 1,             ///< converged to tol
  SolvedAcceptable = 2,   ///< converged to Ipopt's acceptable tolerances
  MaxIterations = 3,      ///< iteration or time limit hit
  RestorationFailed = 4,  ///< Ipopt's feasibility restoration failed
  InfeasibleDetected = 5, ///< locally infeasible (should not happen: the limits are soft)
  NumericalError = 6,     ///< too few degrees of freedom, NaN/Inf in evaluation, search failure
  OtherFailure = 7,       ///< anything else Ipopt reports (invalid option, out of memory...)
};
std::string to_string(SolveStatus s);
/// Whether the set-points of a solve with this status may be used.
bool solve_usable(SolveStatus s) noexcept;

struct IpoptSettings {
  double tol = 1e-8;          ///< Ipopt `tol` (on the scaled problem)
  int max_iter = 500;         ///< Ipopt `max_iter`
  double max_cpu_time_s = 60.0;  ///< Ipopt `max_cpu_time`
  int print_level = 0;        ///< Ipopt `print_level` (0: silent)
  /// "ldl": dercoord's sparse LDL' (sparse_ldl.hpp; if that solve fails, solve_socp repeats it
  /// once with MUMPS); "mumps": MUMPS only (docs/coordination.md, "Linear solver").
  std::string linear_solver = "ldl";
  std::string mu_strategy = "adaptive";
  /// Ipopt's Mehrotra predictor-corrector (`mehrotra_algorithm`: the adaptive barrier with the
  /// probing oracle, no line search) instead of its filter line search. A cold start then
  /// begins at the model's start with each bound multiplier at the cost that presses its
  /// variable against the bound (`cost_start_point`). A solve it does not end "solved" is
  /// repeated with the line search and the solution says so (docs/coordination.md, "Barrier
  /// method").
  bool mehrotra = true;
  /// A Mehrotra solve that has not converged after this many iterations (or the caller's
  /// max_iter, if lower) hands the rest of the budget to the line search: cold solves take
  /// 9-40 iterations here, and a diverging one would otherwise spend all of max_iter.
  int mehrotra_max_iter = 200;
  /// Warm starts (ignored for cold ones): how far Ipopt moves the given point and multipliers
  /// inside their bounds (warm_start_bound_push, _slack_bound_push, _mult_bound_push). Tuned
  /// on consecutive steps of the closed loop (docs/coordination.md, "Warm start"): 3e-2 took a
  /// median 26 iterations against the cold start's 36; 1e-3 took 42, 1e-7 over 100 (a previous
  /// optimum at bounds that moved is a poor point for a small barrier parameter).
  double warm_bound_push = 3e-2;
};

/// Ipopt's primal-dual point at the end of a solve, in the model's layout (unscaled
/// multipliers: z_lo, z_hi >= 0 of the variable bounds, lambda of the rows).
struct PrimalDualPoint {
  std::uint64_t layout = 0;  ///< QcqpStructure::layout_hash of the solve it came from
  std::uint64_t grid = 0;    ///< QcqpStructure::grid_hash of that solve
  std::vector<double> x, z_lo, z_hi, lambda;
  /// QcqpStructure::var_keys / row_keys of that layout (what each entry stands for).
  std::vector<std::uint64_t> var_keys, row_keys;
  bool empty() const noexcept { return x.empty(); }
};

/// Why `point` cannot start a solve of `s` as it is (empty if it can): another layout, wrong
/// sizes, a non-finite or negative-multiplier entry (named with its index).
std::string warm_start_problem(const QcqpStructure& s, const PrimalDualPoint& point);

/// `point` in the layout of `s`: as it is if the layout is the same; otherwise element by
/// element (var_keys / row_keys), with the model's own start (`d.x_start`, unit bound
/// multipliers, zero row multipliers) for elements the point does not have (an EV that began
/// charging). Sets `problem` and returns an empty point if the point is malformed or belongs
/// to another grid.
PrimalDualPoint point_in_layout(const PrimalDualPoint& point, const QcqpStructure& s,
                                const QcqpStepData& d, std::string& problem);

/// The cold start of a Mehrotra solve: x at the model's start (`d.x_start`), every bound
/// multiplier at max(1, the cost pressing the variable against that bound) in the scaled
/// objective's units (a soft-limit slack's lower bound gets the penalty: there the dual
/// residual starts at 0 instead of at the penalty), every row multiplier 0.
PrimalDualPoint cost_start_point(const QcqpStepData& d);

/// What a solve returns. x / multipliers are in the model's layout; empty if Ipopt stopped
/// before finalize_solution.
struct SocpSolution {
  SolveStatus status = SolveStatus::NotRun;
  int ipopt_status = 0;          ///< Ipopt's ApplicationReturnStatus as an integer
  int iterations = 0;            ///< all Ipopt iterations, a failed attempt's included
  double objective_eur_per_h = 0.0;  ///< unscaled objective at point.x
  PrimalDualPoint point;         ///< where Ipopt stopped (x empty if it never finalised)
  std::string message;           ///< exception text if Ipopt threw, or a fallback's reason
  std::string linear_solver;     ///< the linear solver of the solve that produced this result
  bool warm_started = false;     ///< whether that solve started from the given point
};

/// `IpoptSettings::linear_solver` values.
inline constexpr const char* kLinearSolverLdl = "ldl";
inline constexpr const char* kLinearSolverMumps = "mumps";

/// Ipopt's TNLP interface over one model and one step's data; writes into `out`.
class SocpTnlp : public Ipopt::TNLP {
 public:
  /// `warm`: the starting point (x, multipliers) or nullptr for the model's own start (x
  /// only); it must fit the structure (warm_start_problem) and outlive the solve.
  /// `stop_at_restoration`: end the solve (Ipopt's User_Requested_Stop) when Ipopt enters its
  /// restoration phase. Mehrotra solves need it: Ipopt 3.11's restoration phase dereferences
  /// the predictor step that Mehrotra's mode never computes there (a segfault in
  /// PDSearchDirCalculator::ComputeSearchDirection, found by fuzz_step on a line of 1e-300 ohm).
  SocpTnlp(const QcqpStructure& structure, const QcqpStepData& data, SocpSolution& out,
           const PrimalDualPoint* warm = nullptr, bool stop_at_restoration = false);
  /// The same object on another solve of a model with the same sparsity (KeptSolver).
  void rebind(const QcqpStructure& structure, const QcqpStepData& data, SocpSolution& out,
              const PrimalDualPoint* warm, bool stop_at_restoration);
  SocpTnlp(const SocpTnlp&) = delete;
  SocpTnlp& operator=(const SocpTnlp&) = delete;
  SocpTnlp(SocpTnlp&&) = delete;
  SocpTnlp& operator=(SocpTnlp&&) = delete;
  ~SocpTnlp() override = default;

  bool get_nlp_info(Ipopt::Index& n, Ipopt::Index& m, Ipopt::Index& nnz_jac_g,
                    Ipopt::Index& nnz_h_lag, IndexStyleEnum& index_style) override;
  bool get_bounds_info(Ipopt::Index n, Ipopt::Number* x_l, Ipopt::Number* x_u, Ipopt::Index m,
                       Ipopt::Number* g_l, Ipopt::Number* g_u) override;
  bool get_starting_point(Ipopt::Index n, bool init_x, Ipopt::Number* x, bool init_z,
                          Ipopt::Number* z_L, Ipopt::Number* z_U, Ipopt::Index m,
                          bool init_lambda, Ipopt::Number* lambda) override;
  bool eval_f(Ipopt::Index n, const Ipopt::Number* x, bool new_x,
              Ipopt::Number& obj_value) override;
  bool eval_grad_f(Ipopt::Index n, const Ipopt::Number* x, bool new_x,
                   Ipopt::Number* grad_f) override;
  bool eval_g(Ipopt::Index n, const Ipopt::Number* x, bool new_x, Ipopt::Index m,
              Ipopt::Number* g) override;
  bool eval_jac_g(Ipopt::Index n, const Ipopt::Number* x, bool new_x, Ipopt::Index m,
                  Ipopt::Index nele_jac, Ipopt::Index* iRow, Ipopt::Index* jCol,
                  Ipopt::Number* values) override;
  bool eval_h(Ipopt::Index n, const Ipopt::Number* x, bool new_x, Ipopt::Number obj_factor,
              Ipopt::Index m, const Ipopt::Number* lambda, bool new_lambda,
              Ipopt::Index nele_hess, Ipopt::Index* iRow, Ipopt::Index* jCol,
              Ipopt::Number* values) override;
  void finalize_solution(Ipopt::SolverReturn status, Ipopt::Index n, const Ipopt::Number* x,
                         const Ipopt::Number* z_L, const Ipopt::Number* z_U, Ipopt::Index m,
                         const Ipopt::Number* g, const Ipopt::Number* lambda,
                         Ipopt::Number obj_value, const Ipopt::IpoptData* ip_data,
                         Ipopt::IpoptCalculatedQuantities* ip_cq) override;
  bool intermediate_callback(Ipopt::AlgorithmMode mode, Ipopt::Index iter,
                             Ipopt::Number obj_value, Ipopt::Number inf_pr,
                             Ipopt::Number inf_du, Ipopt::Number mu, Ipopt::Number d_norm,
                             Ipopt::Number regularization_size, Ipopt::Number alpha_du,
                             Ipopt::Number alpha_pr, Ipopt::Index ls_trials,
                             const Ipopt::IpoptData* ip_data,
                             Ipopt::IpoptCalculatedQuantities* ip_cq) override;

 private:
  const QcqpStructure* s_ = nullptr;
  const QcqpStepData* d_ = nullptr;
  SocpSolution* out_ = nullptr;
  const PrimalDualPoint* warm_ = nullptr;
  bool stop_at_restoration_ = false;
};

/// The Ipopt application of the last solve with dercoord's LDL', kept by a StepSession so that
/// the next solve of a model with the same sparsity (the next re-check round, and every step
/// until the device layout changes) starts from the linear solver's ordering and symbolic
/// analysis instead of computing them again: Ipopt's ReOptimizeTNLP with
/// `warm_start_same_structure`. The LDL' then starts from the order it had repaired in that
/// solve, so iterates may differ in rounding from a solve by a new application (over 14
/// January days of the default grid: 4,465 iterations against 4,451, 4 % less time).
/// A solve that does not end usable drops what was kept. Copies start empty: one application
/// is never shared by two owners.
class KeptSolver {
 public:
  KeptSolver() = default;
  KeptSolver(const KeptSolver&) {}
  KeptSolver& operator=(const KeptSolver&) {
    clear();
    return *this;
  }
  ~KeptSolver() = default;

  /// Whether the kept application can solve `s` with `settings` (same sparsity, same method).
  bool fits(const QcqpStructure& s, const IpoptSettings& settings) const;
  void keep(Ipopt::SmartPtr<Ipopt::IpoptApplication> app, Ipopt::SmartPtr<SocpTnlp> tnlp,
            const QcqpStructure& s, const IpoptSettings& settings);
  void clear();
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app() const { return app_; }
  Ipopt::SmartPtr<SocpTnlp> tnlp() const { return tnlp_; }
  /// Solves that reused the kept application.
  int reuses() const noexcept { return reuses_; }
  void count_reuse() noexcept { ++reuses_; }

 private:
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app_;
  Ipopt::SmartPtr<SocpTnlp> tnlp_;
  Index n_vars_ = -1, n_cons_ = -1;
  std::vector<Index> jac_row_, jac_col_, hess_row_, hess_col_;
  bool mehrotra_ = false;
  int print_level_ = 0;
  int reuses_ = 0;
};

/// Map Ipopt's return code to dercoord's status.
SolveStatus solve_status_from_ipopt(int application_return_status) noexcept;

/// Solve one step's model with Ipopt. Never throws for numerical trouble: see `status`.
/// Any `linear_solver` other than "ldl" is passed to Ipopt as is and runs under the MUMPS lock.
/// `warm` (may be null): start there if warm_start_problem finds nothing; a warm solve that
/// does not end Solved is repeated from the cold start (`message` says why).
/// `kept` (may be null): the application of an earlier LDL' solve, reused where it fits and
/// replaced by this solve's otherwise (KeptSolver).
SocpSolution solve_socp(const QcqpStructure& structure, const QcqpStepData& data,
                        const IpoptSettings& settings, const PrimalDualPoint* warm = nullptr,
                        KeptSolver* kept = nullptr);

}  // namespace dercoord
