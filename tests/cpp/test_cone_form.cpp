// The convex (quadratic-over-linear) cone row: exact derivatives, convexity, and the same
// optimum and re-check decisions as the product form.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "dercoord/coordination.hpp"
#include "socp_model_fixtures.hpp"

namespace dercoord {
namespace {

using namespace dercoord::testing;

/// A point with every squared voltage in [0.8, 1.2] (where the convex row is defined) and the
/// other variables anywhere in [-0.5, 1.5].
std::vector<double> random_point(const SocpStructure& s, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-0.5, 1.5), v(0.8, 1.2);
  std::vector<double> x(s.n_vars);
  for (double& e : x) e = u(rng);
  for (Index k : s.var_v) x[k] = v(rng);
  return x;
}

std::vector<double> dense_hessian(const SocpStructure& s, const std::vector<double>& x,
                                  const std::vector<double>& lambda) {
  std::vector<double> vals(s.nnz_hessian());
  socp_hessian_values(s, x.data(), lambda.data(), vals.data());
  std::vector<double> h(static_cast<std::size_t>(s.n_vars) * s.n_vars, 0.0);
  for (Index k = 0; k < s.nnz_hessian(); ++k) {
    h[s.hess_row[k] * s.n_vars + s.hess_col[k]] = vals[k];
    h[s.hess_col[k] * s.n_vars + s.hess_row[k]] = vals[k];
  }
  return h;
}

struct Built {
  Case c = mixed_case();
  Network net = Network::build(c.network);
  SocpStructure s = build_socp_structure(net, c.households, ConeForm::QuadraticOverLinear);
};

TEST(ConeForm, QuadOverLinJacobianMatchesDirectionalDifferences) {
  // J d against (g(x + h d) - g(x - h d)) / 2h along random directions d, every row.
  const Built m;
  ASSERT_FALSE(m.s.quad_over_lin_terms.empty());
  std::mt19937 rng(4);
  const std::vector<double> x = random_point(m.s, rng);
  const std::vector<double> jac = dense_jacobian(m.s, x);
  std::normal_distribution<double> n01;
  std::vector<double> gp(m.s.n_cons), gm(m.s.n_cons);
  for (int trial = 0; trial < 20; ++trial) {
    std::vector<double> d(m.s.n_vars), xp = x, xm = x;
    const double h = 1e-6;
    for (Index k = 0; k < m.s.n_vars; ++k) {
      d[k] = n01(rng);
      xp[k] += h * d[k];
      xm[k] -= h * d[k];
    }
    socp_constraints(m.s, xp.data(), gp.data());
    socp_constraints(m.s, xm.data(), gm.data());
    for (Index r = 0; r < m.s.n_cons; ++r) {
      double jd = 0.0;
      for (Index c = 0; c < m.s.n_vars; ++c) jd += jac[r * m.s.n_vars + c] * d[c];
      const double fd = (gp[r] - gm[r]) / (2 * h);
      EXPECT_NEAR(jd, fd, 1e-5 * std::max(1.0, std::abs(fd))) << "row " << r;
    }
  }
}

TEST(ConeForm, QuadOverLinConeHessianMatchesSecondDifferencesOfTheRow) {
  // Row by row (lambda = e_row): H_ij = d2 g / dx_i dx_j from four values of g, over the
  // variables of each cone row.
  const Built m;
  std::mt19937 rng(5);
  const std::vector<double> x = random_point(m.s, rng);
  std::vector<double> g(m.s.n_cons);
  auto row_value = [&](std::vector<double> xx, Index i, double di, Index j, double dj, Index row) {
    xx[i] += di;
    xx[j] += dj;
    socp_constraints(m.s, xx.data(), g.data());
    return g[row];
  };
  for (Index b = 0; b < m.net.n_branches(); ++b) {
    const Index row = m.s.row_cone[b];
    std::vector<double> lambda(m.s.n_cons, 0.0);
    lambda[row] = 1.0;
    const std::vector<double> hess = dense_hessian(m.s, x, lambda);
    const Index vars[] = {m.s.var_P[b], m.s.var_Q[b], m.s.var_l[b], m.s.var_v_from[b]};
    for (Index i : vars) {
      for (Index j : vars) {
        const double h = 1e-4;
        const double fd = (row_value(x, i, h, j, h, row) - row_value(x, i, h, j, -h, row) -
                           row_value(x, i, -h, j, h, row) + row_value(x, i, -h, j, -h, row)) /
                          (4 * h * h);
        EXPECT_NEAR(hess[i * m.s.n_vars + j], fd, 1e-5 * std::max(1.0, std::abs(fd)))
            << "branch " << b << " (" << i << ", " << j << ")";
      }
    }
  }
}

/// Smallest d' H d / |d|^2 over random directions d of the Hessian of row `row` alone.
double smallest_curvature(const SocpStructure& s, const std::vector<double>& x, Index row,
                          std::mt19937& rng) {
  std::vector<double> lambda(s.n_cons, 0.0);
  lambda[row] = 1.0;
  const std::vector<double> h = dense_hessian(s, x, lambda);
  std::normal_distribution<double> n01;
  double smallest = INFINITY;
  for (int trial = 0; trial < 200; ++trial) {
    std::vector<double> d(s.n_vars);
    double norm = 0.0;
    for (double& e : d) {
      e = n01(rng);
      norm += e * e;
    }
    double q = 0.0;
    for (Index i = 0; i < s.n_vars; ++i)
      for (Index j = 0; j < s.n_vars; ++j) q += d[i] * h[i * s.n_vars + j] * d[j];
    smallest = std::min(smallest, q / norm);
  }
  return smallest;
}

TEST(ConeForm, EveryQuadOverLinConeRowIsConvexAndEveryProductRowIsNot) {
  const Built m;
  const SocpStructure product =
      build_socp_structure(m.net, m.c.households, ConeForm::Product);
  std::mt19937 rng(6);
  const std::vector<double> x = random_point(m.s, rng);
  for (Index b = 0; b < m.net.n_branches(); ++b) {
    EXPECT_GE(smallest_curvature(m.s, x, m.s.row_cone[b], rng), -1e-12) << "branch " << b;
    // The product row's l v term has curvature of both signs.
    EXPECT_LT(smallest_curvature(product, x, product.row_cone[b], rng), 0.0) << "branch " << b;
  }
}

/// Returns the product form's result.
CoordinationResult expect_same_outcome(const Case& c) {
  const Network net = Network::build(c.network);
  CoordinationOptions product, qol;
  product.cone_form = ConeForm::Product;
  qol.cone_form = ConeForm::QuadraticOverLinear;
  const CoordinationResult a = coordinate(net, c, product);
  const CoordinationResult b = coordinate(net, c, qol);
  EXPECT_EQ(a.status, SolveStatus::Solved);
  EXPECT_EQ(b.status, SolveStatus::Solved);
  EXPECT_NEAR(b.objective.total_eur_per_h, a.objective.total_eur_per_h,
              1e-7 * std::abs(a.objective.total_eur_per_h));
  // The re-check rounds decide the same: the inexactness test is the product form's.
  EXPECT_EQ(a.rounds.size(), b.rounds.size());
  for (std::size_t k = 0; k < std::min(a.rounds.size(), b.rounds.size()); ++k) {
    EXPECT_EQ(a.rounds[k].inexact_branches, b.rounds[k].inexact_branches) << "round " << k;
    EXPECT_EQ(a.rounds[k].loss_weight_raised, b.rounds[k].loss_weight_raised) << "round " << k;
  }
  for (std::size_t k = 0; k < a.setpoints.size(); ++k) {
    EXPECT_NEAR(a.setpoints[k].p_ev_kw, b.setpoints[k].p_ev_kw, 1e-3) << k;
    EXPECT_NEAR(a.setpoints[k].p_pv_kw, b.setpoints[k].p_pv_kw, 1e-3) << k;
    EXPECT_NEAR(a.setpoints[k].p_hp_kw, b.setpoints[k].p_hp_kw, 1e-3) << k;
  }
  return a;
}

TEST(ConeForm, SameOptimumAndRoundsOnAnInexactPvOverVoltage) {
  const Case c = pv_over_voltage_case();
  const CoordinationResult a = expect_same_outcome(c);
  // The case exercises the inexactness test: its first round is inexact.
  ASSERT_FALSE(a.rounds.empty());
  EXPECT_GT(a.rounds[0].inexact_branches, 0);
  EXPECT_TRUE(a.rounds[0].loss_weight_raised);
}

TEST(ConeForm, SameOptimumOnAnEveningOverload) { expect_same_outcome(evening_overload_case()); }

TEST(ConeForm, AStructureOfTheOtherFormIsRebuilt) {
  const Case c = pv_over_voltage_case();
  const Network net = Network::build(c.network);
  const SocpStructure product = build_socp_structure(net, c.households, ConeForm::Product);
  CoordinationOptions qol;
  qol.cone_form = ConeForm::QuadraticOverLinear;
  const CoordinationResult r = coordinate(net, c, product, qol);
  EXPECT_EQ(r.structure_builds, 1);
  EXPECT_EQ(r.status, SolveStatus::Solved);
}

}  // namespace
}  // namespace dercoord
