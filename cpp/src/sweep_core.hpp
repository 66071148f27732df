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
#include <limits>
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
  /// A shunt-free line (ff = tt = -ft = -tf): M = I, P = 0, Q = I exactly, so its passes are
  /// V_to = V_from + N J_to and I_from = J_to; most feeder branches are one, and skipping the
  /// three products with I and 0 is what keeps the passes memory-light.
  std::vector<char> plain;
  std::vector<Block> m, n, p, q;
};

template <class Block>
bool blocks_equal(const Block& x, const Block& y) {
  if constexpr (std::is_same_v<Block, Complex>) return x == y;
  else return x.cwiseEqual(y).all();
}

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
  a.plain.push_back(blocks_equal(ff, tt) && blocks_equal(ft, tf) && blocks_equal(Block(-ft), ff));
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
    w.i_from[b] = a.plain[b] ? draw : Vec(a.p[b] * w.v[from] + a.q[b] * draw);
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
    const Vec v_new = a.plain[b] ? Vec(w.v[a.from[b]] + a.n[b] * w.draw[k])
                                 : Vec(a.m[b] * w.v[a.from[b]] + a.n[b] * w.draw[k]);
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
/// `full_change(w, change, iteration)` returns the largest change over the nodes the sweep does
/// not carry (ChainCollapse::full_change), never below `change`, and NaN when those voltages are
/// implausible; the identity for a sweep on the whole tree.
template <class Block, class Vec, class FullChange>
SweepCoreOutcome run_sweep(const SweepBranches<Block>& a, SweepState<Vec>& w,
                           const PowerFlowOptions& opt, FullChange&& full_change) {
  SweepCoreOutcome out;
  for (out.iterations = 1; out.iterations <= opt.max_iter; ++out.iterations) {
    backward_pass(a, w);
    out.last_change_pu = full_change(w, forward_pass(a, w), out.iterations);
    if (!sweep_plausible(w) || std::isnan(out.last_change_pu)) return out;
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

template <class Block, class Vec>
SweepCoreOutcome run_sweep(const SweepBranches<Block>& a, SweepState<Vec>& w,
                           const PowerFlowOptions& opt) {
  return run_sweep(a, w, opt, [](const SweepState<Vec>&, double change, int) { return change; });
}

/// Exact chain collapsing: a node without injection whose parent branch and single child branch
/// are plain carries the same current J as its child, so a chain of such nodes is one plain
/// branch with N the sum of the chain's N (V_end = V_start + sum N J). The sweep iterates on
/// the tree of the kept nodes (in the full breadth-first order, so still parents first); the
/// collapsed nodes' voltages follow from the kept draws in one pass over the full tree, and
/// only when the kept nodes have converged (their change is part of the criterion, as in the
/// full sweep, so iterations and results are the full sweep's up to rounding).
template <class Block, class Vec>
class ChainCollapse {
 public:
  explicit ChainCollapse(const SweepBranches<Block>& full) : full_(full) {}

  /// Whether every node in `loaded` (full indexing) is kept: then the reduction stays exact.
  bool covers(const std::vector<char>& loaded) const {
    if (reduced_of_.size() != loaded.size()) return false;
    for (std::size_t k = 0; k < loaded.size(); ++k)
      if (loaded[k] && !kept_flag_[k]) return false;
    return true;
  }

  /// The reduced tree for the injections in `loaded` (full indexing).
  void build(const std::vector<char>& loaded) {
    const Index n = static_cast<Index>(loaded.size());
    std::vector<Index> n_children(n, 0), child(n, -1);
    for (Index k = 1; k < n; ++k) {
      ++n_children[full_.from[k - 1]];
      child[full_.from[k - 1]] = k;
    }
    kept_flag_.assign(n, 1);
    for (Index k = 1; k < n; ++k)
      kept_flag_[k] = !(full_.plain[k - 1] && !loaded[k] && n_children[k] == 1 && full_.plain[child[k] - 1]);
    reduced_of_.assign(n, -1);
    kept_.clear();
    for (Index k = 0; k < n; ++k)
      if (kept_flag_[k]) {
        reduced_of_[k] = static_cast<Index>(kept_.size());
        kept_.push_back(k);
      }
    for (Index k = n - 1; k >= 1; --k)  // a collapsed node passes its chain end's draw
      if (!kept_flag_[k]) reduced_of_[k] = reduced_of_[child[k]];
    build_reduced_branches();
  }

  const SweepBranches<Block>& reduced() const noexcept { return reduced_; }
  /// Reduced node r is full node kept()[r].
  const std::vector<Index>& kept() const noexcept { return kept_; }
  /// The full tree's voltages of the last materialisation (the start before the first).
  const std::vector<Vec>& v() const noexcept { return v_; }

  /// Starts a solve from the full tree's voltages `v_start` (internal order).
  template <class Get>
  void start(Index n, Get&& v_start) {
    v_.resize(n);
    for (Index k = 0; k < n; ++k) v_[k] = v_start(k);
    prev_draw_.assign(kept_.size(), zero_of(static_cast<Vec*>(nullptr)));
  }

  /// The run_sweep hook: once the kept nodes' change is below what convergence needs, the
  /// change of every node (from the draws' change, V being linear in them from a fixed slack),
  /// and the full voltages when that passes too.
  double full_change(const SweepState<Vec>& w, double kept_change, int iteration, double tol) {
    if (collapses_nothing()) {  // a grid with loads everywhere: the sweep is the full sweep
      if (kept_change < tol) v_ = w.v;
      return kept_change;
    }
    double change = kept_change;
    if (kept_change < tol) {
      if (iteration == 1) {  // the start need not follow from any draws: compare it directly
        propagate(w.v[0], w.draw, v_new_);
        change = std::max(change, largest_difference(v_new_, v_));
      } else {
        delta_.resize(kept_.size());
        for (std::size_t r = 0; r < kept_.size(); ++r) delta_[r] = w.draw[r] - prev_draw_[r];
        propagate(zero_of(static_cast<Vec*>(nullptr)), delta_, v_new_);
        double sq = 0.0;
        for (const Vec& d : v_new_) sq = std::max(sq, max_norm_sq(d));
        change = std::max(change, std::sqrt(sq));
        if (change < tol) propagate(w.v[0], w.draw, v_new_);
      }
      if (change < tol) {
        v_.swap(v_new_);
        if (!plausible(v_)) return std::numeric_limits<double>::quiet_NaN();
      }
    }
    prev_draw_ = w.draw;
    return change;
  }

  /// The full tree's voltages from the kept draws in `w` (a solve that did not converge).
  void materialize(const SweepState<Vec>& w) {
    if (collapses_nothing()) v_ = w.v;
    else propagate(w.v[0], w.draw, v_);
  }

 private:
  bool collapses_nothing() const noexcept { return kept_.size() == reduced_of_.size(); }

  /// Reduced branch into kept node k: the full branch when not plain, else the plain chain
  /// up to the nearest kept ancestor, its N summed.
  void build_reduced_branches() {
    reduced_ = SweepBranches<Block>();
    for (std::size_t r = 1; r < kept_.size(); ++r) {
      const Index k = kept_[r], b = k - 1;
      Index from = full_.from[b];
      Block n_sum = full_.n[b];
      if (full_.plain[b])
        for (; !kept_flag_[from]; from = full_.from[from - 1]) n_sum += full_.n[from - 1];
      reduced_.from.push_back(reduced_of_[from]);
      reduced_.plain.push_back(full_.plain[b]);
      reduced_.m.push_back(full_.m[b]);
      reduced_.n.push_back(n_sum);
      reduced_.p.push_back(full_.p[b]);
      reduced_.q.push_back(full_.q[b]);
    }
  }

  /// out[k] = M out[from] + N draws[reduced_of[k]] over the full tree from out[0] = root.
  void propagate(const Vec& root, const std::vector<Vec>& draws, std::vector<Vec>& out) const {
    const Index n = static_cast<Index>(reduced_of_.size());
    out.resize(n);
    out[0] = root;
    for (Index k = 1; k < n; ++k) {
      const Index b = k - 1;
      const Vec& d = draws[reduced_of_[k]];
      out[k] = full_.plain[b] ? Vec(out[full_.from[b]] + full_.n[b] * d)
                              : Vec(full_.m[b] * out[full_.from[b]] + full_.n[b] * d);
    }
  }

  static double largest_difference(const std::vector<Vec>& x, const std::vector<Vec>& y) {
    double sq = 0.0;
    for (std::size_t k = 0; k < x.size(); ++k) sq = std::max(sq, max_norm_sq(Vec(x[k] - y[k])));
    return std::sqrt(sq);
  }

  static bool plausible(const std::vector<Vec>& v) {
    for (const Vec& x : v)
      if (!(max_norm_sq(x) < 100.0 && min_norm_sq(x) > 1e-6)) return false;  // NaN too
    return true;
  }

  const SweepBranches<Block>& full_;
  SweepBranches<Block> reduced_;
  std::vector<char> kept_flag_;
  std::vector<Index> kept_, reduced_of_;
  std::vector<Vec> v_, v_new_, prev_draw_, delta_;
};

}  // namespace dercoord::detail
