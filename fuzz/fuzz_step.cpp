// libFuzzer harness: JSON text -> parse_case -> run_step (power flow, Ipopt SOCP when a limit
// is violated -- the three-phase model for an unbalanced case --, re-check), then the same step warm-started from its own solver point with some
// entries overwritten by bytes of the input (a stale or damaged point must never crash or
// change the answer's shape). Only small cases are stepped: Ipopt's time grows with the
// network and the fuzzer needs many executions per second, not big grids.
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

void check_step(const dercoord::Network& net, const dercoord::Case& c,
                const dercoord::StepResult& r) {
  using namespace dercoord;
  if (r.setpoints.size() != c.households.size()) fuzz::fail("one set-point per household");
  for (const HouseholdSetpoint& s : r.setpoints)
    if (!finite_setpoint(s)) fuzz::fail("non-finite set-point");
  fuzz::check_power_flow(net, r.power_flow_before);
  fuzz::check_power_flow(net, r.power_flow_after);
  fuzz::check_power_flow_3ph(net, r.power_flow_before_3ph);
  fuzz::check_power_flow_3ph(net, r.power_flow_after_3ph);
  // A step runs one phase model's power flows: the other pair stays empty.
  const bool unbalanced = c.phase_model == PhaseModel::Unbalanced;
  const PowerFlowResult& other = r.power_flow_before;
  if (unbalanced ? other.vm_pu.size() != 0 || r.power_flow_after.vm_pu.size() != 0
                 : r.power_flow_before_3ph.vm_pu.size() != 0 || r.power_flow_after_3ph.vm_pu.size() != 0)
    fuzz::fail("the step ran the other phase model's power flow");
  if (r.feasible != r.after_unmet.empty()) fuzz::fail("feasible while limits are unmet");
}

/// The point with every k-th entry replaced by a value made of the input's bytes.
dercoord::PrimalDualPoint damaged(dercoord::PrimalDualPoint p, const std::string& text) {
  if (text.empty()) return p;
  for (std::size_t k = 0; k < p.x.size(); k += 1 + static_cast<unsigned char>(text[k % text.size()]) % 7) {
    const double v = static_cast<signed char>(text[(3 * k) % text.size()]) * 0.37;
    p.x[k] = v;
    p.z_lo[k] = std::abs(v);
  }
  return p;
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
  check_step(net, c, r);
  if (r.coordination.solver_point.empty()) return;
  opt.warm_start = damaged(r.coordination.solver_point, text);
  const StepResult warm = run_step(net, c, opt);
  check_step(net, c, warm);
  if (warm.coordinated != r.coordinated) fuzz::fail("a warm start changed whether to coordinate");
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
