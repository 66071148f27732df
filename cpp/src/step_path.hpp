#pragma once
// The one code path of a real-time step, shared by `run_step` (one-off) and `StepSession`
// (kept structure). Private to the core.
#include <functional>

#include "dercoord/step.hpp"

namespace dercoord::detail {

/// Gives the model structure for the case's current device layout; adds to `builds` what it
/// built. Called only when the step coordinates.
using StructureSource = std::function<const SocpStructure&(int& builds)>;

/// The step of step.hpp. `structure` null: `coordinate` builds its own (counted as one build).
StepResult run_step_on(const Network& net, const Case& c, const StepOptions& opt,
                       const StructureSource* structure);

}  // namespace dercoord::detail
