#pragma once
/// Voltage and loading limits, and the check that lists every violation of a power-flow result.
#include <optional>
#include <string>
#include <vector>

#include "dercoord/power_flow.hpp"

namespace dercoord {

struct Limits {
  double v_min_pu = 0.9;               ///< lower voltage limit (pu), applies to every non-slack node
  double v_max_pu = 1.1;               ///< upper voltage limit (pu)
  double loading_max_percent = 100.0;  ///< branch loading limit (% of rating)
  /// Voltage unbalance factor limit |V2| / |V1| per node (%), > 0; absent: no limit. Only the
  /// unbalanced power flow checks it.
  std::optional<double> vuf_max_percent;
};

/// Throws InputError(path_prefix + ".v_min_pu", ...) etc. when the limits are not usable.
void validate_limits(const Limits& limits, const std::string& path_prefix = "limits");

/// Unbalance (a node's voltage unbalance factor above `vuf_max_percent`) only comes from the
/// unbalanced power flow.
enum class ViolationKind : std::uint8_t { UnderVoltage = 0, OverVoltage = 1, Overloading = 2, Unbalance = 3 };
std::string to_string(ViolationKind k);

struct Violation {
  ViolationKind kind = ViolationKind::UnderVoltage;
  Index element = 0;  ///< node position (voltage) or branch position, lines then transformers
  Id id = 0;          ///< the element's user id
  double value = 0.0; ///< vm_pu or loading_percent
  double limit = 0.0; ///< the limit it violates, same unit
  /// Phase of an unbalanced result: 0, 1, 2 = a, b, c (the phase's voltage, the conductor's
  /// loading); -1 for balanced results and for unbalance (a node property).
  int phase = -1;
  double excess() const noexcept { return value > limit ? value - limit : limit - value; }
};

/// Every violation of `pf` (which must be converged) against `limits`; the slack node is skipped.
std::vector<Violation> check_limits(const Network& net, const PowerFlowResult& pf,
                                    const Limits& limits);

}  // namespace dercoord
