#pragma once
// The unbalanced power flow on CaseHandle (phase_bindings.cpp).
#include <pybind11/pybind11.h>

#include "case_handle.hpp"
#include "dercoord/power_flow.hpp"

namespace dercoord::bindings {

/// The case's power-flow options with the call's overrides (module.cpp); None keeps the case's.
PowerFlowOptions pf_options(const CaseHandle& h, pybind11::object tol_pu, pybind11::object max_iter,
                            pybind11::object method, pybind11::object verify);

/// CaseHandle.phase_model, scheduled_injections_3ph, power_flow_3ph, power_flow_3ph_batch and
/// their result classes.
void bind_phase_methods(pybind11::module_& m, pybind11::class_<CaseHandle>& h);

}  // namespace dercoord::bindings
