#include "dercoord/sparse_ldl.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <mutex>
#include <vector>

#include "HSLLoader.h"
#include "camd.h"
extern "C" {  // SuiteSparse 5's ldl.h has no C++ guard
#include "ldl.h"
}

namespace dercoord {
namespace sparse_ldl {
namespace {

// Layout of the factor, all MA27CD gets:
//   IW: [magic, n, lnz | Lp (n+1) | Li (lnz) | perm (n)]   A: [D (n) | Lx (lnz)]
// IKEEP (kept by the caller from MA27AD on): [perm (n) | late flag (n) | unused (n)];
// perm[k] is the 0-based original index of the k-th pivot.
constexpr int kHeader = 3;

long long iw_needed(int n, int lnz) { return kHeader + (n + 1LL) + lnz + n; }
long long a_needed(int n, int nz, int lnz) { return std::max<long long>(nz, n + 0LL + lnz); }

/// The in-range entries of the triplet input, 0-based, with their position in A.
struct Entries {
  std::vector<int> row, col, pos;
  int out_of_range = 0;
};

Entries collect_entries(int n, int nz, const int* irn, const int* icn) {
  Entries e;
  e.row.reserve(static_cast<size_t>(nz));
  e.col.reserve(static_cast<size_t>(nz));
  e.pos.reserve(static_cast<size_t>(nz));
  for (int t = 0; t < nz; ++t) {
    const int i = irn[t] - 1, j = icn[t] - 1;
    if (i < 0 || i >= n || j < 0 || j >= n) {
      ++e.out_of_range;
      continue;
    }
    e.row.push_back(i);
    e.col.push_back(j);
    e.pos.push_back(t);
  }
  return e;
}

/// Compressed columns of the entries, each stored once in column max(pinv) with row min(pinv):
/// the upper triangle of P A P', the only part LDL reads. Duplicates stay (LDL sums them).
/// `src[p]` is the entry behind position p.
struct PermutedUpper {
  std::vector<int> ap, ai, src;
};

PermutedUpper permuted_upper(int n, const Entries& e, const std::vector<int>& pinv) {
  PermutedUpper m;
  const size_t ne = e.row.size();
  m.ap.assign(static_cast<size_t>(n) + 1, 0);
  m.ai.resize(ne);
  m.src.resize(ne);
  for (size_t t = 0; t < ne; ++t) {
    ++m.ap[static_cast<size_t>(std::max(pinv[e.row[t]], pinv[e.col[t]])) + 1];
  }
  for (int k = 0; k < n; ++k) m.ap[k + 1] += m.ap[k];
  std::vector<int> next(m.ap.begin(), m.ap.end() - 1);
  for (size_t t = 0; t < ne; ++t) {
    const int a = pinv[e.row[t]], b = pinv[e.col[t]];
    const int p = next[std::max(a, b)]++;
    m.ai[p] = std::min(a, b);
    m.src[p] = static_cast<int>(t);
  }
  return m;
}

/// CAMD on the pattern (CAMD orders A + A', so one triangle is enough), the late rows
/// (`late[i]` = 1) after all others. Returns false only if CAMD fails (out of memory).
bool order(int n, const Entries& e, const int* late, int* perm) {
  std::vector<int> ap(static_cast<size_t>(n) + 1, 0), ai(e.row.size());
  for (int j : e.col) ++ap[j + 1];
  for (int k = 0; k < n; ++k) ap[k + 1] += ap[k];
  std::vector<int> next(ap.begin(), ap.end() - 1);
  for (size_t t = 0; t < e.row.size(); ++t) ai[next[e.col[t]]++] = e.row[t];
  const int status = camd_order(n, ap.data(), ai.data(), perm, nullptr, nullptr, late);
  return status == CAMD_OK || status == CAMD_OK_BUT_JUMBLED;
}

std::vector<int> inverse(int n, const int* perm) {
  std::vector<int> pinv(static_cast<size_t>(n));
  for (int k = 0; k < n; ++k) pinv[perm[k]] = k;
  return pinv;
}

/// Elimination tree and column counts of L for the structure `m`.
struct Symbolic {
  std::vector<int> lp, parent, lnz;
};

Symbolic symbolic(int n, PermutedUpper& m) {
  Symbolic s;
  s.lp.resize(static_cast<size_t>(n) + 1);
  s.parent.resize(static_cast<size_t>(n));
  s.lnz.resize(static_cast<size_t>(n));
  std::vector<int> flag(static_cast<size_t>(n));
  ldl_symbolic(n, m.ap.data(), m.ai.data(), s.lp.data(), s.parent.data(), s.lnz.data(),
               flag.data(), nullptr, nullptr);
  return s;
}

void clear_info(int* info) { std::fill(info, info + 20, 0); }

/// Numeric LDL' of the upper-triangle columns `m` (values `ax`) with the elimination tree and
/// column pointers of `sym`: row k of L is found by a sparse triangular solve with the rows
/// above it (the up-looking method of SuiteSparse LDL, written out here because LDL's
/// ldl_numeric stops at the first zero pivot and has no stability test). A pivot is rejected
/// when it is zero or not finite, or when it divides an entry of L to more than
/// `growth_limit` in magnitude (MA27's threshold test with u = 1 / growth_limit). A rejected
/// pivot is then taken as infinite, which decouples its row, so that one pass finds all of
/// them. Returns the rejected pivot positions (empty: D and L are the factor).
/// Workspace: `y` (n doubles), `pattern` and `flag` (n ints each).
std::vector<int> factorize(int n, const PermutedUpper& m, const double* ax, const Symbolic& sym,
                           double growth_limit, int* li, double* lx, double* d, double* y,
                           int* pattern, int* flag) {
  constexpr double kRejected = std::numeric_limits<double>::infinity();
  std::vector<int> count(static_cast<size_t>(n), 0);  // entries so far in each column of L
  std::vector<char> bad(static_cast<size_t>(n), 0);
  for (int k = 0; k < n; ++k) {
    // Nonzero pattern of row k of L: the etree paths from the entries of column k of A.
    y[k] = 0.0;
    int top = n;
    flag[k] = k;
    for (int p = m.ap[k]; p < m.ap[k + 1]; ++p) {
      int i = m.ai[p];
      y[i] += ax[p];  // duplicates are summed here
      int len = 0;
      for (; flag[i] != k; i = sym.parent[i]) {
        pattern[len++] = i;
        flag[i] = k;
      }
      while (len > 0) pattern[--top] = pattern[--len];
    }
    // Sparse triangular solve for row k, then its pivot.
    double dk = y[k];
    y[k] = 0.0;
    for (; top < n; ++top) {
      const int i = pattern[top];
      const double yi = y[i];
      y[i] = 0.0;
      const int p_end = sym.lp[i] + count[i];
      for (int p = sym.lp[i]; p < p_end; ++p) y[li[p]] -= lx[p] * yi;
      const double lki = yi / d[i];
      if (!(std::abs(lki) <= growth_limit)) bad[i] = 1;  // NaN too
      dk -= lki * yi;
      li[p_end] = k;
      lx[p_end] = lki;
      ++count[i];
    }
    if (!(std::isfinite(dk) && dk != 0.0)) bad[k] = 1;
    d[k] = bad[k] ? kRejected : dk;
  }
  std::vector<int> rejected;
  for (int k = 0; k < n; ++k) {
    if (bad[k]) rejected.push_back(k);
  }
  return rejected;
}

/// Put every row whose diagonal is tiny against the rest of its row (a dual row with delta_c
/// = 0, a variable without curvature or bounds) into the late CAMD constraint set, so that
/// CAMD orders it after the others. Returns whether the set grew.
bool mark_tiny_diagonals_late(int n, const Entries& e, const double* values, double u,
                              int* late) {
  std::vector<double> diag(static_cast<size_t>(n), 0.0), row_max(static_cast<size_t>(n), 0.0);
  for (size_t t = 0; t < e.row.size(); ++t) {
    const double v = values[e.pos[t]];
    if (e.row[t] == e.col[t]) diag[e.row[t]] += v;
    row_max[e.row[t]] = std::max(row_max[e.row[t]], std::abs(v));
    row_max[e.col[t]] = std::max(row_max[e.col[t]], std::abs(v));
  }
  bool grew = false;
  for (int i = 0; i < n; ++i) {
    if (late[i] == 0 && !(std::abs(diag[i]) > u * row_max[i])) {
      late[i] = 1;
      grew = true;
    }
  }
  return grew;
}

/// Move each rejected pivot to just after its last-eliminated neighbour, so that its pivot
/// gets the updates of all of them (a slack after its dual row, a variable without curvature
/// after its constraints' rows). A local change of the order, unlike a constraint set, which
/// would move the row after all rows of the set and fill L. Returns whether any pivot moved.
bool move_after_neighbours(int n, const Entries& e, const std::vector<int>& bad, int* perm) {
  std::vector<int> pinv = inverse(n, perm);
  std::vector<double> key(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) key[i] = pinv[i];
  std::vector<int> last(static_cast<size_t>(n), -1);
  for (size_t t = 0; t < e.row.size(); ++t) {
    const int i = e.row[t], j = e.col[t];
    last[i] = std::max(last[i], pinv[j]);
    last[j] = std::max(last[j], pinv[i]);
  }
  bool moved = false;
  for (int k : bad) {
    const int i = perm[k];
    if (last[i] > k) {
      key[i] = last[i] + 0.5;  // between that neighbour and the next pivot
      moved = true;
    }
  }
  if (!moved) return false;
  std::vector<int> order(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](int x, int y) { return key[x] < key[y]; });
  std::copy(order.begin(), order.end(), perm);
  return true;
}

}  // namespace

void ma27id(int* icntl, double* cntl) {
  std::fill(icntl, icntl + 30, 0);
  std::fill(cntl, cntl + 5, 0.0);
  cntl[0] = 0.1;  // u: MA27's default threshold; Ipopt sets its ma27_pivtol before MA27BD
}

namespace {

/// MA27's checks of N and NZ (INFO(1) = -1 / -2 with the bad value in INFO(2)); clears INFO.
bool sizes_valid(int n, int nz, int* info) {
  clear_info(info);
  if (n < 1) {
    info[0] = -1;
    info[1] = n;
    return false;
  }
  if (nz < 0) {
    info[0] = -2;
    info[1] = nz;
    return false;
  }
  return true;
}

}  // namespace

void ma27ad(int* n, int* nz, const int* irn, const int* icn, int*, int*, int* ikeep, int*,
            int* nsteps, int*, int*, double*, int* info, double* ops) {
  if (!sizes_valid(*n, *nz, info)) return;
  const int nn = *n;
  const Entries e = collect_entries(nn, *nz, irn, icn);
  int* perm = ikeep;
  int* late = ikeep + nn;  // constraint level of each row for CAMD
  std::fill(ikeep, ikeep + 3 * nn, 0);
  if (!order(nn, e, late, perm)) {
    info[0] = -4;  // CAMD's only failure on valid input: out of memory
    return;
  }
  PermutedUpper m = permuted_upper(nn, e, inverse(nn, perm));
  const Symbolic s = symbolic(nn, m);
  const int lnz = s.lp[nn];
  double flops = 0.0;
  for (int c : s.lnz) flops += static_cast<double>(c) * (c + 3.0);
  info[0] = e.out_of_range > 0 ? 1 : 0;
  info[1] = e.out_of_range;
  info[4] = static_cast<int>(std::min<long long>(a_needed(nn, *nz, lnz), std::numeric_limits<int>::max()));
  info[5] = static_cast<int>(std::min<long long>(iw_needed(nn, lnz), std::numeric_limits<int>::max()));
  info[8] = lnz;
  *nsteps = 1;  // MA27CD's IW1 has NSTEPS entries; this solver needs none
  if (ops != nullptr) *ops = flops;
}

void ma27bd(int* n, int* nz, const int* irn, const int* icn, double* a, int* la, int* iw,
            int* liw, int* ikeep, int*, int* maxfrt, int* iw1, int*, double* cntl, int* info) {
  if (!sizes_valid(*n, *nz, info)) return;
  const int nn = *n;
  const Entries e = collect_entries(nn, *nz, irn, icn);
  int* perm = ikeep;
  int* late = ikeep + nn;  // constraint level of each row for CAMD
  const double u = std::min(std::max(cntl[0], 0.0), 0.5);
  const double growth_limit = u > 0.0 ? 1.0 / u : std::numeric_limits<double>::infinity();
  // The values are read once: from here on A is the factor's storage.
  std::vector<double> values(a, a + *nz);
  std::vector<double> ax, y(static_cast<size_t>(nn));
  for (int attempt = 0;; ++attempt) {
    PermutedUpper m = permuted_upper(nn, e, inverse(nn, perm));
    Symbolic s = symbolic(nn, m);
    const int lnz = s.lp[nn];
    if (iw_needed(nn, lnz) > *liw) {
      info[0] = -3;
      info[1] = static_cast<int>(std::min<long long>(iw_needed(nn, lnz), std::numeric_limits<int>::max()));
      return;
    }
    if (a_needed(nn, *nz, lnz) > *la) {
      info[0] = -4;
      info[1] = static_cast<int>(std::min<long long>(a_needed(nn, *nz, lnz), std::numeric_limits<int>::max()));
      return;
    }
    ax.resize(m.src.size());
    for (size_t p = 0; p < m.src.size(); ++p) ax[p] = values[e.pos[m.src[p]]];
    int* lp = iw + kHeader;
    std::copy(s.lp.begin(), s.lp.end(), lp);
    int* li = lp + nn + 1;
    double* d = a;
    double* lx = a + nn;
    const std::vector<int> bad = factorize(nn, m, ax.data(), s, growth_limit, li, lx, d, y.data(),
                                           iw1, iw1 + nn);
    if (bad.empty()) {
      iw[0] = kSparseLdlMagic;
      iw[1] = nn;
      iw[2] = lnz;
      std::copy(perm, perm + nn, li + lnz);
      info[14] = static_cast<int>(std::count_if(d, d + nn, [](double v) { return v < 0.0; }));
      info[8] = lnz;
      info[19] = attempt;  // INFO(20), not used by MA27: reorderings this call needed
      *maxfrt = nn;
      return;
    }
    // First let CAMD put the rows with a tiny diagonal late; if there are no new ones, move
    // the rejected pivots; if neither changes anything, the matrix is (numerically) singular.
    bool reordered = false;
    if (attempt < kMaxReorders) {
      reordered = mark_tiny_diagonals_late(nn, e, values.data(), u, late)
                      ? order(nn, e, late, perm)
                      : move_after_neighbours(nn, e, bad, perm);
    }
    if (!reordered) {
      iw[0] = 0;  // no valid factor
      info[0] = -5;
      info[1] = bad.front() + 1;  // MA27: the pivot step at which singularity was found
      return;
    }
  }
}

void ma27cd(int* n, double* a, int*, int* iw, int*, double* w, int*, double* rhs, int*, int*,
            int*, double*) {
  const int nn = *n;
  if (nn < 1 || iw[0] != kSparseLdlMagic || iw[1] != nn) return;  // no factor: RHS unchanged
  const int lnz = iw[2];
  int* lp = iw + kHeader;
  int* li = lp + nn + 1;
  const int* perm = li + lnz;
  double* d = a;
  double* lx = a + nn;
  for (int k = 0; k < nn; ++k) w[k] = rhs[perm[k]];
  ldl_lsolve(nn, w, lp, li, lx);
  ldl_dsolve(nn, w, d);
  ldl_ltsolve(nn, w, lp, li, lx);
  for (int k = 0; k < nn; ++k) rhs[perm[k]] = w[k];
}

}  // namespace sparse_ldl

void register_sparse_ldl_with_ipopt() {
  static std::once_flag once;
  std::call_once(once, [] {
    LSL_setMA27(&sparse_ldl::ma27ad, &sparse_ldl::ma27bd, &sparse_ldl::ma27cd,
                &sparse_ldl::ma27id);
  });
}

}  // namespace dercoord
