#pragma once
// The one code path of a real-time step, shared by `run_step` (one-off) and `StepSession`
// (kept structure). Private to the core.
#include <functional>

#include "dercoord/lindist3flow_model.hpp"
#include "dercoord/step.hpp"

namespace dercoord::detail {

/// Gives the model structure for the case's current device layout; adds to `builds` what it
/// built. Called only when the step coordinates.
using StructureSource = std::function<const SocpStructure&(int& builds)>;

/// The step of step.hpp. `structure` null: `coordinate` builds its own (counted as one build).
/// `kept` (may be null): the session's Ipopt application, reused where it fits.
/// An unbalanced case goes to `run_step_3ph_on` (the phase-frame model built for the call).
StepResult run_step_on(const Network& net, const Case& c, const StepOptions& opt,
                       const StructureSource* structure, KeptSolver* kept = nullptr);

/// The same for the three-phase model of an unbalanced case (`coordinate_3ph`).
using Lin3StructureSource = std::function<const Lin3Structure&(int& builds)>;
StepResult run_step_3ph_on(const PhaseNetwork& pnet, const Case& c, const StepOptions& opt,
                           const Lin3StructureSource* structure);

}  // namespace dercoord::detail
