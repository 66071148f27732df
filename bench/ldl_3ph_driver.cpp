// The three-phase (LinDist3Flow) model of a case solved by Ipopt with dercoord's LDL' and with
// MUMPS: iterations, solve time, time per iteration and objective for each, and for the LDL'
// what its MA27BD calls did (factorisations, reorderings, entries of L, rows in CAMD's late
// set, time inside MA27BD). Not part of the CMake build; compiled by hand against a build's
// static library (bench/ldl_3ph_build.sh).
// Usage: ldl_3ph case.json [repeat] [print_level]
// LDL_TRACE=1: one line per MA27BD call; LDL_DUMP=dir: each matrix MA27BD gets (n, nz, u,
// then the 1-based triplets and values) to dir/m<k>.bin.
// The times are wall clock: on a loaded machine compare the two solvers of one run.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "HSLLoader.h"
#include "dercoord/case_io.hpp"
#include "dercoord/cost_terms.hpp"
#include "dercoord/ipopt_socp.hpp"
#include "dercoord/lindist3flow_model.hpp"
#include "dercoord/sparse_ldl.hpp"

namespace {

namespace ldl = dercoord::sparse_ldl;
using Clock = std::chrono::steady_clock;

struct Ma27Stats {
  long calls = 0, reorders = 0, calls_with_reorder = 0, singular = 0, unstable = 0;
  long long lnz_first = -1, lnz_last = 0, lnz_max = 0;
  int late_max = 0, n = 0;
  double seconds = 0.0;
} g_stats;

void wrapped_ma27bd(int* n, int* nz, const int* irn, const int* icn, double* a, int* la,
                    int* iw, int* liw, int* ikeep, int* nsteps, int* maxfrt, int* iw1,
                    int* icntl, double* cntl, int* info) {
  static const char* dump_dir = std::getenv("LDL_DUMP");  // write each matrix there
  static const bool trace = std::getenv("LDL_TRACE") != nullptr;  // one line per call
  static int dumped = 0;
  if (dump_dir != nullptr) {
    const std::string path = std::string(dump_dir) + "/m" + std::to_string(dumped++) + ".bin";
    if (FILE* f = std::fopen(path.c_str(), "wb")) {
      std::fwrite(n, sizeof(int), 1, f);
      std::fwrite(nz, sizeof(int), 1, f);
      std::fwrite(cntl, sizeof(double), 1, f);
      std::fwrite(irn, sizeof(int), static_cast<size_t>(*nz), f);
      std::fwrite(icn, sizeof(int), static_cast<size_t>(*nz), f);
      std::fwrite(a, sizeof(double), static_cast<size_t>(*nz), f);
      std::fclose(f);
    }
  }
  const auto t0 = Clock::now();
  ldl::ma27bd(n, nz, irn, icn, a, la, iw, liw, ikeep, nsteps, maxfrt, iw1, icntl, cntl, info);
  const double dt = std::chrono::duration<double>(Clock::now() - t0).count();
  g_stats.seconds += dt;
  if (trace) {
    int late = 0;
    for (int i = 0; i < *n; ++i) late += ikeep[*n + i] != 0;
    std::printf("  ma27bd info1 %d info2 %d u %.0e lnz %d reorders %d unstable %d late %d "
                "%.1f ms\n", info[0], info[1], cntl[0], info[8], info[19], info[18], late,
                1e3 * dt);
  }
  if (info[0] == -3 || info[0] == -4) return;  // storage: Ipopt calls again
  ++g_stats.calls;
  g_stats.n = *n;
  g_stats.reorders += info[19];
  if (info[19] > 0) ++g_stats.calls_with_reorder;
  if (info[0] == -5) ++g_stats.singular;
  if (info[18] > 0) ++g_stats.unstable;
  if (info[0] >= 0) {
    if (g_stats.lnz_first < 0) g_stats.lnz_first = info[8];
    g_stats.lnz_last = info[8];
    g_stats.lnz_max = std::max<long long>(g_stats.lnz_max, info[8]);
  }
  int late = 0;
  for (int i = 0; i < *n; ++i) late += ikeep[*n + i] != 0;
  g_stats.late_max = std::max(g_stats.late_max, late);
}

struct Run {
  dercoord::SocpSolution sol;
  double seconds = 0.0;
};

Run solve(const dercoord::Case& c, const std::string& linear_solver, int print_level) {
  using namespace dercoord;
  const Network net = Network::build(c.network);
  const PhaseNetwork pnet(net);
  const Lin3Structure s = build_lin3_structure(pnet, c);
  const auto costs = household_costs(c.households, c.costs, c.step);
  const QcqpStepData d =
      build_lin3_step_data(s, pnet, c, costs, lin3_limits_from(pnet, c.limits), 1e5);
  IpoptSettings st;
  st.tol = 1e-10;
  st.linear_solver = linear_solver;
  st.print_level = print_level;
  Run r;
  const auto t0 = Clock::now();
  r.sol = solve_socp(s, d, st);
  r.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s case.json [repeat] [print_level]\n", argv[0]);
    return 2;
  }
  const int repeat = argc > 2 ? std::atoi(argv[2]) : 3;
  const int print_level = argc > 3 ? std::atoi(argv[3]) : 0;
  const dercoord::Case c = dercoord::read_case_file(argv[1]);
  // The solver's own registration first (call_once), then the counting wrapper over it.
  dercoord::register_sparse_ldl_with_ipopt();
  LSL_setMA27(&ldl::ma27ad, &wrapped_ma27bd, &ldl::ma27cd, &ldl::ma27id);
  for (const char* ls : {"ldl", "mumps"}) {
    std::vector<double> times;
    Run r;
    Ma27Stats stats;
    for (int k = 0; k < repeat; ++k) {
      g_stats = Ma27Stats{};
      r = solve(c, ls, print_level);
      times.push_back(r.seconds);
      stats = g_stats;
    }
    std::sort(times.begin(), times.end());
    const double med = times[times.size() / 2];
    std::printf("%-5s status %s (%s) iterations %d objective %.12g solve %.1f ms (median of %d)"
                " %.2f ms/iteration\n",
                ls, dercoord::to_string(r.sol.status).c_str(), r.sol.linear_solver.c_str(),
                r.sol.iterations, r.sol.objective_eur_per_h, 1e3 * med, repeat,
                1e3 * med / std::max(1, r.sol.iterations));
    if (std::string(ls) == "ldl") {
      std::printf("      MA27BD: n %d, %ld calls, %ld reorders in %ld calls, %ld singular, %ld "
                  "unstable kept; entries of L first %lld last %lld max %lld; late set max %d;"
                  " %.1f ms inside MA27BD\n",
                  stats.n, stats.calls, stats.reorders, stats.calls_with_reorder,
                  stats.singular, stats.unstable, stats.lnz_first, stats.lnz_last,
                  stats.lnz_max, stats.late_max, 1e3 * stats.seconds);
    }
  }
  return 0;
}
