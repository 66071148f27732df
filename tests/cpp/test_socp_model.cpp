// Structure and exact derivatives of the SOCP model: finite differences at random points.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <set>

#include "socp_model_fixtures.hpp"

namespace dercoord {
namespace {

using namespace dercoord::testing;

struct Model {
  Case c;
  Network net;
  SocpStructure s;
  SocpStepData d;
};

Model build_mixed_model() {
  Case c = mixed_case();
  Network net = Network::build(c.network);
  SocpStructure s = build_socp_structure(net, c.households);
  const auto costs = household_costs(c.households, c.costs, c.step);
  SocpStepData d = build_socp_step_data(s, net, c, costs, effective_limits_from(net, c.limits), 1e5);
  return {std::move(c), std::move(net), std::move(s), std::move(d)};
}

std::vector<double> random_vector(std::mt19937& rng, Index n, double lo, double hi) {
  std::uniform_real_distribution<double> u(lo, hi);
  std::vector<double> x(n);
  for (double& v : x) v = u(rng);
  return x;
}

void expect_close(double analytic, double numeric, const char* what, Index r, Index c) {
  const double scale = std::max(1.0, std::abs(numeric));
  EXPECT_LE(std::abs(analytic - numeric), 1e-6 * scale) << what << " (" << r << ", " << c << ")";
}

TEST(SocpModel, SizesMatchTheDevicesPresent) {
  const Model m = build_mixed_model();
  Index device_vars = 0;
  // Devices without headroom have no variables; the HP's p_hp is substituted (up, dn only).
  for (const Household& h : m.c.households) {
    device_vars += 2 * ev_in_model(h) + 2 * pv_in_model(h) + 2 * !!h.hp;
  }
  const Index n_nodes = m.net.n_nodes(), n_br = m.net.n_branches();
  EXPECT_EQ(m.s.n_vars, device_vars + 3 * n_br + n_nodes + 2 * (n_nodes - 1) + n_br);
  Index device_rows = 0;
  for (const Household& h : m.c.households) device_rows += 3 * ev_in_model(h) + 3 * pv_in_model(h);
  // Balances P, Q per non-slack node; drop, cone, loading at both ends per branch; one
  // voltage band row.
  EXPECT_EQ(m.s.n_cons, 2 * (n_nodes - 1) + 4 * n_br + (n_nodes - 1) + device_rows);
  EXPECT_TRUE(socp_structure_fits(m.s, m.c.households));
}

TEST(SocpModel, PatternsAreUniqueAndHessianIsLowerTriangular) {
  const Model m = build_mixed_model();
  std::set<std::pair<Index, Index>> jac, hess;
  for (Index k = 0; k < m.s.nnz_jacobian(); ++k) jac.insert({m.s.jac_row[k], m.s.jac_col[k]});
  EXPECT_EQ(static_cast<Index>(jac.size()), m.s.nnz_jacobian());
  for (Index k = 0; k < m.s.nnz_hessian(); ++k) {
    EXPECT_GE(m.s.hess_row[k], m.s.hess_col[k]);
    hess.insert({m.s.hess_row[k], m.s.hess_col[k]});
  }
  EXPECT_EQ(static_cast<Index>(hess.size()), m.s.nnz_hessian());
}

TEST(SocpModel, GradientMatchesFiniteDifferences) {
  const Model m = build_mixed_model();
  std::mt19937 rng(1);
  std::vector<double> x = random_vector(rng, m.s.n_vars, -0.5, 1.5);
  // Small slacks keep the penalised objective (1e5 x the largest cost) from drowning the
  // finite differences in rounding; the objective is compared as Ipopt sees it (scaled).
  for (const auto* slacks : {&m.s.var_s_lo, &m.s.var_s_hi, &m.s.var_s_l})
    for (Index k : *slacks)
      if (k >= 0) x[k] = 1e-3;
  std::vector<double> grad(m.s.n_vars);
  socp_objective_gradient(m.s, m.d, grad.data());
  const double scale = m.d.objective_scale;
  for (Index k = 0; k < m.s.n_vars; ++k) {
    const double h = 1e-4;  // the objective is linear: the step size only trades rounding
    std::vector<double> xp = x, xm = x;
    xp[k] += h;
    xm[k] -= h;
    const double fd = scale * (socp_objective(m.d, xp.data()) - socp_objective(m.d, xm.data())) / (2 * h);
    expect_close(scale * grad[k], fd, "gradient", 0, k);
  }
}

TEST(SocpModel, JacobianMatchesFiniteDifferences) {
  const Model m = build_mixed_model();
  std::mt19937 rng(2);
  for (int trial = 0; trial < 3; ++trial) {
    std::vector<double> x = random_vector(rng, m.s.n_vars, -0.5, 1.5);
    const std::vector<double> jac = dense_jacobian(m.s, x);
    std::vector<double> gp(m.s.n_cons), gm(m.s.n_cons);
    for (Index c = 0; c < m.s.n_vars; ++c) {
      const double h = 1e-6 * std::max(1.0, std::abs(x[c]));
      std::vector<double> xp = x, xm = x;
      xp[c] += h;
      xm[c] -= h;
      socp_constraints(m.s, xp.data(), gp.data());
      socp_constraints(m.s, xm.data(), gm.data());
      for (Index r = 0; r < m.s.n_cons; ++r) {
        expect_close(jac[r * m.s.n_vars + c], (gp[r] - gm[r]) / (2 * h), "jacobian", r, c);
      }
    }
  }
}

TEST(SocpModel, HessianMatchesFiniteDifferencesOfTheLagrangianGradient) {
  const Model m = build_mixed_model();
  std::mt19937 rng(3);
  const std::vector<double> x = random_vector(rng, m.s.n_vars, -0.5, 1.5);
  const std::vector<double> lambda = random_vector(rng, m.s.n_cons, -2.0, 2.0);
  std::vector<double> vals(m.s.nnz_hessian());
  socp_hessian_values(m.s, x.data(), lambda.data(), vals.data());
  std::vector<double> hess(static_cast<std::size_t>(m.s.n_vars) * m.s.n_vars, 0.0);
  for (Index k = 0; k < m.s.nnz_hessian(); ++k) {
    hess[m.s.hess_row[k] * m.s.n_vars + m.s.hess_col[k]] = vals[k];
    hess[m.s.hess_col[k] * m.s.n_vars + m.s.hess_row[k]] = vals[k];
  }
  // grad_x (lambda^T g) = J^T lambda; its finite difference along e_c is column c of the Hessian.
  auto lagrangian_gradient = [&](const std::vector<double>& xx) {
    const std::vector<double> jac = dense_jacobian(m.s, xx);
    std::vector<double> out(m.s.n_vars, 0.0);
    for (Index r = 0; r < m.s.n_cons; ++r)
      for (Index c = 0; c < m.s.n_vars; ++c) out[c] += lambda[r] * jac[r * m.s.n_vars + c];
    return out;
  };
  for (Index c = 0; c < m.s.n_vars; ++c) {
    const double h = 1e-6 * std::max(1.0, std::abs(x[c]));
    std::vector<double> xp = x, xm = x;
    xp[c] += h;
    xm[c] -= h;
    const std::vector<double> lp = lagrangian_gradient(xp), lm = lagrangian_gradient(xm);
    for (Index r = 0; r < m.s.n_vars; ++r) {
      expect_close(hess[r * m.s.n_vars + c], (lp[r] - lm[r]) / (2 * h), "hessian", r, c);
    }
  }
}

TEST(SocpModel, SchedulesSatisfyTheDeviceRowsAndFlowStartBalances) {
  const Model m = build_mixed_model();
  std::vector<double> g(m.s.n_cons);
  socp_constraints(m.s, m.d.x_start.data(), g.data());
  for (const HouseholdVariables& hv : m.s.households) {
    for (Index r : {hv.row_ev_disc, hv.row_ev_wedge_hi, hv.row_ev_wedge_lo, hv.row_pv_disc,
                    hv.row_pv_wedge_hi, hv.row_pv_wedge_lo}) {
      if (r >= 0) EXPECT_LE(g[r], m.d.g_hi[r] + 1e-12) << r;
    }
  }
  // The lossless start satisfies the balances up to the r l, x l terms it leaves out.
  for (Index j = 1; j < m.net.n_nodes(); ++j) {
    const Index parent = j - 1, r = m.s.row_balance_p[j];
    const double loss = m.net.branches()[parent].r_pu * m.d.x_start[m.s.var_l[parent]];
    EXPECT_NEAR(g[r] - loss, m.d.g_lo[r], 1e-12) << "node " << j;
  }
}

TEST(SocpModel, ObjectiveAtTheSchedulesIsTheLossCostOnly) {
  const Model m = build_mixed_model();
  // At the schedules every curtailment is zero; the HP regulation variables start at zero.
  double loss_cost = 0.0;
  for (Index b = 0; b < m.net.n_branches(); ++b) {
    loss_cost += 32.0 * m.net.branches()[b].r_pu * m.d.x_start[m.s.var_l[b]];
  }
  EXPECT_NEAR(socp_objective(m.d, m.d.x_start.data()), loss_cost, 1e-12);
}

}  // namespace
}  // namespace dercoord
