#include "dercoord/qcqp_terms.hpp"

#include <algorithm>
#include <utility>

namespace dercoord {

namespace {

/// Unique (row, col) pairs in row-major order: `pairs` sorted and deduplicated, and for every
/// input pair its entry index (a sort instead of a map: this runs once per coordinated step).
std::vector<Index> unique_entries(std::vector<std::pair<Index, Index>> pairs,
                                  std::vector<Index>& rows, std::vector<Index>& cols) {
  std::vector<Index> order(pairs.size());
  for (std::size_t k = 0; k < order.size(); ++k) order[k] = static_cast<Index>(k);
  std::sort(order.begin(), order.end(), [&](Index x, Index y) { return pairs[x] < pairs[y]; });
  std::vector<Index> entry(pairs.size());
  for (std::size_t k = 0; k < order.size(); ++k) {
    const auto& pr = pairs[order[k]];
    if (rows.empty() || rows.back() != pr.first || cols.back() != pr.second) {
      rows.push_back(pr.first);
      cols.push_back(pr.second);
    }
    entry[order[k]] = static_cast<Index>(rows.size()) - 1;
  }
  return entry;
}

void finish_jacobian(QcqpStructure& s) {
  // One pair per linear term, two per product term, two per quadratic-over-linear term, in
  // that order.
  std::vector<std::pair<Index, Index>> pairs;
  pairs.reserve(s.linear_terms.size() + 2 * s.product_terms.size() +
                2 * s.quad_over_lin_terms.size());
  for (const LinearTerm& t : s.linear_terms) pairs.emplace_back(t.row, t.col);
  for (const ProductTerm& t : s.product_terms) {
    pairs.emplace_back(t.row, t.i);
    pairs.emplace_back(t.row, t.j);
  }
  for (const QuadOverLinTerm& t : s.quad_over_lin_terms) {
    pairs.emplace_back(t.row, t.num);
    pairs.emplace_back(t.row, t.den);
  }
  const std::vector<Index> jac = unique_entries(std::move(pairs), s.jac_row, s.jac_col);
  s.jac_const.assign(s.jac_row.size(), 0.0);
  std::size_t k = 0;
  for (const LinearTerm& t : s.linear_terms) s.jac_const[jac[k++]] += t.coef;
  for (const ProductTerm& t : s.product_terms) {
    const Index ei = jac[k++], ej = jac[k++];
    if (t.i == t.j) {  // d(c x^2)/dx = 2 c x
      s.jac_products.push_back({ei, t.i, 2.0 * t.coef});
    } else {  // d(c x y)/dx = c y, d/dy = c x
      s.jac_products.push_back({ei, t.j, t.coef});
      s.jac_products.push_back({ej, t.i, t.coef});
    }
  }
  s.quad_over_lin_entries.resize(s.quad_over_lin_terms.size());
  for (auto& e : s.quad_over_lin_entries) {
    e.jac_num = jac[k++];
    e.jac_den = jac[k++];
  }
}

void finish_hessian(QcqpStructure& s) {
  // Lower triangle: one pair per product term, then three per quadratic-over-linear term
  // (num num, num den, den den).
  std::vector<std::pair<Index, Index>> pairs;
  pairs.reserve(s.product_terms.size() + 3 * s.quad_over_lin_terms.size());
  for (const ProductTerm& t : s.product_terms) {
    pairs.emplace_back(std::max(t.i, t.j), std::min(t.i, t.j));
  }
  for (const QuadOverLinTerm& t : s.quad_over_lin_terms) {
    pairs.emplace_back(t.num, t.num);
    pairs.emplace_back(std::max(t.num, t.den), std::min(t.num, t.den));
    pairs.emplace_back(t.den, t.den);
  }
  const std::vector<Index> hess = unique_entries(std::move(pairs), s.hess_row, s.hess_col);
  for (std::size_t t = 0; t < s.product_terms.size(); ++t) {
    const ProductTerm& pt = s.product_terms[t];
    s.hess_terms.push_back({hess[t], pt.row, pt.i == pt.j ? 2.0 * pt.coef : pt.coef});
  }
  std::size_t k = s.product_terms.size();
  for (auto& e : s.quad_over_lin_entries) {
    e.hess_num_num = hess[k++];
    e.hess_num_den = hess[k++];
    e.hess_den_den = hess[k++];
  }
}

}  // namespace

void QcqpBuilder::finish_patterns() {
  finish_jacobian(s_);
  finish_hessian(s_);
}

double socp_objective(const QcqpStepData& d, const double* x) {
  double f = d.objective_constant;
  for (std::size_t k = 0; k < d.objective_coef.size(); ++k) f += d.objective_coef[k] * x[k];
  return f;
}

void socp_objective_gradient(const QcqpStructure& s, const QcqpStepData& d, double* grad) {
  std::copy(d.objective_coef.begin(), d.objective_coef.begin() + s.n_vars, grad);
}

void socp_constraints(const QcqpStructure& s, const double* x, double* g) {
  std::fill(g, g + s.n_cons, 0.0);
  for (const LinearTerm& t : s.linear_terms) g[t.row] += t.coef * x[t.col];
  for (const ProductTerm& t : s.product_terms) g[t.row] += t.coef * x[t.i] * x[t.j];
  for (const QuadOverLinTerm& t : s.quad_over_lin_terms) {
    g[t.row] += t.coef * x[t.num] * x[t.num] / x[t.den];
  }
}

void socp_jacobian_values(const QcqpStructure& s, const double* x, double* values) {
  std::copy(s.jac_const.begin(), s.jac_const.end(), values);
  for (const auto& p : s.jac_products) values[p.entry] += p.coef * x[p.var];
  // c u^2 / w: d/du = 2 c u / w, d/dw = -c u^2 / w^2.
  for (std::size_t k = 0; k < s.quad_over_lin_terms.size(); ++k) {
    const QuadOverLinTerm& t = s.quad_over_lin_terms[k];
    const auto& e = s.quad_over_lin_entries[k];
    const double r = x[t.num] / x[t.den];
    values[e.jac_num] += 2.0 * t.coef * r;
    values[e.jac_den] -= t.coef * r * r;
  }
}

void socp_hessian_values(const QcqpStructure& s, const double* x, const double* lambda,
                         double* values) {
  std::fill(values, values + s.nnz_hessian(), 0.0);
  for (const auto& t : s.hess_terms) values[t.entry] += t.coef * lambda[t.constraint];
  // c u^2 / w: d2/du2 = 2 c / w, d2/du dw = -2 c u / w^2, d2/dw2 = 2 c u^2 / w^3, i.e.
  // (2 c / w) [1, -r; -r, r^2] with r = u / w: positive semidefinite for c / w >= 0.
  for (std::size_t k = 0; k < s.quad_over_lin_terms.size(); ++k) {
    const QuadOverLinTerm& t = s.quad_over_lin_terms[k];
    const auto& e = s.quad_over_lin_entries[k];
    const double r = x[t.num] / x[t.den];
    const double h = 2.0 * t.coef * lambda[t.row] / x[t.den];
    values[e.hess_num_num] += h;
    values[e.hess_num_den] -= h * r;
    values[e.hess_den_den] += h * r * r;
  }
}

QcqpStepData unbounded_step_data(const QcqpStructure& s) {
  QcqpStepData d;
  d.x_lo.assign(s.n_vars, -kSocpInfinity);
  d.x_hi.assign(s.n_vars, kSocpInfinity);
  d.g_lo.assign(s.n_cons, 0.0);
  d.g_hi.assign(s.n_cons, 0.0);
  d.objective_coef.assign(s.n_vars, 0.0);
  d.x_start.assign(s.n_vars, 0.0);
  return d;
}

}  // namespace dercoord
