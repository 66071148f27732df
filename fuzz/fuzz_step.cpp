// libFuzzer harness: JSON text -> parse_case -> run_step (power flow, Ipopt SOCP when a limit
// is violated, re-check). Only small cases are stepped: Ipopt's time grows with the network and
// the fuzzer needs many executions per second, not big grids.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>

#include "dercoord/case_io.hpp"
#include "dercoord/errors.hpp"
#include "dercoord/step.hpp"
#include "dercoord/step_io.hpp"
#include "fuzz_common.hpp"

namespace {

constexpr std::size_t kMaxNodes = 12;
constexpr std::size_t kMaxHouseholds = 12;

bool finite_setpoint(const dercoord::HouseholdSetpoint& s) {
  return std::isfinite(s.p_ev_kw) && std::isfinite(s.q_ev_kvar) && std::isfinite(s.p_pv_kw) &&
         std::isfinite(s.q_pv_kvar) && std::isfinite(s.p_hp_kw) && std::isfinite(s.q_hp_kvar);
}

void step(const std::string& text) {
  using namespace dercoord;
  const nlohmann::json j = parse_case_json(text);
  const Case c = read_case(j);
  if (c.network.nodes.size() > kMaxNodes || c.households.size() > kMaxHouseholds) return;
  const Network net = Network::build(c.network);
  StepOptions opt;
  opt.coordination = read_coordination_options(read_coordination_options_raw(j));
  // Bounded work per input: slow solves are not findings, crashes and wrong shapes are.
  opt.coordination.max_iter = std::min(opt.coordination.max_iter, 200);
  opt.coordination.max_cpu_time_s = std::min(opt.coordination.max_cpu_time_s, 2.0);
  opt.coordination.max_recheck_rounds = std::min(opt.coordination.max_recheck_rounds, 2);
  opt.coordination.print_level = 0;
  const StepResult r = run_step(net, c, opt);
  if (r.setpoints.size() != c.households.size()) fuzz::fail("one set-point per household");
  for (const HouseholdSetpoint& s : r.setpoints)
    if (!finite_setpoint(s)) fuzz::fail("non-finite set-point");
  fuzz::check_power_flow(net, r.power_flow_before);
  fuzz::check_power_flow(net, r.power_flow_after);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    step(std::string(reinterpret_cast<const char*>(data), size));
  } catch (const dercoord::Error&) {
    // Rejected with a message: the intended outcome for bad input.
  }
  return 0;
}
