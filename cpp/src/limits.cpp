#include "dercoord/limits.hpp"

#include <cmath>

#include "dercoord/errors.hpp"

namespace dercoord {

void validate_limits(const Limits& l, const std::string& prefix) {
  if (!std::isfinite(l.v_min_pu) || l.v_min_pu <= 0.0)
    throw InputError(prefix + ".v_min_pu", "must be finite and > 0");
  if (!std::isfinite(l.v_max_pu)) throw InputError(prefix + ".v_max_pu", "must be finite");
  if (l.v_min_pu >= l.v_max_pu)
    throw InputError(prefix + ".v_min_pu", "must be < v_max_pu (" + std::to_string(l.v_min_pu) +
                                               " >= " + std::to_string(l.v_max_pu) + ")");
  if (!std::isfinite(l.loading_max_percent) || l.loading_max_percent <= 0.0)
    throw InputError(prefix + ".loading_max_percent", "must be finite and > 0");
}

std::string to_string(ViolationKind k) {
  switch (k) {
    case ViolationKind::UnderVoltage: return "under_voltage";
    case ViolationKind::OverVoltage: return "over_voltage";
    case ViolationKind::Overloading: return "overloading";
    case ViolationKind::Unbalance: return "unbalance";
  }
  return "unknown";
}

std::vector<Violation> check_limits(const Network& net, const PowerFlowResult& pf,
                                    const Limits& limits) {
  if (!pf.converged())
    throw Error("check_limits: the power flow did not converge (" + to_string(pf.status) +
                "); its numbers are not a result");
  std::vector<Violation> out;
  const NetworkData& d = net.data();
  const Index slack = net.order()[0];
  for (Index i = 0; i < net.n_nodes(); ++i) {
    if (i == slack) continue;
    const double vm = pf.vm_pu[i];
    if (vm < limits.v_min_pu)
      out.push_back({ViolationKind::UnderVoltage, i, d.nodes[i].id, vm, limits.v_min_pu});
    else if (vm > limits.v_max_pu)
      out.push_back({ViolationKind::OverVoltage, i, d.nodes[i].id, vm, limits.v_max_pu});
  }
  const Index n_lines = net.n_lines();
  for (Index e = 0; e < net.n_branches(); ++e) {
    const double loading = pf.loading_percent[e];
    if (loading <= limits.loading_max_percent) continue;
    const Id id = e < n_lines ? d.lines[e].id : d.transformers[e - n_lines].id;
    out.push_back({ViolationKind::Overloading, e, id, loading, limits.loading_max_percent});
  }
  return out;
}

}  // namespace dercoord
