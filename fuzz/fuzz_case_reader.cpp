// libFuzzer harness: JSON text -> parse_case -> Network::build -> power flow at the schedules;
// the same text as a solver point file (dercoord_cli --warm-start). Bad input must end in a
// dercoord::Error; anything else (another exception, a sanitizer report, a converged result
// with non-finite numbers) is a finding.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "dercoord/case.hpp"
#include "dercoord/case_io.hpp"
#include "dercoord/errors.hpp"
#include "dercoord/step_io.hpp"
#include "fuzz_common.hpp"

namespace {

void read_build_solve(const std::string& text) {
  using namespace dercoord;
  const Case c = parse_case(text);
  const Network net = Network::build(c.network);
  std::vector<HouseholdSetpoint> schedules;
  schedules.reserve(c.households.size());
  for (const Household& h : c.households) schedules.push_back(scheduled_setpoint(h));
  VectorXd p_kw, q_kvar;
  node_injections(net, c.households, schedules, p_kw, q_kvar);
  PowerFlowOptions opt = c.power_flow;
  // The case may ask for 2^31 sweeps; a slow input is not a finding, so cap the work.
  opt.max_iter = std::min(opt.max_iter, 200);
  fuzz::check_power_flow(net, solve_power_flow(net, p_kw, q_kvar, opt));
}

void read_solver_point(const std::string& text) {
  const dercoord::PrimalDualPoint p =
      dercoord::solver_point_from_json(dercoord::parse_case_json(text));
  for (double v : p.x)
    if (!std::isfinite(v)) dercoord::fuzz::fail("a non-finite number passed the solver point reader");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    read_build_solve(text);
  } catch (const dercoord::Error&) {
    // Rejected with a message: the intended outcome for bad input.
  }
  try {
    read_solver_point(text);
  } catch (const dercoord::Error&) {
  }
  return 0;
}
