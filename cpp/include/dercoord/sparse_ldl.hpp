#pragma once
/// A sparse LDL' solver for Ipopt's KKT systems, behind the calling convention of HSL's MA27
/// so that Ipopt 3.11 can use it: Debian's Ipopt installs no header to plug in a linear
/// solver, but its `linear_solver ma27` calls ma27ad_/ma27bd_/ma27cd_/ma27id_, which forward
/// to whatever `LSL_setMA27` registered (HSLLoader.h). `register_sparse_ldl_with_ipopt` does
/// that once per process.
///
/// What it is: a fill-reducing CAMD ordering and SuiteSparse LDL's up-looking simplicial
/// factorisation with 1x1 pivots only (no pivoting during the factorisation). D is diagonal,
/// so INFO(15), the number of negative pivots, is the exact inertia of the factorised matrix
/// (Sylvester's law of inertia), whichever ordering is used.
///
/// Why it is robust enough for Ipopt's saddle-point matrices: an ordering that eliminates a
/// dual row (diagonal 0 or -delta_c) before its primal partners meets a zero or tiny pivot.
/// A pivot d_j is rejected when the column it divides grows, max_i |L(i,j)| > 1 / u with u =
/// CNTL(1) (Ipopt's ma27_pivtol, 1e-8, raised by Ipopt up to ma27_pivtolmax when its solves
/// are inaccurate), or when it is zero or not finite. One pass finds all rejected pivots. Then
/// the order is repaired and the factorisation repeated (at most `kMaxReorders` times a call):
/// - while the "late" CAMD constraint set is empty: the rows whose diagonal is tiny against the
///   rest of their row (the dual rows with delta_c = 0, and variables without curvature or
///   bounds at that point) form it, and CAMD orders the matrix again with them after all
///   others: a dual row then comes after its primal partners, whose updates make its pivot
///   nonzero. Unless that order leaves more than kLateSetFillLimit times the entries of L of
///   MA27AD's unconstrained order: eliminating every other row first forms J H^-1 J' on the
///   late rows, dense when the Hessian couples many variables (the three-phase model's did:
///   3.0 million entries in L for n = 7,082 on rural3, 100 times the unconstrained order).
///   Then each late row is paired with a neighbour that is not late (a maximum matching,
///   strongest |entry| first), CAMD orders the graph of the pairs, and each pair is expanded
///   partner first, so that the late row's pivot gets its partner's update ("paired order",
///   38,509 entries there); pivots that still cancel are moved as below, up to
///   kMaxPairedReorders times a call;
/// - otherwise each rejected pivot moves to just after its strongest later neighbour (the
///   largest |entry| among the rows ordered after it: a slack with a tiny barrier term after
///   its dual row, a free variable that lost its curvature after a constraint row in which it
///   has a fixed coefficient), a local change that keeps the fill low (putting such variables
///   into the late set as well left them before their rows there and 9 % more entries in L).
/// Order and late set stay in IKEEP, so later factorisations of the same structure start from
/// the repaired order. If nothing changes the order any more, MA27BD reports the matrix
/// singular (INFO(1) = -5) and Ipopt perturbs it (delta_w, delta_c) and factorises again --
/// unless one of the orders tried failed only the threshold 1 / u, with every pivot nonzero
/// and every |L(i,j)| within kMaxPivotGrowth: then that factor is returned (INFO(19) counts
/// its pivots past 1 / u). Ipopt raises u when its iterative refinement stalls, late on the
/// barrier path, where entries of L legitimately pass 1e9; MA27 too keeps the best pivot it
/// has, and calling such a matrix singular sent Ipopt into its emergency mode.
/// The first MA27BD after MA27AD marks the tiny diagonals of its values late before it
/// factorises (the values are not known to MA27AD), which saves the factorisation that would
/// find them.
///
/// Work kept between calls, in the caller's arrays (so no state of its own): MA27BD stores its
/// symbolic analysis (the permuted pattern, the elimination tree, the column pointers and the
/// rows of L) in IW next to the factor, with a fingerprint of the pattern and the order. The next MA27BD
/// with the same pattern and order (every Ipopt iteration) only gathers the values and runs
/// the numeric factorisation; an IW the caller reallocated, or a new order, is analysed
/// again.
///
/// The MA27 contract kept (Ipopt's Ma27TSolverInterface relies on each point):
/// - input: N, NZ and 1-based triplets IRN/ICN of one triangle; duplicates are summed, entries
///   out of range are ignored (MA27AD reports their number: INFO(1) = 1, INFO(2) = count);
/// - MA27AD: INFO(5) / INFO(6) give the minimum LA / LIW for MA27BD; IKEEP (3N) and NSTEPS
///   are the only outputs MA27BD reads (MA27AD's IW is scratch; between MA27BD calls IW may be
///   reallocated by the caller, which only costs the stored analysis); IFLAG is ignored (the
///   pivot order is always computed);
/// - MA27BD: A(1..NZ) holds the values on entry; the whole factor is left in A and IW, which
///   is all MA27CD gets. INFO(1) = -3 / -4 with INFO(2) the LIW / LA needed when they are too
///   small (Ipopt grows them and calls again); -5 for a singular matrix; INFO(15) negative
///   pivots; INFO(9) entries of L; INFO(19) and INFO(20) (unused by MA27) the pivots kept
///   past 1 / u (see above) and the reorderings this call made (the first call's marking of
///   tiny diagonals included); MAXFRT = N (the length of MA27CD's W); IW1 is not used;
/// - MA27CD: solves in place in RHS; W must hold MAXFRT doubles.
/// ICNTL and all other CNTL entries are ignored; nothing is printed.
///
/// No global state: every call works only in its arguments and local vectors, so solves of
/// different matrices may run concurrently (the registration itself is a std::call_once).
namespace dercoord {

/// Storage layout version written into IW by MA27BD and checked by MA27CD.
inline constexpr int kSparseLdlMagic = 0x4c444c32;  // "LDL2": with the rows of L
/// Reorderings tried by one MA27BD call before it reports the matrix singular.
inline constexpr int kMaxReorders = 4;
/// The same for the paired order (kLateSetFillLimit): on the three-phase model of rural3 the
/// first factorisation needs 4 (winter) and 5 (summer) moves of rejected pivots, one at a time
/// at the end.
inline constexpr int kMaxPairedReorders = 16;
/// A late set whose CAMD order leaves more than this many times the entries of L of MA27AD's
/// order (no late set) gives way to the paired order (see above), if that one has fewer. The
/// balanced model's late sets leave 1.7-1.9 times as many (first factorisations of the 15
/// coordinated SimBench snapshots), so it keeps them; the three-phase model's 100 times.
inline constexpr long long kLateSetFillLimit = 4;
/// Largest |L(i,j)| a factor may have when no order meets the threshold 1 / u asked for: such
/// a factor is returned (INFO(19) counts the pivots past 1 / u) instead of "singular".
inline constexpr double kMaxPivotGrowth = 1e12;

namespace sparse_ldl {

void ma27id(int* icntl, double* cntl);
void ma27ad(int* n, int* nz, const int* irn, const int* icn, int* iw, int* liw, int* ikeep,
            int* iw1, int* nsteps, int* iflag, int* icntl, double* cntl, int* info,
            double* ops);
void ma27bd(int* n, int* nz, const int* irn, const int* icn, double* a, int* la, int* iw,
            int* liw, int* ikeep, int* nsteps, int* maxfrt, int* iw1, int* icntl, double* cntl,
            int* info);
void ma27cd(int* n, double* a, int* la, int* iw, int* liw, double* w, int* maxfrt, double* rhs,
            int* iw1, int* nsteps, int* icntl, double* cntl);

}  // namespace sparse_ldl

/// Make Ipopt's `linear_solver ma27` use the solver above (idempotent, thread-safe).
void register_sparse_ldl_with_ipopt();

}  // namespace dercoord
