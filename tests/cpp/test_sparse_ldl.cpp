// The sparse LDL' behind Ipopt's MA27 entry points: the MA27 calling convention as Ipopt's
// Ma27TSolverInterface uses it, solutions against a dense solve, exact inertia, the storage
// and singularity flags, concurrency; then whole SOCP solves against MUMPS.
#include <gtest/gtest.h>

#include <algorithm>

#include <Eigen/Dense>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <thread>
#include <unistd.h>
#include <vector>

#include "coordination_fixtures.hpp"
#include "dercoord/ipopt_socp.hpp"
#include "dercoord/socp_model.hpp"
#include "dercoord/sparse_ldl.hpp"

namespace dercoord {
namespace {

using namespace dercoord::testing;
namespace ldl = dercoord::sparse_ldl;

/// A symmetric matrix as 1-based triplets of its lower triangle (as Ipopt passes it).
struct Triplets {
  int n = 0;
  std::vector<int> irn, icn;
  std::vector<double> val;
  void add(int i, int j, double v) {  // 0-based, any triangle
    irn.push_back(std::max(i, j) + 1);
    icn.push_back(std::min(i, j) + 1);
    val.push_back(v);
  }
  Eigen::MatrixXd dense() const {
    Eigen::MatrixXd a = Eigen::MatrixXd::Zero(n, n);
    for (size_t t = 0; t < val.size(); ++t) {
      const int i = irn[t] - 1, j = icn[t] - 1;
      if (i < 0 || i >= n || j < 0 || j >= n) continue;
      a(i, j) += val[t];
      if (i != j) a(j, i) += val[t];
    }
    return a;
  }
};

/// The MA27 state between calls, sized the way Ipopt sizes it.
struct Ma27 {
  int n = 0, nz = 0, nsteps = 0, maxfrt = 0, la = 0, liw = 0;
  std::vector<int> icntl = std::vector<int>(30), ikeep, iw, info = std::vector<int>(20);
  std::vector<double> cntl = std::vector<double>(5), a;
  const Triplets* m = nullptr;

  explicit Ma27(const Triplets& t) : n(t.n), nz(static_cast<int>(t.val.size())), m(&t) {
    ldl::ma27id(icntl.data(), cntl.data());
    cntl[0] = 1e-8;  // Ipopt's ma27_pivtol
  }
  int analyse() {
    liw = 2 * (2 * nz + 3 * n + 1);
    iw.assign(liw, 0);
    ikeep.assign(3 * n, 0);
    std::vector<int> iw1(2 * n);
    int iflag = 0;
    double ops = 0;
    ldl::ma27ad(&n, &nz, m->irn.data(), m->icn.data(), iw.data(), &liw, ikeep.data(),
                iw1.data(), &nsteps, &iflag, icntl.data(), cntl.data(), info.data(), &ops);
    // Ipopt reallocates IW here: nothing of MA27AD's IW may survive.
    liw = 5 * info[5];
    iw.assign(liw, -7);
    la = std::max(nz, 5 * info[4]);
    return info[0];
  }
  /// MA27BD with A(1..NZ) = the values; grows storage on -3 / -4 as Ipopt does.
  int factorize(int max_calls = 5) {
    for (int call = 0; call < max_calls; ++call) {
      a.assign(la, std::nan(""));
      std::copy(m->val.begin(), m->val.end(), a.begin());
      std::vector<int> iw1(2 * n);
      ldl::ma27bd(&n, &nz, m->irn.data(), m->icn.data(), a.data(), &la, iw.data(), &liw,
                  ikeep.data(), &nsteps, &maxfrt, iw1.data(), icntl.data(), cntl.data(),
                  info.data());
      if (info[0] == -3) {
        liw = 2 * info[1];
        iw.assign(liw, 0);
      } else if (info[0] == -4) {
        la = 2 * info[1];
      } else {
        return info[0];
      }
    }
    return info[0];
  }
  std::vector<double> solve(std::vector<double> rhs) {
    std::vector<double> w(maxfrt);
    std::vector<int> iw1(nsteps);
    ldl::ma27cd(&n, a.data(), &la, iw.data(), &liw, w.data(), &maxfrt, rhs.data(), iw1.data(),
                &nsteps, icntl.data(), cntl.data());
    return rhs;
  }
};

/// A saddle-point matrix shaped like Ipopt's: [H J'; J -delta_c I] with a positive diagonal H
/// (some entries tiny, as for variables without curvature), a sparse J of full row rank and the
/// dual diagonal present in the structure (value delta_c, 0 by default).
Triplets kkt(int nx, int m, unsigned seed, double delta_c = 0.0, double tiny_share = 0.2) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0), pos(0.5, 2.0), share(0.0, 1.0);
  Triplets t;
  t.n = nx + m;
  // Only variables with a guaranteed constraint entry may lack curvature.
  for (int i = 0; i < nx; ++i) t.add(i, i, i < m && share(rng) < tiny_share ? 0.0 : pos(rng));
  for (int r = 0; r < m; ++r) {
    t.add(nx + r, r % nx, 1.0 + share(rng));  // full row rank
    for (int k = 0; k < 3; ++k) t.add(nx + r, static_cast<int>(share(rng) * nx) % nx, u(rng));
    t.add(nx + r, nx + r, -delta_c);
  }
  return t;
}

/// Smallest |eigenvalue| over the largest: the random matrices are skipped if singular.
double inverse_condition(const Eigen::MatrixXd& a) {
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(a);
  const Eigen::ArrayXd ev = es.eigenvalues().array().abs();
  return ev.minCoeff() / ev.maxCoeff();
}

int negative_eigenvalues(const Eigen::MatrixXd& a) {
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(a);
  return static_cast<int>((es.eigenvalues().array() < 0.0).count());
}

double relative_residual(const Eigen::MatrixXd& a, const std::vector<double>& x,
                         const std::vector<double>& b) {
  const Eigen::Map<const Eigen::VectorXd> xv(x.data(), x.size()), bv(b.data(), b.size());
  return (a * xv - bv).norm() / bv.norm();
}

std::vector<double> ones_rhs(int n) {
  std::vector<double> b(n);
  for (int i = 0; i < n; ++i) b[i] = 1.0 + 0.01 * i;
  return b;
}

TEST(SparseLdl, SolvesSaddlePointSystemsWithExactInertia) {
  int tested = 0;
  for (unsigned seed = 1; seed <= 40; ++seed) {
    const Triplets t = kkt(40, 15, seed);
    if (inverse_condition(t.dense()) < 1e-8) continue;
    ++tested;
    Ma27 s(t);
    ASSERT_EQ(s.analyse(), 0);
    ASSERT_EQ(s.factorize(), 0) << "seed " << seed;
    const Eigen::MatrixXd a = t.dense();
    EXPECT_EQ(s.info[14], negative_eigenvalues(a)) << "seed " << seed;
    EXPECT_EQ(s.info[14], 15);
    const std::vector<double> b = ones_rhs(t.n);
    EXPECT_LT(relative_residual(a, s.solve(b), b), 1e-10) << "seed " << seed;
  }
  EXPECT_GE(tested, 20);
}

TEST(SparseLdl, ZeroDualDiagonalsNeedAReorderThatIsKeptForTheNextFactorisation) {
  unsigned seed = 3;
  while (inverse_condition(kkt(30, 12, seed).dense()) < 1e-8) ++seed;
  const Triplets t = kkt(30, 12, seed);
  Ma27 s(t);
  ASSERT_EQ(s.analyse(), 0);
  ASSERT_EQ(s.factorize(), 0);
  EXPECT_GT(s.info[19], 0);  // the analysis order put a zero pivot first
  ASSERT_EQ(s.factorize(), 0);
  EXPECT_EQ(s.info[19], 0);  // the repaired order is in IKEEP
}

/// [H J'; J 0] with a tridiagonal H over x_0..x_{N-1} (every variable coupled to the next, as a
/// Hessian that links many variables) and N - 1 equality rows r_i = x_i + x_{i+1} with a zero
/// dual diagonal. H^-1 is full, so eliminating every x before the rows (the late set of the
/// dual rows) leaves J H^-1 J' dense: L gets at least (N - 1)(N - 2) / 2 entries. The order
/// x_0, r_0, x_1, r_1, ... has bandwidth 2 (entries (x_i, x_{i+1}), (r_i, x_i), (r_i, x_{i+1})),
/// so an order with at most 2 entries per column of L exists.
Triplets coupled_chain_kkt(int nx) {
  Triplets t;
  t.n = 2 * nx - 1;
  for (int i = 0; i < nx; ++i) {
    t.add(i, i, 2.0 + 0.01 * i);
    if (i + 1 < nx) t.add(i + 1, i, -0.5);
  }
  for (int r = 0; r + 1 < nx; ++r) {
    t.add(nx + r, r, 1.0);
    t.add(nx + r, r + 1, 1.0 + 0.1 * (r % 3));
    t.add(nx + r, nx + r, 0.0);
  }
  return t;
}

TEST(SparseLdl, ACoupledHessianDoesNotMakeTheDualRowsDense) {
  const int nx = 150;
  const Triplets t = coupled_chain_kkt(nx);
  Ma27 s(t);
  ASSERT_EQ(s.analyse(), 0);
  ASSERT_EQ(s.factorize(), 0);
  // Twice the banded order's 2 entries per column (measured: 447). The late set of the dual
  // rows gave 12,398, more than (nx - 1)(nx - 2) / 2 = 11,026.
  EXPECT_LE(s.info[8], 2 * 2 * t.n);
  const Eigen::MatrixXd a = t.dense();
  EXPECT_EQ(s.info[14], nx - 1);  // one negative pivot per equality row
  EXPECT_EQ(s.info[14], negative_eigenvalues(a));
  const std::vector<double> b = ones_rhs(t.n);
  EXPECT_LT(relative_residual(a, s.solve(b), b), 1e-10);
  // The next iteration's values: the order is kept, no reorder.
  Triplets next = t;
  for (std::size_t k = 0; k < next.val.size(); ++k) {
    if (next.irn[k] == next.icn[k] && next.val[k] > 0.0) next.val[k] *= 1.3;
  }
  s.m = &next;
  const int lnz = s.info[8];
  ASSERT_EQ(s.factorize(), 0);
  EXPECT_EQ(s.info[19], 0);
  EXPECT_EQ(s.info[8], lnz);
  EXPECT_LT(relative_residual(next.dense(), s.solve(b), b), 1e-10);
}

/// [[eps, 1], [1, eps]]: eigenvalues 1 +- eps, so well conditioned, but without 2x2 pivots each
/// order divides by eps: |L(1,0)| = 1 / eps whichever pivot comes first.
Triplets swapped_pair(double eps) {
  Triplets t;
  t.n = 2;
  t.add(0, 0, eps);
  t.add(1, 0, 1.0);
  t.add(1, 1, eps);
  return t;
}

TEST(SparseLdl, AFactorPastTheRaisedThresholdButWithinTheHardLimitIsKept) {
  // Ipopt raises u (ma27_pivtol) when its iterative refinement stalls. When no order meets
  // 1 / u but every column of L stays within kMaxPivotGrowth, the factor is returned (with the
  // number of such pivots in INFO(19)) instead of "singular", which sent Ipopt into its
  // emergency mode.
  const double eps = 1e-10;  // |L| = 1e10: past 1 / u = 1e8, within 1e12
  const Triplets t = swapped_pair(eps);
  Ma27 s(t);
  ASSERT_EQ(s.analyse(), 0);
  s.cntl[0] = 1e-8;
  ASSERT_EQ(s.factorize(), 0);
  EXPECT_EQ(s.info[18], 1);
  EXPECT_EQ(s.info[14], negative_eigenvalues(t.dense()));
  const std::vector<double> b = ones_rhs(t.n);
  // Growth 1e10 costs ~10 of 16 digits.
  EXPECT_LT(relative_residual(t.dense(), s.solve(b), b), 1e-5);
  // Ipopt does not lower u again: the next factorisation keeps such a factor without trying
  // the reorders again.
  EXPECT_GT(s.info[19], 0);
  ASSERT_EQ(s.factorize(), 0);
  EXPECT_EQ(s.info[18], 1);
  EXPECT_EQ(s.info[19], 0);
}

TEST(SparseLdl, AFactorPastTheHardGrowthLimitIsReportedSingular) {
  const Triplets t = swapped_pair(1e-14);  // |L| = 1e14 > kMaxPivotGrowth
  Ma27 s(t);
  ASSERT_EQ(s.analyse(), 0);
  s.cntl[0] = 1e-8;
  EXPECT_EQ(s.factorize(), -5);
}

TEST(SparseLdl, AReorderThatMeetsTheThresholdIsPreferredToAnUnstableFactor) {
  // Tridiagonal [[1, 1, 0], [1, 1 + d, 1], [0, 1, 1]] in the order 0, 1, 2: the pivot of row 1
  // cancels to d, so |L(2,1)| = 1 / d, past 1 / u. Moving row 1 after row 2 gives a stable
  // factor (pivots 1, 1, d - 1), which is taken instead of the unstable one.
  const double d = 1e-10;
  Triplets t;
  t.n = 3;
  t.add(0, 0, 1.0);
  t.add(1, 0, 1.0);
  t.add(1, 1, 1.0 + d);
  t.add(2, 1, 1.0);
  t.add(2, 2, 1.0);
  Ma27 s(t);
  ASSERT_EQ(s.analyse(), 0);
  for (int k = 0; k < 3; ++k) s.ikeep[k] = k;          // the order 0, 1, 2
  std::fill(s.ikeep.begin() + 3, s.ikeep.end(), 0);    // no late set ...
  s.ikeep[6] = 1;                                      // ... and the first values seen
  s.cntl[0] = 1e-8;
  ASSERT_EQ(s.factorize(), 0);
  EXPECT_EQ(s.info[18], 0);
  EXPECT_GT(s.info[19], 0);
  EXPECT_EQ(s.info[14], negative_eigenvalues(t.dense()));
  const std::vector<double> b = ones_rhs(t.n);
  EXPECT_LT(relative_residual(t.dense(), s.solve(b), b), 1e-14);
}

TEST(SparseLdl, VariablesThatLoseTheirCurvatureLaterAreMovedNotAddedToTheLateSet) {
  // First values: every primal diagonal positive, so only the dual rows are tiny and form the
  // late set. Then some variables lose their curvature (diagonal 0, as Ipopt's flow variables
  // when their cone multiplier vanishes): they are moved after a neighbour; the late set stays.
  unsigned seed = 5;
  while (inverse_condition(kkt(30, 12, seed, 0.0, 0.0).dense()) < 1e-8) ++seed;
  const Triplets first = kkt(30, 12, seed, 0.0, 0.0);
  Ma27 s(first);
  ASSERT_EQ(s.analyse(), 0);
  ASSERT_EQ(s.factorize(), 0);
  auto late_rows = [&] {
    return std::count_if(s.ikeep.begin() + s.n, s.ikeep.begin() + 2 * s.n, [](int v) { return v != 0; });
  };
  EXPECT_EQ(late_rows(), 12);  // the dual rows
  Triplets later = first;
  for (std::size_t k = 0; k < later.val.size(); ++k) {
    if (later.irn[k] == later.icn[k] && later.irn[k] < 6) later.val[k] = 0.0;
  }
  if (inverse_condition(later.dense()) < 1e-8) GTEST_SKIP() << "singular variant";
  s.m = &later;
  ASSERT_EQ(s.factorize(), 0);
  EXPECT_GT(s.info[19], 0);
  EXPECT_EQ(late_rows(), 12);
  EXPECT_EQ(s.info[14], negative_eigenvalues(later.dense()));
  const std::vector<double> b = ones_rhs(later.n);
  EXPECT_LT(relative_residual(later.dense(), s.solve(b), b), 1e-10);
}

TEST(SparseLdl, NewValuesOnTheStoredAnalysisAreFactorisedExactly) {
  unsigned seed = 11;
  while (inverse_condition(kkt(30, 12, seed).dense()) < 1e-8) ++seed;
  Triplets t = kkt(30, 12, seed);
  Ma27 s(t);
  ASSERT_EQ(s.analyse(), 0);
  ASSERT_EQ(s.factorize(), 0);
  // Same pattern, new values (the next Ipopt iteration): the analysis in IW is reused.
  Triplets next = t;
  for (std::size_t k = 0; k < next.val.size(); ++k) {
    if (next.irn[k] == next.icn[k] && next.val[k] > 0.0) next.val[k] *= 1.7;
  }
  s.m = &next;
  ASSERT_EQ(s.factorize(), 0);
  EXPECT_EQ(s.info[19], 0);
  const std::vector<double> b = ones_rhs(t.n);
  EXPECT_LT(relative_residual(next.dense(), s.solve(b), b), 1e-10);
}

TEST(SparseLdl, AStaleAnalysisInIwOfOtherTripletsIsNotReused) {
  // B holds A's entries in reverse order: the same pattern (A's order is valid for it), but
  // every value at another position. B starts with A's order and with a copy of A's IW after
  // A's factorisation (what a reused heap block can look like); reusing that analysis would
  // factorise a wrong matrix -- one that, A being strongly diagonally dominant, still
  // factorises without a rejected pivot, so nothing else would notice.
  Triplets a;
  a.n = 12;
  for (int i = 0; i < a.n; ++i) {
    a.add(i, i, 10.0 + i);
    if (i + 1 < a.n) a.add(i + 1, i, 1.0 / (i + 2.0));
    if (i + 3 < a.n) a.add(i + 3, i, -0.5 / (i + 1.0));
  }
  Triplets b = a;
  std::reverse(b.irn.begin(), b.irn.end());
  std::reverse(b.icn.begin(), b.icn.end());
  std::reverse(b.val.begin(), b.val.end());
  Ma27 fa(a), fb(b);
  ASSERT_EQ(fa.analyse(), 0);
  ASSERT_EQ(fa.factorize(), 0);
  ASSERT_EQ(fb.analyse(), 0);
  fb.ikeep = fa.ikeep;
  fb.liw = fa.liw;
  fb.iw = fa.iw;
  ASSERT_EQ(fb.factorize(), 0);
  const std::vector<double> rhs = ones_rhs(b.n);
  EXPECT_LT(relative_residual(b.dense(), fb.solve(rhs), rhs), 1e-12);
}

TEST(SparseLdl, QuasiDefiniteMatrixNeedsNoReorder) {
  const Triplets t = kkt(30, 12, 4, 1e-2, 0.0);
  Ma27 s(t);
  ASSERT_EQ(s.analyse(), 0);
  ASSERT_EQ(s.factorize(), 0);
  EXPECT_EQ(s.info[19], 0);
  EXPECT_EQ(s.info[14], 12);
}

TEST(SparseLdl, IndefiniteDiagonalGivesItsSignCount) {
  Triplets t;
  t.n = 5;
  const double d[] = {2.0, -1.0, 3.0, -4.0, -0.5};
  for (int i = 0; i < 5; ++i) t.add(i, i, d[i]);
  Ma27 s(t);
  ASSERT_EQ(s.analyse(), 0);
  ASSERT_EQ(s.factorize(), 0);
  EXPECT_EQ(s.info[14], 3);
  const std::vector<double> x = s.solve({2.0, 2.0, 3.0, 4.0, 1.0});
  EXPECT_DOUBLE_EQ(x[0], 1.0);
  EXPECT_DOUBLE_EQ(x[1], -2.0);
  EXPECT_DOUBLE_EQ(x[4], -2.0);
}

TEST(SparseLdl, DuplicatesAreSummedAndOutOfRangeEntriesIgnored) {
  Triplets t = kkt(10, 4, 5, 0.0, 0.0);
  Triplets split = t;
  // Split every value in two entries, one of them in the other triangle, and add junk.
  const size_t nz = t.val.size();
  for (size_t k = 0; k < nz; ++k) {
    split.val[k] = 0.25 * t.val[k];
    split.irn.push_back(t.icn[k]);
    split.icn.push_back(t.irn[k]);
    split.val.push_back(0.75 * t.val[k]);
  }
  split.irn.push_back(0);
  split.icn.push_back(1);
  split.val.push_back(1e30);
  split.irn.push_back(t.n + 1);
  split.icn.push_back(1);
  split.val.push_back(1e30);
  Ma27 s(split);
  EXPECT_EQ(s.analyse(), 1);  // MA27's warning for entries out of range
  EXPECT_EQ(s.info[1], 2);
  ASSERT_EQ(s.factorize(), 0);
  const std::vector<double> b = ones_rhs(t.n);
  EXPECT_LT(relative_residual(t.dense(), s.solve(b), b), 1e-10);
}

TEST(SparseLdl, TooLittleStorageAsksForMore) {
  const Triplets t = kkt(20, 8, 6, 1e-3, 0.0);
  Ma27 s(t);
  ASSERT_EQ(s.analyse(), 0);
  s.la = s.nz;  // Ipopt's smallest: room for the values only
  EXPECT_EQ(s.factorize(1), -4);
  EXPECT_GT(s.info[1], s.nz);
  s.liw = 5;
  s.iw.assign(5, 0);
  EXPECT_EQ(s.factorize(1), -3);
  EXPECT_EQ(s.factorize(), 0);  // after growing both
}

TEST(SparseLdl, SingularMatrixIsReported) {
  Triplets t = kkt(10, 4, 7, 0.0, 0.0);
  t.add(11, 11, 0.0);  // grow to n = 15: row 14 stays empty, rows 10..13 keep their J
  t.n = 15;
  Ma27 s(t);
  ASSERT_EQ(s.analyse(), 0);
  EXPECT_EQ(s.factorize(), -5);
  // Two equal constraint rows: singular however it is ordered.
  Triplets dup;
  dup.n = 4;
  dup.add(0, 0, 1.0);
  dup.add(1, 1, 1.0);
  dup.add(2, 0, 1.0);
  dup.add(2, 1, 1.0);
  dup.add(3, 0, 1.0);
  dup.add(3, 1, 1.0);
  Ma27 s2(dup);
  ASSERT_EQ(s2.analyse(), 0);
  EXPECT_EQ(s2.factorize(), -5);
}

TEST(SparseLdl, BadDimensionsAreFlagged) {
  Triplets t;
  t.n = 0;
  Ma27 s(t);
  EXPECT_EQ(s.analyse(), -1);
}

TEST(SparseLdl, ConcurrentFactorisationsDoNotInterfere) {
  std::vector<std::thread> threads;
  std::vector<double> residual(4, 1.0);
  for (int k = 0; k < 4; ++k) {
    threads.emplace_back([k, &residual] {
      double worst = 0.0;
      for (unsigned rep = 0; rep < 30; ++rep) {
        const Triplets t = kkt(60 + 5 * k, 20 + k, 100 * k + rep);
        if (inverse_condition(t.dense()) < 1e-8) continue;
        Ma27 s(t);
        if (s.analyse() != 0 || s.factorize() != 0) {
          worst = 1.0;
          break;
        }
        const std::vector<double> b = ones_rhs(t.n);
        worst = std::max(worst, relative_residual(t.dense(), s.solve(b), b));
      }
      residual[k] = worst;
    });
  }
  for (std::thread& th : threads) th.join();
  for (double r : residual) EXPECT_LT(r, 1e-10);
}

// ---- whole SOCP solves ----

struct Model {
  Case c;
  Network net;
  SocpStructure s;
  SocpStepData d;
};

Model stressed_model(double load_kw) {
  std::vector<Household> hh;
  for (Id k = 0; k < 8; ++k) {
    Household h = household(1000 + k, k % 6, load_kw + 0.3 * k, 0.2 * load_kw);
    if (k % 2 == 0) h.ev = ev(3.68, 0.1 * k);
    if (k % 3 != 2) h.pv = pv(0.5 + 0.2 * k);
    h.hp = hp(1.5, 3.0, 1.0 - 0.5 * k);
    hh.push_back(h);
  }
  Model m{make_case(small_lv_grid(), hh), {}, {}, {}};
  m.net = Network::build(m.c.network);
  m.s = build_socp_structure(m.net, m.c.households);
  const auto costs = household_costs(m.c.households, m.c.costs, m.c.step);
  m.d = build_socp_step_data(m.s, m.net, m.c, costs, effective_limits_from(m.net, m.c.limits),
                             1e5);
  return m;
}

TEST(SparseLdlSocp, MatchesMumps) {
  for (double load : {1.0, 6.0, 12.0}) {
    const Model m = stressed_model(load);
    IpoptSettings ours, mumps;
    ours.linear_solver = kLinearSolverLdl;
    mumps.linear_solver = kLinearSolverMumps;
    const SocpSolution a = solve_socp(m.s, m.d, ours);
    const SocpSolution b = solve_socp(m.s, m.d, mumps);
    ASSERT_EQ(a.status, SolveStatus::Solved) << a.message;
    ASSERT_EQ(b.status, SolveStatus::Solved) << b.message;
    EXPECT_EQ(a.linear_solver, kLinearSolverLdl);
    EXPECT_TRUE(a.message.empty()) << a.message;
    EXPECT_EQ(b.linear_solver, kLinearSolverMumps);
    EXPECT_NEAR(a.objective_eur_per_h, b.objective_eur_per_h,
                1e-6 * std::max(1.0, std::abs(b.objective_eur_per_h)))
        << "load " << load;
    EXPECT_LE(std::abs(a.iterations - b.iterations), 5)
        << "load " << load << ": " << a.iterations << " vs " << b.iterations;
  }
}

TEST(SparseLdlSocp, AnIpoptOptFileInTheWorkingDirectoryIsNotRead) {
  const Model m = stressed_model(6.0);
  const std::filesystem::path old = std::filesystem::current_path();
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("dercoord_ipopt_opt_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "ipopt.opt") << "max_iter 1\n";
  std::filesystem::current_path(dir);
  IpoptSettings ours, mumps;
  ours.linear_solver = kLinearSolverLdl;
  mumps.linear_solver = kLinearSolverMumps;
  const SocpSolution a = solve_socp(m.s, m.d, ours);
  const SocpSolution b = solve_socp(m.s, m.d, mumps);
  std::filesystem::current_path(old);
  std::filesystem::remove_all(dir);
  EXPECT_EQ(a.status, SolveStatus::Solved);
  EXPECT_EQ(b.status, SolveStatus::Solved);
}

TEST(SparseLdlSocp, AnIterationLimitIsReportedNotRetriedWithMumps) {
  const Model m = stressed_model(6.0);
  IpoptSettings ours;
  ours.linear_solver = kLinearSolverLdl;
  ours.max_iter = 2;
  const SocpSolution a = solve_socp(m.s, m.d, ours);
  EXPECT_EQ(a.status, SolveStatus::MaxIterations);
  EXPECT_EQ(a.iterations, 2);
  EXPECT_EQ(a.linear_solver, kLinearSolverLdl);
  EXPECT_TRUE(a.message.empty()) << a.message;
}

TEST(SparseLdlSocp, ConcurrentSolvesAgree) {
  const Model m = stressed_model(6.0);
  IpoptSettings ours;
  ours.linear_solver = kLinearSolverLdl;
  const SocpSolution ref = solve_socp(m.s, m.d, ours);
  ASSERT_EQ(ref.status, SolveStatus::Solved);
  std::vector<SocpSolution> out(4);
  std::vector<std::thread> threads;
  for (int k = 0; k < 4; ++k) {
    threads.emplace_back([&, k] {
      for (int rep = 0; rep < 3; ++rep) out[k] = solve_socp(m.s, m.d, ours);
    });
  }
  for (std::thread& th : threads) th.join();
  for (const SocpSolution& s : out) {
    EXPECT_EQ(s.status, SolveStatus::Solved);
    EXPECT_EQ(s.linear_solver, kLinearSolverLdl);
    EXPECT_EQ(s.iterations, ref.iterations);
    EXPECT_DOUBLE_EQ(s.objective_eur_per_h, ref.objective_eur_per_h);
  }
}

}  // namespace
}  // namespace dercoord
