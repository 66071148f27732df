#include "dercoord/newton_power_flow.hpp"

#include <Eigen/KLUSupport>

#include <cmath>
#include <deque>
#include <limits>

#include "dercoord/errors.hpp"
#include "power_flow_checks.hpp"

namespace dercoord {
namespace {

constexpr double kRadToDeg = 57.29577951308232;
using SparseMatrixXd = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;

TwoPort two_port(const BranchPu& br) {
  return pi_two_port(br.z_pf_pu, br.y_from_pu, br.y_to_pu, br.ratio);
}

/// Eigen's KLU with the pivot-reusing refactorisation KLU offers but the wrapper does not
/// expose; the symbolic analysis of the base class is what every factorisation reuses.
class ReusingKlu : public Eigen::KLU<SparseMatrixXd> {
 public:
  ReusingKlu() {
    // A connected network's Jacobian is irreducible: the block triangular search finds one
    // block and costs time on every factorisation.
    kluCommon().btf = 0;
    // No row scaling: a power-flow Jacobian in per-unit is already well balanced, and KLU
    // would recompute the scale factors at every refactorisation (12 % of a batch step).
    kluCommon().scale = 0;
  }
  /// Numeric factorisation with the previous pivots; false if KLU refuses (then factorize()).
  bool refactorize(SparseMatrixXd& j) {
    if (m_numeric == nullptr) return false;
    return klu_refactor(j.outerIndexPtr(), j.innerIndexPtr(), j.valuePtr(), m_symbolic, m_numeric,
                        &m_common) == 1;
  }
  /// Cheap reciprocal condition estimate, min |U_kk| / max |U_kk| (0 when singular).
  double rcond() {
    if (m_numeric == nullptr || klu_rcond(m_symbolic, m_numeric, &m_common) != 1) return 0.0;
    return m_common.rcond;
  }
  /// Solves in place (no temporary vector per iteration).
  bool solve_in_place(double* rhs, int n) {
    return klu_solve(m_symbolic, m_numeric, n, 1, rhs, &m_common) == 1;
  }
};

}  // namespace

SparseMatrixXc admittance_matrix(const Network& net) {
  std::vector<Eigen::Triplet<Complex, int>> entries;
  entries.reserve(4 * net.branches().size());
  for (const BranchPu& br : net.branches()) {
    const TwoPort y = two_port(br);
    entries.emplace_back(br.from, br.from, y.ff);
    entries.emplace_back(br.from, br.to, y.ft);
    entries.emplace_back(br.to, br.from, y.tf);
    entries.emplace_back(br.to, br.to, y.tt);
  }
  SparseMatrixXc y(net.n_nodes(), net.n_nodes());
  y.setFromTriplets(entries.begin(), entries.end());  // parallel branches add up
  y.makeCompressed();
  return y;
}

VectorXc flat_start_voltages(const Network& net) {
  const Index n = net.n_nodes();
  const Slack& slack = net.data().slack;
  VectorXc flat_pu = VectorXc::Zero(n);
  std::vector<char> reached(n, 0);
  std::vector<std::vector<Index>> incident(n);
  const auto& branches = net.branches();
  for (std::size_t b = 0; b < branches.size(); ++b) {
    incident[branches[b].from].push_back(static_cast<Index>(b));
    incident[branches[b].to].push_back(static_cast<Index>(b));
  }
  flat_pu[0] = std::polar(slack.vm_pu, slack.va_deg / kRadToDeg);
  reached[0] = 1;
  std::deque<Index> queue{0};
  while (!queue.empty()) {
    const Index u = queue.front();
    queue.pop_front();
    for (const Index b : incident[u]) {
      const BranchPu& br = branches[b];
      const Index w = br.from == u ? br.to : br.from;
      if (reached[w]) continue;
      flat_pu[w] = br.from == u ? flat_pu[u] / br.ratio : flat_pu[u] * br.ratio;
      reached[w] = 1;
      queue.push_back(w);
    }
  }
  return flat_pu;
}

struct NewtonSolver::Impl {
  SparseMatrixXc ybus;
  Index n = 0;              // nodes (phase frame: phase nodes)
  int n_fixed = 1;          // leading nodes of fixed voltage (the slack; its three phases)
  int n_unknowns = 0;       // 2 (n - n_fixed)
  // Per non-slack Ybus entry k (column-major order, slack rows and columns skipped): its row,
  // column and the positions of dP/dtheta, dQ/dtheta, dP/d|V|, dQ/d|V| in the Jacobian values.
  struct Entry {
    int row, col, ybus_pos, j_theta, j_vm;  // j_theta / j_vm: P row; the Q row is + 1
  };
  std::vector<Entry> entries;
  SparseMatrixXd jacobian;
  ReusingKlu klu;
  double rcond_at_factor = 0.0;
  int count_symbolic = 0, count_factor = 0, count_refactor = 0;
  VectorXc flat_pu;
  // Scratch of one solve.
  VectorXc current_pu;   // Ybus V
  VectorXd vm, va;       // polar state per node
  VectorXd rhs;          // mismatch, then the Newton step

  Impl(SparseMatrixXc admittance, int fixed, VectorXc flat)
      : ybus(std::move(admittance)), n_fixed(fixed), flat_pu(std::move(flat)) {
    n = static_cast<Index>(ybus.rows());
    n_unknowns = 2 * (n - n_fixed);
    build_jacobian_pattern();
    if (n_unknowns > 0) {
      klu.analyzePattern(jacobian);
      if (klu.info() != Eigen::Success) throw Error("Newton power flow: KLU symbolic analysis failed");
      ++count_symbolic;
    }
    current_pu.resize(n);
    vm.resize(n);
    va.resize(n);
    rhs.resize(n_unknowns);
  }

  /// Unknown index of node i's angle (its magnitude is the next one); fixed nodes have none.
  int theta_of(int node) const { return 2 * (node - n_fixed); }

  /// The Jacobian has the Ybus pattern without the slack, each entry a 2x2 block; with the
  /// unknowns interleaved per node, column theta_j holds rows P_i, Q_i of every i in Ybus
  /// column j, in Ybus's (sorted) row order, and column |V|_j the same rows again.
  void build_jacobian_pattern() {
    jacobian.resize(n_unknowns, n_unknowns);
    std::vector<int> outer(n_unknowns + 1, 0);
    for (int col = n_fixed; col < n; ++col) {
      int count = 0;
      for (SparseMatrixXc::InnerIterator it(ybus, col); it; ++it) count += it.row() >= n_fixed ? 2 : 0;
      outer[theta_of(col) + 1] = outer[theta_of(col)] + count;
      outer[theta_of(col) + 2] = outer[theta_of(col) + 1] + count;
    }
    std::vector<int> inner(outer.back());
    for (int col = n_fixed; col < n; ++col) {
      int slot = 0;
      for (SparseMatrixXc::InnerIterator it(ybus, col); it; ++it) {
        if (it.row() < n_fixed) continue;
        const int j_theta = outer[theta_of(col)] + slot, j_vm = outer[theta_of(col) + 1] + slot;
        for (int q = 0; q < 2; ++q) inner[j_theta + q] = inner[j_vm + q] = theta_of(it.row()) + q;
        entries.push_back({static_cast<int>(it.row()), col,
                           static_cast<int>(&it.value() - ybus.valuePtr()), j_theta, j_vm});
        slot += 2;
      }
    }
    // Adopt the arrays as a compressed matrix (Eigen has no constructor from raw CSC arrays).
    jacobian.resizeNonZeros(static_cast<Eigen::Index>(inner.size()));
    std::copy(outer.begin(), outer.end(), jacobian.outerIndexPtr());
    std::copy(inner.begin(), inner.end(), jacobian.innerIndexPtr());
    std::fill(jacobian.valuePtr(), jacobian.valuePtr() + inner.size(), 0.0);
  }

  /// Ybus V into current_pu, then the mismatch S(V) - S_spec into rhs; returns its max norm.
  double mismatch(const VectorXc& s_pu, const VectorXc& v_pu) {
    current_pu.setZero();
    for (int col = 0; col < n; ++col)
      for (SparseMatrixXc::InnerIterator it(ybus, col); it; ++it)
        current_pu[it.row()] += it.value() * v_pu[col];
    double worst = 0.0;
    for (int i = n_fixed; i < n; ++i) {
      const Complex ds = v_pu[i] * std::conj(current_pu[i]) - s_pu[i];
      rhs[theta_of(i)] = ds.real();
      rhs[theta_of(i) + 1] = ds.imag();
      // std::max drops a NaN (NaN < x is false): a mismatch that is not finite is infinite,
      // so it can never pass the convergence test.
      if (!std::isfinite(ds.real()) || !std::isfinite(ds.imag()))
        worst = std::numeric_limits<double>::infinity();
      worst = std::max({worst, std::abs(ds.real()), std::abs(ds.imag())});
    }
    return worst;
  }

  /// Jacobian values at v_pu (current_pu must be Ybus v_pu), from the polar derivatives
  /// dS_i/dtheta_j = -j V_i conj(Y_ij V_j) and dS_i/d|V|_j = V_i conj(Y_ij V_j / |V_j|), plus
  /// on the diagonal j V_i conj(I_i) and conj(I_i) V_i / |V_i|.
  void fill_jacobian(const VectorXc& v_pu) {
    double* values = jacobian.valuePtr();
    const Complex* y = ybus.valuePtr();
    for (const Entry& e : entries) {
      const Complex yv = y[e.ybus_pos] * v_pu[e.col];
      const Complex vi = v_pu[e.row];
      Complex ds_dtheta = Complex(0.0, -1.0) * vi * std::conj(yv);
      Complex ds_dvm = vi * std::conj(yv) / vm[e.col];
      if (e.row == e.col) {
        const Complex ci = std::conj(current_pu[e.row]);
        ds_dtheta += Complex(0.0, 1.0) * vi * ci;
        ds_dvm += ci * vi / vm[e.row];
      }
      values[e.j_theta] = ds_dtheta.real();
      values[e.j_theta + 1] = ds_dtheta.imag();
      values[e.j_vm] = ds_dvm.real();
      values[e.j_vm + 1] = ds_dvm.imag();
    }
  }

  /// Numeric factorisation: reuse the pivots while the factor stays as well conditioned as
  /// the last fresh one (within 1e3), else pivot afresh. False if the Jacobian is singular.
  bool factorize() {
    if (klu.refactorize(jacobian)) {
      ++count_refactor;
      if (klu.rcond() > 1e-3 * rcond_at_factor) return true;
    }
    klu.factorize(jacobian);
    ++count_factor;
    if (klu.info() != Eigen::Success) return false;
    rcond_at_factor = klu.rcond();
    return rcond_at_factor > 0.0;
  }

  /// Applies the Newton step in rhs (solved for J dx = F, so x -= dx); returns max |dx|.
  double update(VectorXc& v_pu) {
    double change = 0.0;
    for (int i = n_fixed; i < n; ++i) {
      const double d_theta = rhs[theta_of(i)], d_vm = rhs[theta_of(i) + 1];
      va[i] -= d_theta;
      vm[i] -= d_vm;
      if (!std::isfinite(d_theta) || !std::isfinite(d_vm)) change = std::numeric_limits<double>::infinity();
      change = std::max({change, std::abs(d_theta), std::abs(d_vm)});
      v_pu[i] = std::polar(vm[i], va[i]);
    }
    return change;
  }

  bool plausible() const {
    for (int i = n_fixed; i < n; ++i)
      if (!(vm[i] > 1e-3 && vm[i] < 10.0) || !std::isfinite(va[i])) return false;  // NaN too
    return true;
  }

  NewtonOutcome solve(const VectorXc& s_pu, VectorXc& v_pu, const PowerFlowOptions& opt) {
    NewtonOutcome out;
    for (int i = 0; i < n; ++i) {
      vm[i] = std::abs(v_pu[i]);
      va[i] = std::arg(v_pu[i]);
    }
    double last_change = std::numeric_limits<double>::infinity();
    for (out.iterations = 0;; ++out.iterations) {
      out.max_mismatch_pu = mismatch(s_pu, v_pu);
      if (out.max_mismatch_pu < opt.tol_pu || last_change < opt.tol_pu) {
        out.status = PowerFlowStatus::Converged;
        return out;
      }
      if (out.iterations == opt.max_iter) {
        out.status = PowerFlowStatus::IterationLimit;
        return out;
      }
      fill_jacobian(v_pu);
      if (!factorize() || !klu.solve_in_place(rhs.data(), n_unknowns)) break;
      last_change = update(v_pu);
      if (!plausible()) {
        ++out.iterations;  // the update that left the plausible range counts as an iteration
        break;
      }
    }
    out.status = PowerFlowStatus::Diverged;
    return out;
  }
};

NewtonSolver::NewtonSolver(const Network& net)
    : impl_(std::make_unique<Impl>(admittance_matrix(net), 1, flat_start_voltages(net))) {}
NewtonSolver::NewtonSolver(SparseMatrixXc ybus, int n_fixed, VectorXc flat_start_pu) {
  if (n_fixed < 1 || n_fixed > ybus.rows() || ybus.rows() != ybus.cols() ||
      flat_start_pu.size() != ybus.rows())
    throw Error("NewtonSolver: Ybus must be square, with one flat-start voltage per node and "
                "1..n fixed nodes");
  impl_ = std::make_unique<Impl>(std::move(ybus), n_fixed, std::move(flat_start_pu));
}
NewtonSolver::~NewtonSolver() = default;
const VectorXc& NewtonSolver::flat_start_pu() const noexcept { return impl_->flat_pu; }
NewtonOutcome NewtonSolver::solve(const VectorXc& s_pu, VectorXc& v_pu,
                                  const PowerFlowOptions& opt) {
  return impl_->solve(s_pu, v_pu, opt);
}
int NewtonSolver::n_symbolic() const noexcept { return impl_->count_symbolic; }
int NewtonSolver::n_factor() const noexcept { return impl_->count_factor; }
int NewtonSolver::n_refactor() const noexcept { return impl_->count_refactor; }

namespace {

/// Injections per internal node (pu), generation positive.
template <typename Vec>
void injections_pu(const Network& net, const Vec& p_kw, const Vec& q_kvar, VectorXc& s_pu) {
  const auto& order = net.order();
  for (Index k = 0; k < net.n_nodes(); ++k)
    s_pu[k] = Complex(p_kw[order[k]], q_kvar[order[k]]) * (1e-3 / kBaseMva);
}

/// One branch's ends from the bus voltages through its two-port admittance.
detail::BranchEnds branch_flow(const BranchPu& br, const TwoPort& y, const VectorXc& v_pu) {
  const Complex vf = v_pu[br.from], vt = v_pu[br.to];
  return detail::branch_ends(br, vf, vt, y.ff * vf + y.ft * vt, y.tf * vf + y.tt * vt);
}

/// Node arrays (NetworkData order); the angles are unwrapped (theta itself, not arg(V)).
template <typename VmRow, typename VaRow>
void node_values(const Network& net, const VectorXc& v_pu, const VectorXd& va_rad, VmRow&& vm,
                 VaRow&& va) {
  for (Index k = 0; k < net.n_nodes(); ++k) {
    vm[net.order()[k]] = std::sqrt(std::norm(v_pu[k]));
    va[net.order()[k]] = va_rad[k] * kRadToDeg;
  }
}

/// Unwrapped angles: each node's flat-start angle plus the (small) turn of V from it.
VectorXd unwrapped_angles_rad(const NewtonSolver& solver, const VectorXc& v_pu) {
  const VectorXc& flat = solver.flat_start_pu();
  VectorXd out(v_pu.size());
  for (Eigen::Index k = 0; k < v_pu.size(); ++k)
    out[k] = std::arg(flat[k]) + std::arg(v_pu[k] / flat[k]);
  return out;
}

/// Power the slack supplies: what flows into its branches (either end) minus its own injection.
Complex slack_power_pu(const Network& net, const std::vector<TwoPort>& ports,
                       const VectorXc& v_pu, const VectorXc& s_pu) {
  Complex i0(0.0, 0.0);
  for (std::size_t b = 0; b < ports.size(); ++b) {
    const BranchPu& br = net.branches()[b];
    if (br.from == 0) i0 += ports[b].ff * v_pu[br.from] + ports[b].ft * v_pu[br.to];
    if (br.to == 0) i0 += ports[b].tf * v_pu[br.from] + ports[b].tt * v_pu[br.to];
  }
  return v_pu[0] * std::conj(i0) - s_pu[0];
}

std::vector<TwoPort> two_ports(const Network& net) {
  std::vector<TwoPort> out;
  out.reserve(net.branches().size());
  for (const BranchPu& br : net.branches()) out.push_back(two_port(br));
  return out;
}

void fill_result(const Network& net, const std::vector<TwoPort>& ports,
                 const NewtonSolver& solver, const VectorXc& v_pu, const VectorXc& s_pu,
                 PowerFlowResult& r) {
  const Index n = net.n_nodes(), nb = net.n_branches();
  r.vm_pu.resize(n);
  r.va_deg.resize(n);
  node_values(net, v_pu, unwrapped_angles_rad(solver, v_pu), r.vm_pu, r.va_deg);
  detail::size_branch_arrays(r, nb);
  Complex losses(0.0, 0.0);
  for (Index e = 0; e < nb; ++e) {
    const Index b = net.branch_of_element()[e];
    const detail::BranchEnds f = branch_flow(net.branches()[b], ports[b], v_pu);
    detail::store_branch(r, e, f);
    losses += f.s_from_pu + f.s_to_pu;
  }
  const Complex slack = slack_power_pu(net, ports, v_pu, s_pu);
  r.losses_kw = losses.real() * 1000.0 * kBaseMva;
  r.losses_kvar = losses.imag() * 1000.0 * kBaseMva;
  r.p_slack_kw = slack.real() * 1000.0 * kBaseMva;
  r.q_slack_kvar = slack.imag() * 1000.0 * kBaseMva;
}

void fill_batch_row(const Network& net, const std::vector<TwoPort>& ports,
                    const NewtonSolver& solver, const VectorXc& v_pu, const VectorXc& s_pu,
                    Eigen::Index t, PowerFlowBatchResult& r) {
  node_values(net, v_pu, unwrapped_angles_rad(solver, v_pu), r.vm_pu.row(t), r.va_deg.row(t));
  double losses = 0.0;
  for (Index e = 0; e < net.n_branches(); ++e) {
    const Index b = net.branch_of_element()[e];
    const detail::BranchEnds f = branch_flow(net.branches()[b], ports[b], v_pu);
    detail::store_branch(r, t, e, f);
    losses += (f.s_from_pu + f.s_to_pu).real();
  }
  r.p_slack_kw[t] = slack_power_pu(net, ports, v_pu, s_pu).real() * 1000.0 * kBaseMva;
  r.losses_kw[t] = losses * 1000.0 * kBaseMva;
}

}  // namespace

PowerFlowResult solve_power_flow_newton(const Network& net,
                                        const Eigen::Ref<const VectorXd>& p_inj_kw,
                                        const Eigen::Ref<const VectorXd>& q_inj_kvar,
                                        const PowerFlowOptions& opt) {
  detail::validate_power_flow_options(opt);
  detail::require_finite_injections(net, p_inj_kw, q_inj_kvar);
  NewtonSolver solver(net);
  VectorXc s_pu(net.n_nodes());
  injections_pu(net, p_inj_kw, q_inj_kvar, s_pu);
  VectorXc v_pu = solver.flat_start_pu();
  const NewtonOutcome out = solver.solve(s_pu, v_pu, opt);
  PowerFlowResult r;
  r.status = out.status;
  r.iterations = out.iterations;
  r.max_mismatch_pu = out.max_mismatch_pu;
  r.method_used = PowerFlowMethod::Newton;
  r.method_reason = "newton: requested";
  fill_result(net, two_ports(net), solver, v_pu, s_pu, r);
  detail::demote_if_not_finite(r);
  return r;
}

PowerFlowBatchResult solve_power_flow_batch_newton(const Network& net,
                                                   const Eigen::Ref<const RowMatrixXd>& p_inj_kw,
                                                   const Eigen::Ref<const RowMatrixXd>& q_inj_kvar,
                                                   const PowerFlowOptions& opt) {
  detail::validate_power_flow_options(opt);
  detail::require_batch_shapes(net, p_inj_kw, q_inj_kvar);
  const Eigen::Index steps = p_inj_kw.rows();
  PowerFlowBatchResult r = detail::sized_batch_result(net, steps);
  r.method_used.assign(steps, PowerFlowMethod::Newton);
  r.method_reason = "newton: requested";
  NewtonSolver solver(net);
  const std::vector<TwoPort> ports = two_ports(net);
  VectorXc s_pu(net.n_nodes());
  VectorXc v_pu = solver.flat_start_pu();
  for (Eigen::Index t = 0; t < steps; ++t) {
    injections_pu(net, p_inj_kw.row(t), q_inj_kvar.row(t), s_pu);
    NewtonOutcome out = solver.solve(s_pu, v_pu, opt);
    if (out.status != PowerFlowStatus::Converged) {
      v_pu = solver.flat_start_pu();  // a bad warm start must not poison the step
      out = solver.solve(s_pu, v_pu, opt);
    }
    r.status[t] = out.status;
    r.iterations[t] = out.iterations;
    if (out.status != PowerFlowStatus::Converged) {
      detail::mark_step_not_converged(t, r);
      v_pu = solver.flat_start_pu();
      continue;
    }
    fill_batch_row(net, ports, solver, v_pu, s_pu, t, r);
    detail::demote_row_if_not_finite(t, r);
    if (r.status[t] != PowerFlowStatus::Converged) v_pu = solver.flat_start_pu();
  }
  return r;
}

}  // namespace dercoord
