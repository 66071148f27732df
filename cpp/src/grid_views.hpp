#pragma once
// The grid as the coordination's round loop and the real-time step see it: solve the power
// flow at given set-points, list its violations, summarise it. One view per phase model, so
// that the loop (coordination.cpp) and the step (step.cpp) are written once, as templates on
// the view, for the balanced and the unbalanced grid. Private to the core.
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "dercoord/case.hpp"
#include "dercoord/coordination.hpp"
#include "dercoord/power_flow_3ph.hpp"
#include "dercoord/step.hpp"

namespace dercoord::detail {

/// Violations beyond the re-check tolerances of `opt` (loading and unbalance in %).
inline std::vector<Violation> beyond_recheck_tolerances(const std::vector<Violation>& all,
                                                        const CoordinationOptions& opt) {
  std::vector<Violation> out;
  for (const Violation& v : all) {
    const bool voltage = v.kind == ViolationKind::UnderVoltage || v.kind == ViolationKind::OverVoltage;
    const double tol = voltage ? opt.recheck_tol_vm_pu : opt.recheck_tol_loading_percent;
    if (v.excess() > tol) out.push_back(v);
  }
  return out;
}

/// Extremes of a grid state over the non-slack nodes (every phase) and the branches.
struct Extremes {
  double vm_min_pu = 0.0, vm_max_pu = 0.0, loading_max_percent = 0.0;
  double vuf_max_percent = std::numeric_limits<double>::quiet_NaN();
};

struct BalancedGrid {
  using Result = PowerFlowResult;
  const Network& net;

  const Network& network() const noexcept { return net; }
  Result solve(const std::vector<Household>& households,
               const std::vector<HouseholdSetpoint>& sp, const PowerFlowOptions& opt) const {
    VectorXd p_kw, q_kvar;
    node_injections(net, households, sp, p_kw, q_kvar);
    return solve_power_flow_auto(net, p_kw, q_kvar, opt);
  }
  std::vector<Violation> violations(const Result& pf, const Limits& limits) const {
    return check_limits(net, pf, limits);
  }
  Extremes extremes(const Result& pf) const {
    Extremes e;
    power_flow_extremes(net, pf, e.vm_min_pu, e.vm_max_pu, e.loading_max_percent);
    return e;
  }
  static Result& of(CoordinationResult& r) noexcept { return r.power_flow; }
  static Result& before(StepResult& r) noexcept { return r.power_flow_before; }
  static Result& after(StepResult& r) noexcept { return r.power_flow_after; }
};

struct UnbalancedGrid {
  using Result = PowerFlowResult3;
  const PhaseNetwork& pnet;

  const Network& network() const noexcept { return pnet.network(); }
  Result solve(const std::vector<Household>& households,
               const std::vector<HouseholdSetpoint>& sp, const PowerFlowOptions& opt) const {
    RowMatrixXd p_kw, q_kvar;
    phase_node_injections(pnet.network(), households, sp, p_kw, q_kvar);
    return solve_power_flow_3ph(pnet, p_kw, q_kvar, opt);
  }
  std::vector<Violation> violations(const Result& pf, const Limits& limits) const {
    return check_limits_3ph(pnet.network(), pf, limits);
  }
  Extremes extremes(const Result& pf) const {
    Extremes e;
    e.vm_min_pu = std::numeric_limits<double>::infinity();
    e.vm_max_pu = -e.vm_min_pu;
    e.vuf_max_percent = 0.0;
    const Index slack = pnet.network().order()[0];
    for (Index i = 0; i < pf.vm_pu.rows(); ++i) {
      if (i == slack) continue;
      e.vm_min_pu = std::min(e.vm_min_pu, pf.vm_pu.row(i).minCoeff());
      e.vm_max_pu = std::max(e.vm_max_pu, pf.vm_pu.row(i).maxCoeff());
      e.vuf_max_percent = std::max(e.vuf_max_percent, pf.vuf_percent[i]);
    }
    e.loading_max_percent = pf.loading_percent.size() > 0 ? pf.loading_percent.maxCoeff() : 0.0;
    return e;
  }
  static Result& of(CoordinationResult& r) noexcept { return r.power_flow_3ph; }
  static Result& before(StepResult& r) noexcept { return r.power_flow_before_3ph; }
  static Result& after(StepResult& r) noexcept { return r.power_flow_after_3ph; }
};

/// The summary of one power flow against `limits`; with `opt`, violations below the re-check
/// tolerances are left out.
template <class Grid>
GridState grid_state_on(const Grid& grid, const typename Grid::Result& pf, const Limits& limits,
                        const CoordinationOptions* opt) {
  GridState g;
  g.status = pf.status;
  if (!pf.converged()) return g;
  const Extremes e = grid.extremes(pf);
  g.vm_min_pu = e.vm_min_pu;
  g.vm_max_pu = e.vm_max_pu;
  g.loading_max_percent = e.loading_max_percent;
  g.vuf_max_percent = e.vuf_max_percent;
  g.losses_kw = pf.losses_kw;
  g.violations = grid.violations(pf, limits);
  if (opt != nullptr) g.violations = beyond_recheck_tolerances(g.violations, *opt);
  return g;
}

}  // namespace dercoord::detail
