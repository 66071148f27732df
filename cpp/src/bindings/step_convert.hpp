#pragma once
// Conversions shared by the step bindings (the one-off run_step and StepSession): keyword
// options to CoordinationOptions, solver points to and from Python, vectors to numpy arrays.
#include <cstdint>
#include <vector>

#include <nlohmann/json.hpp>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include "dercoord/ipopt_socp.hpp"
#include "dercoord/limits.hpp"
#include "dercoord/types.hpp"

namespace dercoord::bindings {

/// Keyword options over the case's `coordination` object, as read_coordination_options reads
/// them (same checks and messages).
nlohmann::json options_json(const nlohmann::json& from_case, const pybind11::dict& kwargs);

pybind11::array_t<double> array_of(const VectorXd& v);
/// A (rows, cols) array of a row-major matrix; `cols` > 1 with a vector of rows * cols values
/// reshapes it (a three-phase model's readouts, 3 k + phase).
pybind11::array_t<double> array_of(const RowMatrixXd& m);
pybind11::array_t<double> array_of(const VectorXd& v, Eigen::Index cols);
pybind11::array_t<double> array_of(const std::vector<double>& v);
pybind11::array_t<std::uint64_t> array_of(const std::vector<std::uint64_t>& v);

/// Limits as the dict Python reads (v_min_pu, v_max_pu, loading_max_percent).
pybind11::dict limits_dict(const Limits& limits);

/// A solver point as a dict of numpy arrays (None when it is empty).
pybind11::object solver_point_dict(const PrimalDualPoint& p);

/// The `warm_start` keyword: None, a step result dict (its "solver_point") or a solver point
/// dict. Throws InputError("warm_start.<key>", ...) for a malformed one.
PrimalDualPoint warm_start_from_python(const pybind11::object& value);

}  // namespace dercoord::bindings
