#pragma once
/// The Ipopt adapter of the coordination model: `SocpTnlp` only translates between Ipopt's
/// TNLP callbacks (hs071 shape, C-style indices, lower-triangle Hessian) and `socp_model`,
/// which owns the structure and all values. `solve_socp` creates one IpoptApplication per
/// call (no global state), sets the options, and turns every outcome, including exceptions
/// thrown inside Ipopt, into a `SolveStatus`. The KKT systems are solved by dercoord's own
/// sparse LDL' (`sparse_ldl.hpp`, thread-safe, no lock) or by MUMPS (one process-wide lock);
/// an LDL' solve that fails numerically is repeated once with MUMPS and
/// `SocpSolution::linear_solver` says so (an iteration or time limit is not retried).
#include <string>
#include <vector>

#include "IpTNLP.hpp"
#include "dercoord/socp_model.hpp"

namespace dercoord {

struct IpoptSettings {
  double tol = 1e-8;          ///< Ipopt `tol` (on the scaled problem)
  int max_iter = 500;         ///< Ipopt `max_iter`
  double max_cpu_time_s = 60.0;  ///< Ipopt `max_cpu_time`
  int print_level = 0;        ///< Ipopt `print_level` (0: silent)
  /// "ldl": dercoord's sparse LDL' (sparse_ldl.hpp; if that solve fails, solve_socp repeats it
  /// once with MUMPS); "mumps": MUMPS only (docs/coordination.md, "Linear solver").
  std::string linear_solver = "ldl";
  std::string mu_strategy = "adaptive";
};

/// What a solve returns. x / multipliers are in the model's layout; empty if Ipopt stopped
/// before finalize_solution.
struct SocpSolution {
  SolveStatus status = SolveStatus::NotRun;
  int ipopt_status = 0;          ///< Ipopt's ApplicationReturnStatus as an integer
  int iterations = 0;
  double objective_eur_per_h = 0.0;  ///< unscaled objective at x
  std::vector<double> x;
  std::vector<double> lambda;    ///< constraint multipliers
  std::string message;           ///< exception text if Ipopt threw, or the fallback to MUMPS
  std::string linear_solver;     ///< the linear solver of the solve that produced this result
};

/// `IpoptSettings::linear_solver` values.
inline constexpr const char* kLinearSolverLdl = "ldl";
inline constexpr const char* kLinearSolverMumps = "mumps";

/// Ipopt's TNLP interface over one model and one step's data; writes into `out`.
class SocpTnlp : public Ipopt::TNLP {
 public:
  SocpTnlp(const SocpStructure& structure, const SocpStepData& data, SocpSolution& out);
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

 private:
  const SocpStructure& s_;
  const SocpStepData& d_;
  SocpSolution& out_;
};

/// Map Ipopt's return code to dercoord's status.
SolveStatus solve_status_from_ipopt(int application_return_status) noexcept;

/// Solve one step's model with Ipopt. Never throws for numerical trouble: see `status`.
/// Any `linear_solver` other than "ldl" is passed to Ipopt as is and runs under the MUMPS lock.
SocpSolution solve_socp(const SocpStructure& structure, const SocpStepData& data,
                        const IpoptSettings& settings);

}  // namespace dercoord
