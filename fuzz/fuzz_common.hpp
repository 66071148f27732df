#pragma once
// Shared by the libFuzzer harnesses: the oracle for "never a silently wrong answer".
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "dercoord/power_flow.hpp"
#include "dercoord/power_flow_3ph.hpp"

namespace dercoord::fuzz {

/// Crash on purpose (so libFuzzer saves the input) with the reason on stderr.
[[noreturn]] inline void fail(const char* what) {
  std::fprintf(stderr, "dercoord fuzz oracle: %s\n", what);
  std::abort();
}

/// A power flow that says "converged" must hold finite numbers of the right sizes.
inline void check_power_flow(const Network& net, const PowerFlowResult& pf) {
  if (!pf.converged()) return;
  if (pf.vm_pu.size() != net.n_nodes() || pf.loading_percent.size() != net.n_branches())
    fail("converged result with wrongly sized arrays");
  if (!pf.vm_pu.allFinite() || !pf.va_deg.allFinite() || !pf.loading_percent.allFinite() ||
      !std::isfinite(pf.losses_kw))
    fail("converged result with non-finite numbers");
  if ((pf.vm_pu.array() <= 0.0).any()) fail("converged result with a voltage <= 0");
}

inline void check_power_flow_3ph(const Network& net, const PowerFlowResult3& pf) {
  if (!pf.converged()) return;
  if (pf.vm_pu.rows() != net.n_nodes() || pf.vm_pu.cols() != 3 ||
      pf.loading_percent.rows() != net.n_branches())
    fail("converged unbalanced result with wrongly sized arrays");
  if (!pf.vm_pu.allFinite() || !pf.va_deg.allFinite() || !pf.loading_percent.allFinite() ||
      !pf.vuf_percent.allFinite() || !std::isfinite(pf.losses_kw))
    fail("converged unbalanced result with non-finite numbers");
  if ((pf.vm_pu.array() <= 0.0).any()) fail("converged unbalanced result with a voltage <= 0");
}

}  // namespace dercoord::fuzz
