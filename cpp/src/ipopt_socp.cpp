#include "dercoord/ipopt_socp.hpp"

#include <algorithm>
#include <cmath>
#include <exception>
#include <mutex>
#include <string>
#include <unordered_map>
#include <utility>

#include "IpIpoptApplication.hpp"
#include "IpSolveStatistics.hpp"
#include "dercoord/sparse_ldl.hpp"

namespace dercoord {

using Ipopt::Index;
using Ipopt::Number;

std::string to_string(SolveStatus s) {
  switch (s) {
    case SolveStatus::NotRun: return "not_run";
    case SolveStatus::Solved: return "solved";
    case SolveStatus::SolvedAcceptable: return "solved_acceptable";
    case SolveStatus::MaxIterations: return "max_iterations";
    case SolveStatus::RestorationFailed: return "restoration_failed";
    case SolveStatus::InfeasibleDetected: return "infeasible_detected";
    case SolveStatus::NumericalError: return "numerical_error";
    case SolveStatus::OtherFailure: return "other_failure";
  }
  return "unknown";
}

bool solve_usable(SolveStatus s) noexcept {
  return s == SolveStatus::Solved || s == SolveStatus::SolvedAcceptable;
}

bool KeptSolver::fits(const QcqpStructure& s, const IpoptSettings& settings) const {
  // Options that Ipopt reads only when an application is initialised, or that the method sets
  // beside itself (mehrotra_algorithm sets the barrier strategy), must match; the others are
  // set again before every solve. The patterns are compared, not the layout hash: a collision
  // would hand Ipopt another matrix's structure. (Only LDL' solves get here: run_ipopt.)
  return Ipopt::IsValid(app_) && settings.mehrotra == mehrotra_ &&
         settings.print_level == print_level_ &&
         s.n_vars == n_vars_ && s.n_cons == n_cons_ && s.jac_row == jac_row_ &&
         s.jac_col == jac_col_ && s.hess_row == hess_row_ && s.hess_col == hess_col_;
}

void KeptSolver::keep(Ipopt::SmartPtr<Ipopt::IpoptApplication> app,
                      Ipopt::SmartPtr<SocpTnlp> tnlp, const QcqpStructure& s,
                      const IpoptSettings& settings) {
  app_ = std::move(app);
  tnlp_ = std::move(tnlp);
  n_vars_ = s.n_vars;
  n_cons_ = s.n_cons;
  jac_row_ = s.jac_row;
  jac_col_ = s.jac_col;
  hess_row_ = s.hess_row;
  hess_col_ = s.hess_col;
  mehrotra_ = settings.mehrotra;
  print_level_ = settings.print_level;
}

void KeptSolver::clear() {
  app_ = nullptr;
  tnlp_ = nullptr;
  n_vars_ = n_cons_ = -1;
}

SocpTnlp::SocpTnlp(const QcqpStructure& structure, const QcqpStepData& data, SocpSolution& out,
                   const PrimalDualPoint* warm, bool stop_at_restoration) {
  rebind(structure, data, out, warm, stop_at_restoration);
}

void SocpTnlp::rebind(const QcqpStructure& structure, const QcqpStepData& data, SocpSolution& out,
                      const PrimalDualPoint* warm, bool stop_at_restoration) {
  s_ = &structure;
  d_ = &data;
  out_ = &out;
  warm_ = warm;
  stop_at_restoration_ = stop_at_restoration;
}

bool SocpTnlp::intermediate_callback(Ipopt::AlgorithmMode mode, Index, Number, Number, Number,
                                     Number, Number, Number, Number, Number, Index,
                                     const Ipopt::IpoptData*, Ipopt::IpoptCalculatedQuantities*) {
  if (stop_at_restoration_ && mode == Ipopt::RestorationPhaseMode) {
    out_->message = "stopped where Ipopt would enter its restoration phase";
    return false;
  }
  return true;
}

bool SocpTnlp::get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag,
                            IndexStyleEnum& index_style) {
  n = s_->n_vars;
  m = s_->n_cons;
  nnz_jac_g = s_->nnz_jacobian();
  nnz_h_lag = s_->nnz_hessian();
  index_style = C_STYLE;
  return true;
}

bool SocpTnlp::get_bounds_info(Index n, Number* x_l, Number* x_u, Index m, Number* g_l,
                               Number* g_u) {
  std::copy(d_->x_lo.begin(), d_->x_lo.begin() + n, x_l);
  std::copy(d_->x_hi.begin(), d_->x_hi.begin() + n, x_u);
  std::copy(d_->g_lo.begin(), d_->g_lo.begin() + m, g_l);
  std::copy(d_->g_hi.begin(), d_->g_hi.begin() + m, g_u);
  return true;
}

bool SocpTnlp::get_starting_point(Index n, bool init_x, Number* x, bool init_z, Number* z_L,
                                  Number* z_U, Index m, bool init_lambda, Number* lambda) {
  if (warm_ == nullptr) {
    // Cold start: Ipopt asks for x only.
    if (init_z || init_lambda || !init_x) return false;
    std::copy(d_->x_start.begin(), d_->x_start.begin() + n, x);
    return true;
  }
  if (init_x) std::copy(warm_->x.begin(), warm_->x.begin() + n, x);
  if (init_z) {
    std::copy(warm_->z_lo.begin(), warm_->z_lo.begin() + n, z_L);
    std::copy(warm_->z_hi.begin(), warm_->z_hi.begin() + n, z_U);
  }
  if (init_lambda) std::copy(warm_->lambda.begin(), warm_->lambda.begin() + m, lambda);
  return true;
}

bool SocpTnlp::eval_f(Index, const Number* x, bool, Number& obj_value) {
  obj_value = socp_objective(*d_, x);
  return true;
}

bool SocpTnlp::eval_grad_f(Index, const Number*, bool, Number* grad_f) {
  socp_objective_gradient(*s_, *d_, grad_f);
  return true;
}

bool SocpTnlp::eval_g(Index, const Number* x, bool, Index, Number* g) {
  socp_constraints(*s_, x, g);
  return true;
}

bool SocpTnlp::eval_jac_g(Index, const Number* x, bool, Index, Index nele_jac, Index* iRow,
                          Index* jCol, Number* values) {
  if (values == nullptr) {
    std::copy(s_->jac_row.begin(), s_->jac_row.begin() + nele_jac, iRow);
    std::copy(s_->jac_col.begin(), s_->jac_col.begin() + nele_jac, jCol);
  } else {
    socp_jacobian_values(*s_, x, values);
  }
  return true;
}

bool SocpTnlp::eval_h(Index, const Number* x, bool, Number, Index, const Number* lambda, bool,
                      Index nele_hess, Index* iRow, Index* jCol, Number* values) {
  if (values == nullptr) {
    std::copy(s_->hess_row.begin(), s_->hess_row.begin() + nele_hess, iRow);
    std::copy(s_->hess_col.begin(), s_->hess_col.begin() + nele_hess, jCol);
  } else {
    // The objective is linear: obj_factor has nothing to multiply.
    socp_hessian_values(*s_, x, lambda, values);
  }
  return true;
}

void SocpTnlp::finalize_solution(Ipopt::SolverReturn, Index n, const Number* x, const Number* z_L,
                                 const Number* z_U, Index m, const Number*, const Number* lambda,
                                 Number, const Ipopt::IpoptData*,
                                 Ipopt::IpoptCalculatedQuantities*) {
  PrimalDualPoint& p = out_->point;
  p.layout = s_->layout_hash;
  p.grid = s_->grid_hash;
  p.var_keys = s_->var_keys;
  p.row_keys = s_->row_keys;
  p.x.assign(x, x + n);
  p.z_lo.assign(z_L, z_L + n);
  p.z_hi.assign(z_U, z_U + n);
  p.lambda.assign(lambda, lambda + m);
  // Evaluated here rather than taken from Ipopt, whose value leaves out the terms of fixed
  // variables (they become parameters) and may be the scaled one.
  out_->objective_eur_per_h = socp_objective(*d_, x);
}

SolveStatus solve_status_from_ipopt(int application_return_status) noexcept {
  switch (static_cast<Ipopt::ApplicationReturnStatus>(application_return_status)) {
    case Ipopt::Solve_Succeeded: return SolveStatus::Solved;
    case Ipopt::Solved_To_Acceptable_Level: return SolveStatus::SolvedAcceptable;
    case Ipopt::Maximum_Iterations_Exceeded:
    case Ipopt::Maximum_CpuTime_Exceeded: return SolveStatus::MaxIterations;
    case Ipopt::Restoration_Failed: return SolveStatus::RestorationFailed;
    case Ipopt::Infeasible_Problem_Detected: return SolveStatus::InfeasibleDetected;
    case Ipopt::Search_Direction_Becomes_Too_Small:
    case Ipopt::Diverging_Iterates:
    case Ipopt::Error_In_Step_Computation:
    case Ipopt::Not_Enough_Degrees_Of_Freedom:
    case Ipopt::Invalid_Number_Detected: return SolveStatus::NumericalError;
    default: return SolveStatus::OtherFailure;
  }
}

namespace {

/// How far a cold Mehrotra start is moved inside its bounds (Ipopt's warm_start_*bound_push;
/// its cold default bound_push is 1e-2). Iterations over the ten curated SimBench / IEEE cases
/// at 1e-3 / 1e-2 / 3e-2 / 0.1 / 0.3 / 1: 216 / 207 / 211 / 227 / 213 / 207 (convex form;
/// docs/coordination.md, "Barrier method").
constexpr double kCostStartBoundPush = 1e-2;

void set_options(Ipopt::IpoptApplication& app, const IpoptSettings& settings,
                 const std::string& linear_solver, double obj_scale, bool warm) {
  Ipopt::OptionsList& o = *app.Options();
  o.SetNumericValue("tol", settings.tol);
  o.SetIntegerValue("max_iter", settings.max_iter);
  o.SetNumericValue("max_cpu_time", settings.max_cpu_time_s);
  o.SetIntegerValue("print_level", settings.print_level);
  o.SetStringValue("sb", "yes");  // no banner
  if (linear_solver == kLinearSolverLdl) {
    // Ipopt reaches dercoord's LDL' through its MA27 entry points (sparse_ldl.hpp).
    o.SetStringValue("linear_solver", "ma27");
    // Late on the barrier path entries of L legitimately pass 1e8 (Ipopt's default bound,
    // 1 / ma27_pivtol): with it rural3 winter took 113 iterations under a 1e8 regularisation
    // (line search); at 1e-12 the iterates match MUMPS's (37 iterations, same objective).
    // With Mehrotra, 1e-8 takes the same 29 iterations on rural3 winter but 50 instead of
    // 32 ms: the pivots it rejects cost reorders (docs/coordination.md, "Barrier method").
    o.SetNumericValue("ma27_pivtol", 1e-12);
  } else {
    o.SetStringValue("linear_solver", linear_solver);
  }
  if (linear_solver == kLinearSolverMumps) {
    // AMD instead of MUMPS' automatic choice: same iterates on the test cases, ~9 % less
    // solve time on rural3 winter.
    o.SetIntegerValue("mumps_pivot_order", 0);
  }
  if (settings.mehrotra) {
    // It sets the barrier strategy itself (adaptive, probing oracle, affine corrector, no
    // line search); Ipopt asks that none of those be set beside it.
    o.SetStringValue("mehrotra_algorithm", "yes");
  } else {
    o.SetStringValue("mu_strategy", settings.mu_strategy);
  }
  if (warm) {
    // The adaptive barrier update picks mu from the point's complementarity: no mu_init.
    o.SetStringValue("warm_start_init_point", "yes");
    o.SetNumericValue("warm_start_bound_push", settings.warm_bound_push);
    o.SetNumericValue("warm_start_slack_bound_push", settings.warm_bound_push);
    o.SetNumericValue("warm_start_mult_bound_push", settings.warm_bound_push);
  } else {
    o.SetStringValue("warm_start_init_point", "no");
  }
  // The model scales its rows itself (distflow_model.hpp); the objective is scaled by the largest
  // device cost here instead of by Ipopt's gradient rule, which would shrink the device costs
  // by the soft-limit penalty and blunt tol.
  o.SetStringValue("nlp_scaling_method", "none");
  o.SetNumericValue("obj_scaling_factor", obj_scale);
  // Ipopt's default relaxes every bound by 1e-8: soft-limit slacks then go negative and, at the
  // penalty's price, lower the objective by ~1e-6 relative below the model's optimum.
  o.SetNumericValue("bound_relax_factor", 0.0);
  // The soft-limit multipliers (~ the penalty) would otherwise scale `tol` up by their mean
  // (Ipopt's s_d, threshold s_max = 100), stopping ~1e-4 relative short of the optimum.
  o.SetNumericValue("s_max", 1e4);
  // Every bound pair leaves ~mu in the objective; Ipopt's floor 1e-11 times ~1000 pairs would
  // cap the objective's accuracy at ~1e-6 relative.
  o.SetNumericValue("mu_min", 1e-12);
  // Iterative refinement only where a solve's residual asks for it (residual_ratio_max) instead
  // of at least once per right-hand side: the same iterates on every test grid, cold and warm,
  // and 3.5-5 % fewer instructions per solve (callgrind).
  o.SetIntegerValue("min_refinement_steps", 0);
  // A solve is refined until its residual is 1e-9 of the right-hand side (Ipopt's default
  // 1e-10). The refinement steps from 1e-9 down to 1e-10, and on the IEEE feeder the pivot
  // threshold increases they triggered late on the barrier path, changed no iteration count
  // on the curated cases and the 15 coordinated SimBench snapshots (objectives equal to 10
  // digits; a few closed-loop steps take one iteration fewer or more) and cost 3-4 % of the
  // instructions on the SimBench grids, 15 % on the IEEE feeder.
  o.SetNumericValue("residual_ratio_max", 1e-9);
}

/// The one lock around MUMPS (see solve_socp).
std::mutex& mumps_mutex() {
  static std::mutex m;
  return m;
}

/// One Ipopt solve with the given linear solver. The application (and with it the linear
/// solver's state) lives only inside this function.
SocpSolution run_ipopt(const QcqpStructure& structure, const QcqpStepData& data,
                       const IpoptSettings& settings, const std::string& linear_solver,
                       const PrimalDualPoint* warm, KeptSolver* kept = nullptr) {
  SocpSolution out;
  out.linear_solver = linear_solver;
  out.warm_started = warm != nullptr;
  // A cold Mehrotra solve starts at the cost start point, through Ipopt's warm-start entry.
  PrimalDualPoint cost_start;
  IpoptSettings used = settings;
  if (warm == nullptr && settings.mehrotra) {
    cost_start = cost_start_point(data);
    warm = &cost_start;
    used.warm_bound_push = kCostStartBoundPush;
  }
  // Only dercoord's LDL' is kept: a kept MUMPS instance would hold the MUMPS lock between solves.
  if (linear_solver != kLinearSolverLdl) kept = nullptr;
  const bool reuse = kept != nullptr && kept->fits(structure, used);
  try {
    Ipopt::SmartPtr<Ipopt::IpoptApplication> app = reuse ? kept->app() : IpoptApplicationFactory();
    set_options(*app, used, linear_solver, data.objective_scale, warm != nullptr);
    if (!reuse) {
      // An empty file name: no options file is read. Initialize() would read ./ipopt.opt and
      // let whatever lies in the current directory change the solve.
      const Ipopt::ApplicationReturnStatus init = app->Initialize(std::string());
      if (init != Ipopt::Solve_Succeeded) {
        out.ipopt_status = static_cast<int>(init);
        out.status = SolveStatus::OtherFailure;
        out.message = "Ipopt initialisation failed";
        return out;
      }
    }
    Ipopt::ApplicationReturnStatus rc;
    if (reuse) {
      app->Options()->SetStringValue("warm_start_same_structure", "yes");
      Ipopt::SmartPtr<SocpTnlp> tnlp = kept->tnlp();
      tnlp->rebind(structure, data, out, warm, settings.mehrotra);
      kept->count_reuse();
      rc = app->ReOptimizeTNLP(Ipopt::GetRawPtr(tnlp));
    } else {
      Ipopt::SmartPtr<SocpTnlp> tnlp = new SocpTnlp(structure, data, out, warm, settings.mehrotra);
      rc = app->OptimizeTNLP(Ipopt::GetRawPtr(tnlp));
      if (kept != nullptr) kept->keep(app, tnlp, structure, used);
    }
    out.ipopt_status = static_cast<int>(rc);
    out.status = solve_status_from_ipopt(out.ipopt_status);
    if (Ipopt::IsValid(app->Statistics())) out.iterations = app->Statistics()->IterationCount();
  } catch (const std::exception& e) {
    out.status = SolveStatus::OtherFailure;
    out.message = e.what();
  } catch (...) {  // Ipopt's own exceptions do not derive from std::exception
    out.status = SolveStatus::OtherFailure;
    out.message = "exception inside Ipopt";
  }
  // A "success" without a solution (cannot happen with a conforming Ipopt) is not usable.
  if (out.point.empty() && solve_usable(out.status)) out.status = SolveStatus::OtherFailure;
  // The application of a failed solve may hold a perturbed or raised pivot state: not kept.
  if (kept != nullptr && !solve_usable(out.status)) kept->clear();
  return out;
}

/// A solve under the MUMPS lock. Debian's sequential MUMPS keeps Fortran module state: two
/// instances alive at once corrupt each other (seen as "PB allocation in DMUMPS_LOAD_INIT",
/// "Instance Error 1 in DMUMPS_F77", heap aborts). The instance lives until the application is
/// destroyed, which run_ipopt does before returning, so the lock covers its whole lifetime.
SocpSolution run_ipopt_locked(const QcqpStructure& structure, const QcqpStepData& data,
                              const IpoptSettings& settings, const std::string& linear_solver,
                              const PrimalDualPoint* warm) {
  const std::lock_guard<std::mutex> lock(mumps_mutex());
  return run_ipopt(structure, data, settings, linear_solver, warm);
}

std::string joined(const std::string& first, const std::string& second) {
  return second.empty() ? first : first + "; " + second;
}

/// "<what> ended <status> after N iterations (message)".
std::string failure_summary(const std::string& what, const SocpSolution& s) {
  std::string out = what + " ended " + to_string(s.status) + " after " +
                    std::to_string(s.iterations) + " iterations";
  if (!s.message.empty()) out += " (" + s.message + ")";
  return out;
}

bool ldl_failure_worth_a_retry(SolveStatus s) noexcept {
  return s == SolveStatus::NumericalError || s == SolveStatus::RestorationFailed ||
         s == SolveStatus::OtherFailure;
}

/// One solve with the settings' linear solver, nothing repeated.
SocpSolution run_with_linear_solver(const QcqpStructure& structure, const QcqpStepData& data,
                                    const IpoptSettings& settings, const PrimalDualPoint* warm,
                                    KeptSolver* kept) {
  if (settings.linear_solver != kLinearSolverLdl) {
    return run_ipopt_locked(structure, data, settings, settings.linear_solver, warm);
  }
  // dercoord's LDL' keeps no state outside the application: no lock.
  register_sparse_ldl_with_ipopt();
  return run_ipopt(structure, data, settings, kLinearSolverLdl, warm, kept);
}

/// One solve with the chosen linear solver; LDL' failures repeated with MUMPS.
SocpSolution solve_with_linear_fallback(const QcqpStructure& structure, const QcqpStepData& data,
                                        const IpoptSettings& settings,
                                        const PrimalDualPoint* warm, KeptSolver* kept) {
  SocpSolution ldl = run_with_linear_solver(structure, data, settings, warm, kept);
  if (settings.linear_solver != kLinearSolverLdl) return ldl;  // MUMPS: nothing to fall back to
  // Only a numerical failure is the linear solver's; an iteration / time budget or a
  // detected infeasibility would end the same way with MUMPS, at twice the cost.
  if (!ldl_failure_worth_a_retry(ldl.status)) return ldl;
  // Not silent: the result names MUMPS and says why it ran.
  SocpSolution out = run_ipopt_locked(structure, data, settings, kLinearSolverMumps, warm);
  out.message = joined(failure_summary("sparse LDL' solve", ldl) + "; solved again with MUMPS",
                       out.message);
  out.iterations += ldl.iterations;  // every iteration spent, as the timings count them
  return out;
}

/// One Mehrotra attempt with the chosen linear solver (no MUMPS retry: the line search below
/// is the fallback), capped at mehrotra_max_iter.
SocpSolution run_mehrotra(const QcqpStructure& structure, const QcqpStepData& data,
                          const IpoptSettings& settings, const PrimalDualPoint* warm,
                          KeptSolver* kept) {
  IpoptSettings capped = settings;
  capped.max_iter = std::min(settings.max_iter, settings.mehrotra_max_iter);
  return run_with_linear_solver(structure, data, capped, warm, kept);
}

/// A solve as the settings ask for it: Mehrotra first, if set, and Ipopt's filter line search
/// (with its linear-solver fallback) for whatever Mehrotra does not solve to tol. "Acceptable"
/// is not enough here: where Mehrotra ends there with the LDL' (random 6-node feeders of the
/// property tests, a stall under Ipopt's regularisation late on the path), the line search
/// solves the same problem to tol.
SocpSolution solve_with_fallback(const QcqpStructure& structure, const QcqpStepData& data,
                                 const IpoptSettings& settings, const PrimalDualPoint* warm,
                                 KeptSolver* kept) {
  if (!settings.mehrotra) return solve_with_linear_fallback(structure, data, settings, warm, kept);
  SocpSolution m = run_mehrotra(structure, data, settings, warm, kept);
  // The caller's own iteration or time budget spent is an answer, not a failure to retry.
  const bool budget_spent =
      m.status == SolveStatus::MaxIterations &&
      (settings.max_iter <= settings.mehrotra_max_iter ||
       m.ipopt_status == Ipopt::Maximum_CpuTime_Exceeded);
  if (m.status == SolveStatus::Solved || budget_spent) return m;
  IpoptSettings line_search = settings;
  line_search.mehrotra = false;
  SocpSolution out = solve_with_linear_fallback(structure, data, line_search, warm, kept);
  out.message = joined(failure_summary("Mehrotra solve", m) + "; solved again with the line search",
                       out.message);
  out.iterations += m.iterations;
  return out;
}

}  // namespace

namespace {

/// The first entry of `v` that is not finite (or, for multipliers, negative); -1 if none.
long long first_bad_entry(const std::vector<double>& v, bool multiplier) {
  for (std::size_t k = 0; k < v.size(); ++k) {
    if (!std::isfinite(v[k]) || (multiplier && v[k] < 0.0)) return static_cast<long long>(k);
  }
  return -1;
}

/// Sizes agree with the point's own keys and every entry is usable; else why not.
std::string point_malformed(const PrimalDualPoint& p) {
  const std::size_t n = p.var_keys.size(), m = p.row_keys.size();
  if (p.x.size() != n || p.z_lo.size() != n || p.z_hi.size() != n || p.lambda.size() != m) {
    return "its arrays do not match its keys (" + std::to_string(n) + " variables, " +
           std::to_string(m) + " rows)";
  }
  const std::pair<const char*, const std::vector<double>*> parts[] = {
      {"x", &p.x}, {"z_lo", &p.z_lo}, {"z_hi", &p.z_hi}, {"lambda", &p.lambda}};
  for (const auto& [name, v] : parts) {
    const bool multiplier = v == &p.z_lo || v == &p.z_hi;
    const long long k = first_bad_entry(*v, multiplier);
    if (k >= 0) {
      return std::string(name) + "[" + std::to_string(k) + "] is " +
             (multiplier ? "not a finite non-negative number" : "not finite");
    }
  }
  return {};
}

std::unordered_map<std::uint64_t, std::size_t> positions_of(const std::vector<std::uint64_t>& keys) {
  std::unordered_map<std::uint64_t, std::size_t> out;
  out.reserve(keys.size());
  for (std::size_t k = 0; k < keys.size(); ++k) out.emplace(keys[k], k);
  return out;
}

bool same_layout(const QcqpStructure& s, const PrimalDualPoint& p) {
  return p.layout == s.layout_hash && p.grid == s.grid_hash && p.var_keys == s.var_keys &&
         p.row_keys == s.row_keys;
}

}  // namespace

std::string warm_start_problem(const QcqpStructure& s, const PrimalDualPoint& p) {
  if (!same_layout(s, p)) return "it belongs to another model layout";
  return point_malformed(p);
}

PrimalDualPoint point_in_layout(const PrimalDualPoint& p, const QcqpStructure& s,
                                const QcqpStepData& d, std::string& problem) {
  problem = point_malformed(p);
  if (!problem.empty()) return {};
  if (p.grid != s.grid_hash) {
    problem = "it belongs to another grid";
    return {};
  }
  if (same_layout(s, p)) return p;  // checked above: not malformed
  const auto old_var = positions_of(p.var_keys), old_row = positions_of(p.row_keys);
  const auto n = static_cast<std::size_t>(s.n_vars), m = static_cast<std::size_t>(s.n_cons);
  PrimalDualPoint out;
  out.layout = s.layout_hash;
  out.grid = s.grid_hash;
  out.var_keys = s.var_keys;
  out.row_keys = s.row_keys;
  out.x.resize(n);
  out.z_lo.resize(n);
  out.z_hi.resize(n);
  out.lambda.assign(m, 0.0);
  for (std::size_t k = 0; k < n; ++k) {
    const auto it = old_var.find(s.var_keys[k]);
    if (it != old_var.end()) {
      out.x[k] = p.x[it->second];
      out.z_lo[k] = p.z_lo[it->second];
      out.z_hi[k] = p.z_hi[it->second];
    } else {  // Ipopt's own cold start for this variable
      out.x[k] = d.x_start[k];
      out.z_lo[k] = d.x_lo[k] > -kSocpInfinity ? 1.0 : 0.0;
      out.z_hi[k] = d.x_hi[k] < kSocpInfinity ? 1.0 : 0.0;
    }
  }
  for (std::size_t r = 0; r < m; ++r) {
    const auto it = old_row.find(s.row_keys[r]);
    if (it != old_row.end()) out.lambda[r] = p.lambda[it->second];
  }
  return out;
}

PrimalDualPoint cost_start_point(const QcqpStepData& d) {
  const std::size_t n = d.x_start.size();
  // Ipopt's own cold start puts every bound multiplier at 1 of the scaled objective.
  const double unit = 1.0 / d.objective_scale;
  PrimalDualPoint p;
  p.x = d.x_start;
  p.z_lo.assign(n, 0.0);
  p.z_hi.assign(n, 0.0);
  for (std::size_t k = 0; k < n; ++k) {
    const double c = d.objective_coef[k];
    if (d.x_lo[k] > -kSocpInfinity) p.z_lo[k] = std::max(unit, c);
    if (d.x_hi[k] < kSocpInfinity) p.z_hi[k] = std::max(unit, -c);
  }
  p.lambda.assign(d.g_lo.size(), 0.0);
  return p;
}

SocpSolution solve_socp(const QcqpStructure& structure, const QcqpStepData& data,
                        const IpoptSettings& settings, const PrimalDualPoint* warm,
                        KeptSolver* kept) {
  if (warm == nullptr || !warm_start_problem(structure, *warm).empty()) {
    return solve_with_fallback(structure, data, settings, nullptr, kept);
  }
  SocpSolution w = solve_with_fallback(structure, data, settings, warm, kept);
  // Only full convergence: a warm start that ends at Ipopt's acceptable level (seen: soft-limit
  // slacks left at 3e-4, objective 4e-5 relative high) is not as good as the cold start.
  if (w.status == SolveStatus::Solved) return w;
  // A poor start must not cost the step: the cold start is what a solve without one does.
  SocpSolution out = solve_with_fallback(structure, data, settings, nullptr, kept);
  out.message = joined(failure_summary("warm-started solve", w) + "; solved again from the cold start",
                       out.message);
  out.iterations += w.iterations;
  return out;
}

}  // namespace dercoord
