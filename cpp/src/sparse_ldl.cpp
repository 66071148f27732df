#include "dercoord/sparse_ldl.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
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

// IW after MA27BD (the caller keeps IW between calls, so the symbolic analysis stored there is
// reused by the next MA27BD of the same structure and order; MA27CD reads the factor):
//   [header (kHeader) | Lp (n+1) | parent (n) | perm (n) | Ap (n+1) | Ai (ne) | Apos (ne) | Li (lnz)
//    | Rp (n+1) | Rc (lnz) | Rpos (lnz)]
//   header: magic, n, lnz, ne, nz, fingerprint (2 ints), factor valid (0 / 1)
//   A: [D (n) | Lx (lnz)]
// Ap / Ai: the upper triangle of P A P' by columns (duplicates kept); Apos[p]: the position in
// A of the value of entry p. Rp / Rc / Rpos: the rows of L, each in the order in which the
// up-looking factorisation visits its columns (topological in the elimination tree), with the
// position in Lx of each entry; L's pattern is fixed by the analysis, so the numeric
// factorisation does not walk the tree again. IKEEP (kept by the caller from MA27AD on):
//   [perm (n) | late flag (n) | flags (n)]; flags[0] = 1 once a MA27BD has seen values;
//   flags[1] (n > 1) = 1 once a MA27BD kept a factor that failed only the threshold 1 / u;
//   flags[2] (n > 2) = 1 when the order is the paired one (order_with_late_set);
//   flags[3] (n > 3) = the entries of L of MA27AD's order (no late set), clamped to int.
// perm[k] is the 0-based original index of the k-th pivot.
constexpr int kHeader = 8;
enum HeaderSlot { kMagic = 0, kN, kLnz, kNe, kNz, kPrintLo, kPrintHi, kFactorValid };

long long iw_needed(int n, long long ne, long long lnz) {
  return kHeader + 3LL * n + 3LL * (n + 1) + 2 * ne + 3 * lnz;
}
long long a_needed(int n, int nz, int lnz) { return std::max<long long>(nz, n + 0LL + lnz); }

/// Pointers into a stored analysis (IW layout above).
struct StoredAnalysis {
  int *lp, *parent, *perm, *ap, *ai, *apos, *li, *rp, *rc, *rpos;
};

StoredAnalysis stored_analysis(int* iw, int n, int ne, int lnz) {
  StoredAnalysis a{};
  a.lp = iw + kHeader;
  a.parent = a.lp + n + 1;
  a.perm = a.parent + n;
  a.ap = a.perm + n;
  a.ai = a.ap + n + 1;
  a.apos = a.ai + ne;
  a.li = a.apos + ne;
  a.rp = a.li + lnz;
  a.rc = a.rp + n + 1;
  a.rpos = a.rc + lnz;
  return a;
}

/// FNV-1a over the pattern and the order: a stored analysis is reused only for the same ones.
std::uint64_t fingerprint(int n, int nz, const int* irn, const int* icn, const int* perm) {
  std::uint64_t h = 1469598103934665603ULL;
  auto mix = [&h](int v) {
    h ^= static_cast<std::uint32_t>(v);
    h *= 1099511628211ULL;
  };
  mix(n);
  mix(nz);
  for (int t = 0; t < nz; ++t) {
    mix(irn[t]);
    mix(icn[t]);
  }
  for (int k = 0; k < n; ++k) mix(perm[k]);
  return h;
}

int low_half(std::uint64_t h) { return static_cast<int>(static_cast<std::uint32_t>(h)); }
int high_half(std::uint64_t h) { return static_cast<int>(static_cast<std::uint32_t>(h >> 32)); }

bool analysis_stored(const int* iw, int liw, int n, int nz, std::uint64_t print) {
  if (liw < kHeader || iw[kMagic] != kSparseLdlMagic || iw[kN] != n || iw[kNz] != nz ||
      iw[kPrintLo] != low_half(print) || iw[kPrintHi] != high_half(print)) {
    return false;
  }
  return iw[kNe] >= 0 && iw[kLnz] >= 0 && iw_needed(n, iw[kNe], iw[kLnz]) <= liw;
}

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
/// (`late[i]` = 1) after all others. `lnz_bound`, if given, receives CAMD's estimate of the
/// entries of L (a slight upper bound). Returns false only if CAMD fails (out of memory).
bool order(int n, const Entries& e, const int* late, int* perm, double* lnz_bound = nullptr) {
  std::vector<int> ap(static_cast<size_t>(n) + 1, 0), ai(e.row.size());
  for (int j : e.col) ++ap[j + 1];
  for (int k = 0; k < n; ++k) ap[k + 1] += ap[k];
  std::vector<int> next(ap.begin(), ap.end() - 1);
  for (size_t t = 0; t < e.row.size(); ++t) ai[next[e.col[t]]++] = e.row[t];
  double info[CAMD_INFO];
  const int status = camd_order(n, ap.data(), ai.data(), perm, nullptr, info, late);
  if (lnz_bound != nullptr) *lnz_bound = info[CAMD_LNZ];
  return status == CAMD_OK || status == CAMD_OK_BUT_JUMBLED;
}

std::vector<int> inverse(int n, const int* perm) {
  std::vector<int> pinv(static_cast<size_t>(n));
  for (int k = 0; k < n; ++k) pinv[perm[k]] = k;
  return pinv;
}

/// The rows of L (Rp / Rc / Rpos, IW layout above) and its row indices Li: the up-looking
/// factorisation's walk of the elimination tree, done once per analysis.
void store_rows_of_l(int n, const StoredAnalysis& st) {
  std::vector<int> count(static_cast<size_t>(n), 0), pattern(static_cast<size_t>(n)),
      flag(static_cast<size_t>(n), -1);
  int q = 0;
  for (int k = 0; k < n; ++k) {
    // Nonzero pattern of row k of L: the etree paths from the entries of column k of A.
    st.rp[k] = q;
    int top = n;
    flag[k] = k;
    for (int p = st.ap[k]; p < st.ap[k + 1]; ++p) {
      int len = 0;
      for (int i = st.ai[p]; flag[i] != k; i = st.parent[i]) {
        pattern[len++] = i;
        flag[i] = k;
      }
      while (len > 0) pattern[--top] = pattern[--len];
    }
    for (; top < n; ++top, ++q) {
      const int i = pattern[top];
      const int pos = st.lp[i] + count[i]++;
      st.rc[q] = i;
      st.rpos[q] = pos;
      st.li[pos] = k;
    }
  }
  st.rp[n] = q;
}

/// Store the analysis of the pattern `e` in the order `perm` in IW: the permuted upper
/// triangle, the elimination tree, the column pointers of L (SuiteSparse LDL's symbolic
/// step) and the rows of L. Returns lnz, or -1 with INFO(1) = -3 / INFO(2) = the LIW needed
/// if IW is too small.
int store_analysis(int n, int nz, const Entries& e, const int* perm, std::uint64_t print,
                   int* iw, int liw, int* info) {
  const PermutedUpper m = permuted_upper(n, e, inverse(n, perm));
  const int ne = static_cast<int>(m.ai.size());
  std::vector<int> lp(static_cast<size_t>(n) + 1), parent(static_cast<size_t>(n)),
      col_count(static_cast<size_t>(n)), flag(static_cast<size_t>(n));
  ldl_symbolic(n, const_cast<int*>(m.ap.data()), const_cast<int*>(m.ai.data()), lp.data(),
               parent.data(), col_count.data(), flag.data(), nullptr, nullptr);
  const int lnz = lp[n];
  if (iw_needed(n, ne, lnz) > liw) {
    info[0] = -3;
    info[1] = static_cast<int>(std::min<long long>(iw_needed(n, ne, lnz), std::numeric_limits<int>::max()));
    return -1;
  }
  const StoredAnalysis st = stored_analysis(iw, n, ne, lnz);
  std::copy(lp.begin(), lp.end(), st.lp);
  std::copy(parent.begin(), parent.end(), st.parent);
  std::copy(perm, perm + n, st.perm);
  std::copy(m.ap.begin(), m.ap.end(), st.ap);
  std::copy(m.ai.begin(), m.ai.end(), st.ai);
  for (int p = 0; p < ne; ++p) st.apos[p] = e.pos[m.src[p]];
  store_rows_of_l(n, st);
  iw[kMagic] = kSparseLdlMagic;
  iw[kN] = n;
  iw[kLnz] = lnz;
  iw[kNe] = ne;
  iw[kNz] = nz;
  iw[kPrintLo] = low_half(print);
  iw[kPrintHi] = high_half(print);
  iw[kFactorValid] = 0;
  return lnz;
}

void clear_info(int* info) { std::fill(info, info + 20, 0); }

/// Numeric LDL' of the stored analysis `st` (upper-triangle columns, column pointers and rows
/// of L) with the values `ax` of its entries: row k of L is found by a sparse triangular solve
/// with the rows above it (the up-looking method of SuiteSparse LDL, written out here because
/// LDL's ldl_numeric stops at the first zero pivot and has no stability test). A pivot is
/// rejected when it is zero or not finite, or when it divides an entry of L to more than
/// `growth_limit` in magnitude (MA27's threshold test with u = 1 / growth_limit). A zero or
/// non-finite pivot is then taken as infinite, which decouples its row, so that one pass finds
/// all of them. Workspace: `y` (n doubles, zero on entry and on return).
struct Rejections {
  std::vector<int> pivots;  ///< rejected pivot positions (empty: D and L are the factor)
  /// Whether some pivot is zero or not finite, or grows its column past `hard_growth_limit`;
  /// if not, D and L are a factor, only a less stable one than asked for.
  bool hard = false;
};

Rejections factorize(int n, const StoredAnalysis& st, const double* ax, double growth_limit,
                     double hard_growth_limit, double* lx, double* d, double* y) {
  constexpr double kRejected = std::numeric_limits<double>::infinity();
  enum : char { kGood = 0, kGrowth = 1, kHard = 2 };
  std::vector<char> bad(static_cast<size_t>(n), kGood);
  const int* li = st.li;
  for (int k = 0; k < n; ++k) {
    for (int p = st.ap[k]; p < st.ap[k + 1]; ++p) y[st.ai[p]] += ax[p];  // duplicates summed
    double dk = y[k];
    y[k] = 0.0;
    for (int q = st.rp[k]; q < st.rp[k + 1]; ++q) {
      const int i = st.rc[q];
      const int p_end = st.rpos[q];
      const double yi = y[i];
      y[i] = 0.0;
      for (int p = st.lp[i]; p < p_end; ++p) y[li[p]] -= lx[p] * yi;
      const double lki = yi / d[i];
      if (!(std::abs(lki) <= growth_limit)) {  // NaN too
        bad[i] = std::max<char>(bad[i], std::abs(lki) <= hard_growth_limit ? kGrowth : kHard);
      }
      dk -= lki * yi;
      lx[p_end] = lki;
    }
    if (!(std::isfinite(dk) && dk != 0.0)) bad[k] = kHard;
    d[k] = bad[k] == kHard ? kRejected : dk;
  }
  Rejections r;
  for (int k = 0; k < n; ++k) {
    if (bad[k] != kGood) r.pivots.push_back(k);
    if (bad[k] == kHard) r.hard = true;
  }
  return r;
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

/// Move each rejected pivot to just after its strongest later neighbour (the largest |entry|
/// among the rows eliminated after it: for a flow variable without curvature, a dual row in
/// which it has a fixed coefficient), so that its pivot gets that row's update. A local change
/// of the order, unlike a constraint set, which would move the row after all rows of the set
/// and fill L. On rural3 winter this leaves 8 % fewer entries in L and 17 % fewer flops than
/// moving it after its last-eliminated neighbour, with one reorder as before; after the first
/// later neighbour instead, pivots were rejected again (reorders in 8 factorisations of one
/// solve instead of 2).
/// Returns whether any pivot moved.
bool move_after_neighbours(int n, const Entries& e, const double* values,
                           const std::vector<int>& bad, int* perm) {
  std::vector<int> pinv = inverse(n, perm);
  std::vector<double> key(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) key[i] = pinv[i];
  std::vector<int> target(static_cast<size_t>(n), -1);  // position of the strongest later neighbour
  std::vector<double> strength(static_cast<size_t>(n), -1.0);
  auto offer = [&](int i, int j, double a) {
    if (pinv[j] > pinv[i] && a > strength[i]) {
      strength[i] = a;
      target[i] = pinv[j];
    }
  };
  for (size_t t = 0; t < e.row.size(); ++t) {
    const int i = e.row[t], j = e.col[t];
    if (i == j) continue;
    const double a = std::abs(values[e.pos[t]]);
    offer(i, j, a);
    offer(j, i, a);
  }
  bool moved = false;
  for (int k : bad) {
    const int i = perm[k];
    if (target[i] > k) {
      key[i] = target[i] + 0.5;  // between that neighbour and the next pivot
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

/// Column counts of L for the pattern `e` in the order `perm` (what MA27AD reports).
std::vector<int> column_counts(int n, const Entries& e, const int* perm) {
  const PermutedUpper m = permuted_upper(n, e, inverse(n, perm));
  std::vector<int> lp(static_cast<size_t>(n) + 1), parent(static_cast<size_t>(n)),
      counts(static_cast<size_t>(n)), flag(static_cast<size_t>(n));
  ldl_symbolic(n, const_cast<int*>(m.ap.data()), const_cast<int*>(m.ai.data()), lp.data(),
               parent.data(), counts.data(), flag.data(), nullptr, nullptr);
  return counts;
}

long long entries_of_l(int n, const Entries& e, const int* perm) {
  long long lnz = 0;
  for (int c : column_counts(n, e, perm)) lnz += c;
  return lnz;
}

/// The off-diagonal pattern of `e` in both directions, with |value| of each entry.
struct Adjacency {
  std::vector<int> ptr, idx;
  std::vector<double> weight;
};

Adjacency adjacency(int n, const Entries& e, const double* values) {
  Adjacency g;
  g.ptr.assign(static_cast<size_t>(n) + 1, 0);
  for (size_t t = 0; t < e.row.size(); ++t) {
    if (e.row[t] == e.col[t]) continue;
    ++g.ptr[e.row[t] + 1];
    ++g.ptr[e.col[t] + 1];
  }
  for (int k = 0; k < n; ++k) g.ptr[k + 1] += g.ptr[k];
  g.idx.resize(static_cast<size_t>(g.ptr[n]));
  g.weight.resize(static_cast<size_t>(g.ptr[n]));
  std::vector<int> next(g.ptr.begin(), g.ptr.end() - 1);
  for (size_t t = 0; t < e.row.size(); ++t) {
    const int i = e.row[t], j = e.col[t];
    if (i == j) continue;
    const double v = std::abs(values[e.pos[t]]);
    g.idx[next[i]] = j;
    g.weight[next[i]++] = v;
    g.idx[next[j]] = i;
    g.weight[next[j]++] = v;
  }
  return g;
}

/// A partner for each late row (`late[i]` != 0) among its neighbours that are not late, each
/// neighbour the partner of at most one row: greedily the strongest |entry| (rows with the
/// fewest neighbours first), then augmenting paths for the rows left without one (a maximum
/// matching of the late rows into the others). Among equally strong partners the one with the
/// fewest neighbours: a variable that appears in many rows (a flow that is in the balance rows
/// of both ends and in the voltage rows of three phases) is then left to the rows it alone can
/// serve; on rural3 winter (three-phase) this left 19 pivots rejected in the first factorisation
/// instead of 99. `mate[i]` = the partner, -1 for none.
std::vector<int> match_late_rows(int n, const Adjacency& g, const int* late) {
  std::vector<int> mate(static_cast<size_t>(n), -1), rows;
  for (int i = 0; i < n; ++i) {
    if (late[i] != 0) rows.push_back(i);
  }
  auto degree = [&g](int i) { return g.ptr[i + 1] - g.ptr[i]; };
  std::stable_sort(rows.begin(), rows.end(),
                   [&](int a, int b) { return degree(a) < degree(b); });
  for (int i : rows) {
    int best = -1;
    double strongest = 0.0;
    for (int p = g.ptr[i]; p < g.ptr[i + 1]; ++p) {
      const int j = g.idx[p];
      if (late[j] != 0 || mate[j] >= 0) continue;
      if (g.weight[p] > strongest ||
          (g.weight[p] == strongest && best >= 0 && degree(j) < degree(best))) {
        strongest = g.weight[p];
        best = j;
      }
    }
    if (best >= 0) {
      mate[i] = best;
      mate[best] = i;
    }
  }
  // Depth-first augmenting paths (late row -> free partner, or -> taken partner -> its row).
  std::vector<int> visited(static_cast<size_t>(n), -1), path_rows, path_next, path_cols;
  for (int root : rows) {
    if (mate[root] >= 0) continue;
    path_rows.assign(1, root);
    path_next.assign(1, g.ptr[root]);
    path_cols.clear();
    visited[root] = root;
    while (!path_rows.empty()) {
      const int r = path_rows.back();
      if (path_next.back() == g.ptr[r + 1]) {
        path_rows.pop_back();
        path_next.pop_back();
        if (!path_cols.empty()) path_cols.pop_back();
        continue;
      }
      const int j = g.idx[path_next.back()++];
      if (late[j] != 0 || visited[j] == root) continue;
      visited[j] = root;
      if (mate[j] < 0) {
        path_cols.push_back(j);
        for (size_t k = 0; k < path_rows.size(); ++k) {
          mate[path_rows[k]] = path_cols[k];
          mate[path_cols[k]] = path_rows[k];
        }
        break;
      }
      const int r2 = mate[j];
      if (visited[r2] == root) continue;
      visited[r2] = root;
      path_cols.push_back(j);
      path_rows.push_back(r2);
      path_next.push_back(g.ptr[r2]);
    }
  }
  return mate;
}

/// The paired order: each late row and its partner (match_late_rows) form one node of a
/// compressed graph, which CAMD orders without constraints; each pair is then expanded with
/// the partner first, so that the late row's pivot gets its partner's update. Unlike the late
/// set, this does not eliminate every other row before the late ones, which on a KKT matrix
/// forms J H^-1 J': dense when the Hessian couples many variables (the three-phase model).
/// Returns false only if CAMD fails (out of memory).
bool paired_order(int n, const Entries& e, const double* values, const int* late, int* perm) {
  const Adjacency g = adjacency(n, e, values);
  const std::vector<int> mate = match_late_rows(n, g, late);
  std::vector<int> node(static_cast<size_t>(n), -1), first, second;
  for (int i = 0; i < n; ++i) {
    if (node[i] >= 0) continue;
    const int id = static_cast<int>(first.size());
    if (mate[i] >= 0) {
      const int partner = late[i] != 0 ? mate[i] : i;
      node[i] = node[mate[i]] = id;
      first.push_back(partner);
      second.push_back(mate[partner]);
    } else {
      node[i] = id;
      first.push_back(i);
      second.push_back(-1);
    }
  }
  const int nn = static_cast<int>(first.size());
  std::vector<int> cp(static_cast<size_t>(nn) + 1, 0), ci, mark(static_cast<size_t>(nn), -1);
  ci.reserve(g.idx.size());
  for (int s = 0; s < nn; ++s) {
    cp[s] = static_cast<int>(ci.size());
    for (int v : {first[s], second[s]}) {
      if (v < 0) continue;
      for (int p = g.ptr[v]; p < g.ptr[v + 1]; ++p) {
        const int t = node[g.idx[p]];
        if (t != s && mark[t] != s) {
          mark[t] = s;
          ci.push_back(t);
        }
      }
    }
    std::sort(ci.begin() + cp[s], ci.end());
  }
  cp[nn] = static_cast<int>(ci.size());
  std::vector<int> compressed(static_cast<size_t>(nn));
  const int status = camd_order(nn, cp.data(), ci.data(), compressed.data(), nullptr, nullptr,
                                nullptr);
  if (status != CAMD_OK && status != CAMD_OK_BUT_JUMBLED) return false;
  int k = 0;
  for (int s : compressed) {
    perm[k++] = first[s];
    if (second[s] >= 0) perm[k++] = second[s];
  }
  return true;
}

/// The order for a new late set: CAMD with the late rows after all others, unless that fills
/// L more than kLateSetFillLimit times `unconstrained` (the entries of L of MA27AD's order,
/// which has no late set; -1 if not known: then of the order `perm` holds on entry) and the
/// paired order fills less. Sets `paired` to whether the paired order was taken. Returns
/// false only if CAMD fails.
bool order_with_late_set(int n, const Entries& e, const double* values, const int* late,
                         long long unconstrained, int* perm, bool& paired) {
  paired = false;
  if (unconstrained < 0) unconstrained = entries_of_l(n, e, perm);
  double bound = 0.0;
  if (!order(n, e, late, perm, &bound)) return false;
  const double limit = static_cast<double>(kLateSetFillLimit) * static_cast<double>(unconstrained);
  if (bound <= limit) return true;  // no symbolic analysis needed (the usual case)
  const long long with_late_set = entries_of_l(n, e, perm);
  if (static_cast<double>(with_late_set) <= limit) return true;
  std::vector<int> alternative(static_cast<size_t>(n));
  if (paired_order(n, e, values, late, alternative.data()) &&
      entries_of_l(n, e, alternative.data()) < with_late_set) {
    std::copy(alternative.begin(), alternative.end(), perm);
    paired = true;
  }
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

namespace {

int clamp_to_int(long long v) {
  return static_cast<int>(std::min<long long>(v, std::numeric_limits<int>::max()));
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
  const std::vector<int> counts = column_counts(nn, e, perm);
  long long lnz = 0;
  double flops = 0.0;
  for (int c : counts) {
    lnz += c;
    flops += static_cast<double>(c) * (c + 3.0);
  }
  info[0] = e.out_of_range > 0 ? 1 : 0;
  info[1] = e.out_of_range;
  info[4] = clamp_to_int(a_needed(nn, *nz, clamp_to_int(lnz)));
  info[5] = clamp_to_int(iw_needed(nn, static_cast<long long>(e.row.size()), lnz));
  info[8] = clamp_to_int(lnz);
  if (nn > 3) ikeep[2 * nn + 3] = clamp_to_int(lnz);  // for order_with_late_set
  *nsteps = 1;  // MA27CD's IW1 has NSTEPS entries; this solver needs none
  if (ops != nullptr) *ops = flops;
}

void ma27bd(int* n, int* nz, const int* irn, const int* icn, double* a, int* la, int* iw,
            int* liw, int* ikeep, int*, int* maxfrt, int*, int*, double* cntl, int* info) {
  if (!sizes_valid(*n, *nz, info)) return;
  const int nn = *n;
  int* perm = ikeep;
  int* late = ikeep + nn;  // constraint level of each row for CAMD
  int* values_seen = ikeep + 2 * nn;
  // Set once no reorder met a raised threshold; Ipopt never lowers u again in a solve, so
  // later calls keep such factors at once instead of trying the same reorders every time
  // (2 % of the IEEE feeder's instructions when its u was raised). n = 1 has no L to fail
  // the threshold.
  int* kept_unstable = nn > 1 ? ikeep + 2 * nn + 1 : nullptr;
  // Whether the order is the paired one: its repairs are cheap (few entries in L) and may
  // come in a chain, one rejected pivot after another, so it gets kMaxPairedReorders.
  int* paired_flag = nn > 2 ? ikeep + 2 * nn + 2 : nullptr;
  const double u = std::min(std::max(cntl[0], 0.0), 0.5);
  const double growth_limit = u > 0.0 ? 1.0 / u : std::numeric_limits<double>::infinity();
  const double hard_growth_limit = std::max(growth_limit, kMaxPivotGrowth);
  // The values are read once: from here on A is the factor's storage.
  const std::vector<double> values(a, a + *nz);
  // The triplets are collected only when an analysis or a reorder needs them.
  std::vector<Entries> entries;
  auto pattern = [&]() -> const Entries& {
    if (entries.empty()) entries.push_back(collect_entries(nn, *nz, irn, icn));
    return entries.front();
  };
  auto set_order_for_late_set = [&]() {
    bool paired = false;
    const long long unconstrained = nn > 3 ? ikeep[2 * nn + 3] : -1;
    const bool ok =
        order_with_late_set(nn, pattern(), values.data(), late, unconstrained, perm, paired);
    if (ok && paired_flag != nullptr) *paired_flag = paired ? 1 : 0;
    return ok;
  };
  auto max_reorders = [&]() {
    return paired_flag != nullptr && *paired_flag == 1 ? kMaxPairedReorders : kMaxReorders;
  };
  int reorders = 0;
  if (*values_seen == 0) {
    // The first values after the analysis show which rows are dual rows without
    // regularisation: ordering them late now saves the factorisation that would find out.
    *values_seen = 1;
    if (mark_tiny_diagonals_late(nn, pattern(), values.data(), u, late)) {
      if (!set_order_for_late_set()) {
        info[0] = -4;
        return;
      }
      ++reorders;
    }
  }
  std::vector<double> ax, y(static_cast<size_t>(nn));
  int lnz = 0;
  // Analysis (unless stored) and numeric factorisation in the current order. Returns false
  // with INFO(1) = -3 / -4 when IW / A are too small.
  auto factorize_in_order = [&](Rejections& bad) {
    const std::uint64_t print = fingerprint(nn, *nz, irn, icn, perm);
    if (!analysis_stored(iw, *liw, nn, *nz, print) &&
        store_analysis(nn, *nz, pattern(), perm, print, iw, *liw, info) < 0) {
      return false;  // INFO(1) = -3
    }
    lnz = iw[kLnz];
    const int ne = iw[kNe];
    if (a_needed(nn, *nz, lnz) > *la) {
      info[0] = -4;
      info[1] = clamp_to_int(a_needed(nn, *nz, lnz));
      return false;
    }
    const StoredAnalysis st = stored_analysis(iw, nn, ne, lnz);
    ax.resize(static_cast<size_t>(ne));
    for (int p = 0; p < ne; ++p) ax[p] = values[st.apos[p]];
    iw[kFactorValid] = 0;
    bad = factorize(nn, st, ax.data(), growth_limit, hard_growth_limit, a + nn, a, y.data());
    return true;
  };
  auto accept = [&](int unstable_pivots) {
    iw[kFactorValid] = 1;
    info[14] = static_cast<int>(std::count_if(a, a + nn, [](double v) { return v < 0.0; }));
    info[8] = lnz;
    info[18] = unstable_pivots;  // INFO(19), not used by MA27: pivots kept past 1 / u
    info[19] = reorders;  // INFO(20), not used by MA27: reorderings this call needed
    *maxfrt = nn;
  };
  // The first order whose factor failed only the threshold 1 / u, not kMaxPivotGrowth.
  std::vector<int> fallback_perm;
  for (int attempt = 0;; ++attempt) {
    Rejections bad;
    if (!factorize_in_order(bad)) return;
    if (bad.pivots.empty()) {
      accept(0);
      return;
    }
    if (!bad.hard && kept_unstable != nullptr && *kept_unstable == 1) {
      accept(static_cast<int>(bad.pivots.size()));
      return;
    }
    if (!bad.hard && fallback_perm.empty()) fallback_perm.assign(perm, perm + nn);
    // First let CAMD put the rows with a tiny diagonal late; if there are no new ones, move
    // the rejected pivots; if neither changes anything, the matrix is (numerically) singular.
    bool reordered = false;
    if (attempt < max_reorders()) {
      // The first rows found tiny (the dual rows: the first values already show them) go into
      // CAMD's late set; rows that become tiny later (flow variables whose curvature, a cone
      // multiplier, is ~0) move just after their neighbours instead. Adding them to the late
      // set put them among the dual rows, where CAMD still ordered them first in 256 of 256
      // cases on rural3 winter, and left 9 % more entries in L (21,569 against 19,747).
      const bool late_known = std::any_of(late, late + nn, [](int v) { return v != 0; });
      if (!late_known && mark_tiny_diagonals_late(nn, pattern(), values.data(), u, late)) {
        reordered = set_order_for_late_set();
      } else {
        reordered = move_after_neighbours(nn, pattern(), values.data(), bad.pivots, perm);
      }
    }
    if (reordered) {
      ++reorders;
      continue;
    }
    if (!fallback_perm.empty()) {
      // No order met the threshold that Ipopt raises when its iterative refinement stalls
      // (late on the barrier path, where entries of L legitimately pass 1e9), but one had
      // every pivot nonzero and every column of L within kMaxPivotGrowth: that factor is the
      // best this solver has, as MA27's would be without a better pivot. Reporting the matrix
      // singular instead sent Ipopt into its emergency mode and a restoration at an acceptable
      // point (IEEE feeder: 3.4e-6 relative above the optimum that MUMPS reaches).
      std::copy(fallback_perm.begin(), fallback_perm.end(), perm);
      if (!factorize_in_order(bad)) return;
      if (!bad.hard) {
        if (kept_unstable != nullptr) *kept_unstable = 1;
        accept(static_cast<int>(bad.pivots.size()));
        return;
      }
    }
    info[0] = -5;
    info[1] = bad.pivots.front() + 1;  // MA27: the pivot step at which singularity was found
    return;
  }
}

void ma27cd(int* n, double* a, int*, int* iw, int*, double* w, int*, double* rhs, int*, int*,
            int*, double*) {
  const int nn = *n;
  // No factor: RHS unchanged.
  if (nn < 1 || iw[kMagic] != kSparseLdlMagic || iw[kN] != nn || iw[kFactorValid] != 1) return;
  const StoredAnalysis st = stored_analysis(iw, nn, iw[kNe], iw[kLnz]);
  double* d = a;
  double* lx = a + nn;
  for (int k = 0; k < nn; ++k) w[k] = rhs[st.perm[k]];
  ldl_lsolve(nn, w, st.lp, st.li, lx);
  ldl_dsolve(nn, w, d);
  ldl_ltsolve(nn, w, st.lp, st.li, lx);
  for (int k = 0; k < nn; ++k) rhs[st.perm[k]] = w[k];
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
