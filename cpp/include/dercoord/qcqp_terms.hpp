#pragma once
/// A QCQP stored as terms: every constraint row is a sum of constant-coefficient linear terms
/// c x[k], products c x[i] x[j] and quadratic-over-linear terms c x[i]^2 / x[j]; the objective
/// is linear. From the terms follow, exactly
/// and once per structure, the Jacobian pattern with its constant part and the lower-triangle
/// Hessian pattern of the Lagrangian; evaluating a row, the Jacobian or the Hessian is then a
/// pass over flat arrays.
///
/// Nothing in here knows a power-flow formulation: DistFlow (`distflow_model.hpp`) and any
/// later one (LinDist3Flow) fill a `QcqpStructure` through `QcqpBuilder`, and the Ipopt
/// adapter (`ipopt_socp.hpp`) sees only this part. A formulation's structure derives from
/// `QcqpStructure` rather than holding one, so that it passes as the solver's structure as it
/// is, and its own index vectors sit next to the sizes and patterns they index.
#include <cstdint>
#include <vector>

#include "dercoord/types.hpp"

namespace dercoord {

/// Constant term coef * x[col] of constraint `row`.
struct LinearTerm {
  Index row = 0;
  Index col = 0;
  double coef = 0.0;
};

/// Constant-coefficient product coef * x[i] * x[j] in constraint `row` (i may equal j).
struct ProductTerm {
  Index row = 0;
  Index i = 0;
  Index j = 0;
  double coef = 0.0;
};

/// Quadratic over linear, coef * x[num]^2 / x[den], in constraint `row`: convex for coef >= 0
/// and x[den] > 0 (the perspective of coef x^2). Written so that a convex cone
/// (x^2 + y^2) / z - w <= 0 is a sum of such terms and a linear one, which Ipopt then sees as
/// a convex row (a product form x^2 + y^2 - w z <= 0 is not convex).
struct QuadOverLinTerm {
  Index row = 0;
  Index num = 0;
  Index den = 0;
  double coef = 0.0;
};

/// Sizes, terms, derivative patterns and the identity of a model's layout (what a solver
/// point must match to be reused). Built once per model; immutable after.
struct QcqpStructure {
  Index n_vars = 0;
  Index n_cons = 0;

  std::vector<LinearTerm> linear_terms;
  std::vector<ProductTerm> product_terms;
  std::vector<QuadOverLinTerm> quad_over_lin_terms;

  /// Jacobian in triplet form: value[k] = jac_const[k] + sum over jac_products with entry k of
  /// coef * x[var]. Rows and columns are unique pairs.
  std::vector<Index> jac_row, jac_col;
  std::vector<double> jac_const;
  struct JacobianProduct {
    Index entry = 0;
    Index var = 0;
    double coef = 0.0;
  };
  std::vector<JacobianProduct> jac_products;

  /// Hessian of the Lagrangian, lower triangle (row >= col). value[k] = sum over hess_terms
  /// with entry k of coef * lambda[row of the constraint]. The objective is linear.
  std::vector<Index> hess_row, hess_col;
  struct HessianTerm {
    Index entry = 0;
    Index constraint = 0;
    double coef = 0.0;
  };
  std::vector<HessianTerm> hess_terms;

  /// Where each quadratic-over-linear term writes (same order as quad_over_lin_terms): its two
  /// Jacobian entries and three Hessian entries. Their values depend on x (not constant-
  /// coefficient like the product terms), so they are evaluated term by term.
  struct QuadOverLinEntries {
    Index jac_num = 0, jac_den = 0;
    Index hess_num_num = 0, hess_num_den = 0, hess_den_den = 0;
  };
  std::vector<QuadOverLinEntries> quad_over_lin_entries;

  /// Fingerprint of the layout (sizes, variable indices, Jacobian and Hessian patterns): a
  /// solver point (ipopt_socp.hpp, PrimalDualPoint) with the same value fits as it is.
  std::uint64_t layout_hash = 0;
  /// Fingerprint of the grid (nodes, branches with their ends and element ids): a solver
  /// point of another grid is never carried over.
  std::uint64_t grid_hash = 0;
  /// What each variable / row stands for (model_keys.hpp): a solver point of another layout
  /// (an EV started or stopped charging) is carried over element by element.
  std::vector<std::uint64_t> var_keys, row_keys;

  Index nnz_jacobian() const noexcept { return static_cast<Index>(jac_row.size()); }
  Index nnz_hessian() const noexcept { return static_cast<Index>(hess_row.size()); }
};

/// Appends variables, rows and terms to a structure; `finish_patterns` then derives the
/// Jacobian and Hessian patterns from all terms (call it once, after the last term).
class QcqpBuilder {
 public:
  explicit QcqpBuilder(QcqpStructure& s) : s_(s) {}
  Index variable() { return s_.n_vars++; }
  Index row() { return s_.n_cons++; }
  void linear(Index row, Index col, double coef) { s_.linear_terms.push_back({row, col, coef}); }
  void product(Index row, Index i, Index j, double coef) {
    s_.product_terms.push_back({row, i, j, coef});
  }
  void quad_over_linear(Index row, Index num, Index den, double coef) {
    s_.quad_over_lin_terms.push_back({row, num, den, coef});
  }
  void finish_patterns();

 private:
  QcqpStructure& s_;
};

inline constexpr double kSocpInfinity = 1e19;  ///< Ipopt's default nlp_upper_bound_inf

/// What changes from solve to solve: bounds, objective, starting point.
struct QcqpStepData {
  std::vector<double> x_lo, x_hi;  ///< variable bounds (+-kSocpInfinity: none)
  std::vector<double> g_lo, g_hi;  ///< constraint bounds
  std::vector<double> objective_coef;  ///< EUR/h per unit of each variable
  double objective_constant = 0.0;     ///< EUR/h (the curtailment of every schedule)
  std::vector<double> x_start;         ///< starting point
  double objective_scale = 1.0;        ///< Ipopt sees objective * scale (see distflow_model.cpp)
};

/// Step data of `s` with every variable free, every row an equality to 0, no objective, the
/// start at 0: what a formulation's step data fill in.
QcqpStepData unbounded_step_data(const QcqpStructure& s);

// Values of the model at x (unscaled: EUR/h and the rows as the formulation documents them).
double socp_objective(const QcqpStepData& d, const double* x);
void socp_objective_gradient(const QcqpStructure& s, const QcqpStepData& d, double* grad);
void socp_constraints(const QcqpStructure& s, const double* x, double* g);
void socp_jacobian_values(const QcqpStructure& s, const double* x, double* values);
/// Hessian of obj_factor * f + sum lambda_k g_k at x (f is linear, so obj_factor drops out).
void socp_hessian_values(const QcqpStructure& s, const double* x, const double* lambda,
                         double* values);

}  // namespace dercoord
