#pragma once
// The backward-forward sweep on branch two-ports, templated on the block type: Complex blocks
// with Complex node values (one conductor) or 3x3 complex blocks with 3-vectors (the phase
// frame), the way power-grid-model templates its solvers on `sym`. Radial networks only, on
// Network's breadth-first order (branch b feeds internal node b + 1).
//
// Each branch is its two-port with the far end's equation solved exactly (power_flow_3ph.hpp):
// V_to = M V_from + N J_to, I_from = P V_from + Q J_to, J_to being what the far node draws.
#include <algorithm>
#include <cmath>
#include <type_traits>
#include <vector>

#include <Eigen/LU>

#include "dercoord/network.hpp"
#include "dercoord/power_flow.hpp"

namespace dercoord::detail {

inline Complex zero_of(const Complex*) { return Complex(0.0, 0.0); }
inline Vector3c zero_of(const Vector3c*) { return Vector3c::Zero(); }

/// Current a constant-power injection s draws at voltage v: -conj(s / v) = -conj(s) v / |v|^2.
inline Complex load_draw(const Complex& s, const Complex& v) { return -std::conj(s) * v / std::norm(v); }
inline Vector3c load_draw(const Vector3c& s, const Vector3c& v) {
  Vector3c out;
  for (int p = 0; p < 3; ++p) out[p] = load_draw(s[p], v[p]);
  return out;
}

inline double max_norm_sq(const Complex& z) { return std::norm(z); }
inline double max_norm_sq(const Vector3c& v) {
  return std::max({std::norm(v[0]), std::norm(v[1]), std::norm(v[2])});
}
inline double min_norm_sq(const Complex& z) { return std::norm(z); }
inline double min_norm_sq(const Vector3c& v) {
  return std::min({std::norm(v[0]), std::norm(v[1]), std::norm(v[2])});
}

template <class Block>
struct SweepBranches {
  std::vector<Index> from;
  std::vector<Block> m, n, p, q;
};

/// The four sweep matrices of a two-port (ff, ft, tf, tt): M = -tt^-1 tf, N = -tt^-1,
/// P = ff + ft M, Q = ft N.
template <class Block>
void add_sweep_branch(SweepBranches<Block>& a, Index from, const Block& ff, const Block& ft,
                      const Block& tf, const Block& tt) {
  Block tt_inv;
  if constexpr (std::is_same_v<Block, Complex>) tt_inv = 1.0 / tt;
  else tt_inv = tt.inverse();
  const Block m = -tt_inv * tf, n = -tt_inv;
  a.from.push_back(from);
  a.m.push_back(m);
  a.n.push_back(n);
  a.p.push_back(ff + ft * m);
  a.q.push_back(ft * n);
}

template <class Vec>
struct SweepState {
  std::vector<Vec> s;         // injection per internal node (pu, generation positive)
  std::vector<char> loaded;   // non-zero injection (the slack excluded)
  std::vector<Vec> v;         // voltage per internal node
  std::vector<Vec> draw;      // what each node draws from its parent branch
  std::vector<Vec> children;  // backward accumulator
  std::vector<Vec> i_from;    // per branch, into it at the from end

  explicit SweepState(Index n_nodes)
      : s(n_nodes, zero_of(static_cast<Vec*>(nullptr))), loaded(n_nodes, 0),
        v(n_nodes, zero_of(static_cast<Vec*>(nullptr))), draw(v), children(v),
        i_from(n_nodes > 0 ? n_nodes - 1 : 0, zero_of(static_cast<Vec*>(nullptr))) {}
};

template <class Block, class Vec>
void backward_pass(const SweepBranches<Block>& a, SweepState<Vec>& w) {
  const Vec zero = zero_of(static_cast<Vec*>(nullptr));
  for (Index k = static_cast<Index>(w.v.size()) - 1; k >= 1; --k) {
    const Index b = k - 1, from = a.from[b];
    Vec draw = w.children[k];
    w.children[k] = zero;
    if (w.loaded[k]) draw += load_draw(w.s[k], w.v[k]);
    w.draw[k] = draw;
    w.i_from[b] = a.p[b] * w.v[from] + a.q[b] * draw;
    w.children[from] += w.i_from[b];
  }
  w.children[0] = zero;
}

/// Returns the largest voltage change (pu).
template <class Block, class Vec>
double forward_pass(const SweepBranches<Block>& a, SweepState<Vec>& w) {
  double change_sq = 0.0;
  for (Index k = 1; k < static_cast<Index>(w.v.size()); ++k) {
    const Index b = k - 1;
    const Vec v_new = a.m[b] * w.v[a.from[b]] + a.n[b] * w.draw[k];
    change_sq = std::max(change_sq, max_norm_sq(Vec(v_new - w.v[k])));
    w.v[k] = v_new;
  }
  return std::sqrt(change_sq);
}

template <class Vec>
bool sweep_plausible(const SweepState<Vec>& w) {
  for (const Vec& v : w.v)
    if (!(max_norm_sq(v) < 100.0 && min_norm_sq(v) > 1e-6)) return false;  // NaN too
  return true;
}

struct SweepCoreOutcome {
  PowerFlowStatus status = PowerFlowStatus::Diverged;
  int iterations = 0;
  double last_change_pu = 0.0;
};

/// Sweeps from the voltages in `w` until the largest change is below tol_pu; the branch
/// currents left in `w` belong to the final voltages (one more backward pass).
template <class Block, class Vec>
SweepCoreOutcome run_sweep(const SweepBranches<Block>& a, SweepState<Vec>& w,
                           const PowerFlowOptions& opt) {
  SweepCoreOutcome out;
  for (out.iterations = 1; out.iterations <= opt.max_iter; ++out.iterations) {
    backward_pass(a, w);
    out.last_change_pu = forward_pass(a, w);
    if (!sweep_plausible(w)) return out;
    if (out.last_change_pu < opt.tol_pu) {
      out.status = PowerFlowStatus::Converged;
      backward_pass(a, w);
      return out;
    }
  }
  out.iterations = opt.max_iter;
  out.status = PowerFlowStatus::IterationLimit;
  return out;
}

}  // namespace dercoord::detail
