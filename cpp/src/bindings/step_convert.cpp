#include "step_convert.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "dercoord/errors.hpp"
#include "dercoord/step_io.hpp"

namespace py = pybind11;

namespace dercoord::bindings {

namespace {

template <class T>
py::array_t<T> vector_array(const std::vector<T>& v) {
  py::array_t<T> a(static_cast<py::ssize_t>(v.size()));
  std::copy(v.begin(), v.end(), a.mutable_data());
  return a;
}

std::vector<std::uint64_t> key_vector(const py::dict& d, const char* key) {
  const std::string path = std::string("warm_start.") + key;
  if (!d.contains(key)) throw InputError(path, "missing");
  py::array a = py::array::ensure(d[key]);
  if (!a || a.ndim() != 1 || a.dtype().kind() != 'u' || a.itemsize() != 8) {
    throw InputError(path, "must be a 1-D array of uint64 keys (as step results carry it)");
  }
  auto typed = a.cast<py::array_t<std::uint64_t, py::array::c_style | py::array::forcecast>>();
  return {typed.data(), typed.data() + typed.size()};
}

std::vector<double> finite_vector(const py::dict& d, const char* key) {
  const std::string path = std::string("warm_start.") + key;
  if (!d.contains(key)) throw InputError(path, "missing");
  py::array_t<double, py::array::c_style | py::array::forcecast> a;
  try {
    a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(d[key]);
  } catch (const py::error_already_set&) {
    throw InputError(path, "must be a 1-D array of numbers");
  }
  if (!a || a.ndim() != 1) throw InputError(path, "must be a 1-D array of numbers");
  std::vector<double> out(a.data(), a.data() + a.size());
  for (std::size_t k = 0; k < out.size(); ++k) {
    if (!std::isfinite(out[k])) throw InputError(path + "[" + std::to_string(k) + "]", "must be finite");
  }
  return out;
}

}  // namespace

/// Keyword options -> the JSON object read_coordination_options parses (same checks and
/// messages as the case's "coordination" object).
nlohmann::json options_json(const nlohmann::json& from_case, const py::dict& kwargs) {
  nlohmann::json o = from_case.is_object() ? from_case : nlohmann::json::object();
  for (const auto& [key, value] : kwargs) {
    const std::string k = py::str(key);
    if (py::isinstance<py::bool_>(value)) {  // e.g. reduce_chains; number options refuse it
      o[k] = value.cast<bool>();
    } else if (py::isinstance<py::int_>(value)) {
      o[k] = value.cast<std::int64_t>();
    } else if (py::isinstance<py::float_>(value)) {
      o[k] = value.cast<double>();
    } else if (py::isinstance<py::str>(value)) {  // e.g. linear_solver; its reader checks it
      o[k] = value.cast<std::string>();
    } else {
      throw InputError("coordination." + k, "must be a number or a string");
    }
  }
  return o;
}

py::array_t<double> array_of(const VectorXd& v) {
  py::array_t<double> a(v.size());
  std::copy(v.data(), v.data() + v.size(), a.mutable_data());
  return a;
}

py::array_t<double> array_of(const std::vector<double>& v) { return vector_array(v); }

py::array_t<double> array_of(const RowMatrixXd& m) {
  py::array_t<double> a({m.rows(), m.cols()});
  std::copy(m.data(), m.data() + m.size(), a.mutable_data());
  return a;
}

py::array_t<double> array_of(const VectorXd& v, Eigen::Index cols) {
  if (cols <= 1) return array_of(v);
  py::array_t<double> a({v.size() / cols, cols});
  std::copy(v.data(), v.data() + v.size(), a.mutable_data());
  return a;
}

py::array_t<std::uint64_t> array_of(const std::vector<std::uint64_t>& v) {
  return vector_array(v);
}

/// CoordinationResult::solver_point as a dict of numpy arrays (None when there is none).
py::object solver_point_dict(const PrimalDualPoint& p) {
  if (p.empty()) return py::none();
  py::dict d;
  d["format"] = kSolverPointFormat;
  d["layout"] = py::int_(p.layout);
  d["grid"] = py::int_(p.grid);
  d["x"] = array_of(p.x);
  d["z_lo"] = array_of(p.z_lo);
  d["z_hi"] = array_of(p.z_hi);
  d["lambda"] = array_of(p.lambda);
  d["var_keys"] = array_of(p.var_keys);
  d["row_keys"] = array_of(p.row_keys);
  return std::move(d);
}

/// The `warm_start` keyword: None, a step result (its "solver_point" is used) or a solver
/// point dict as step results carry it.
PrimalDualPoint warm_start_from_python(const py::object& value) {
  PrimalDualPoint p;
  if (value.is_none()) return p;
  if (!py::isinstance<py::dict>(value)) {
    throw InputError("warm_start", "must be None, a step result or its \"solver_point\" dict");
  }
  py::dict d = value.cast<py::dict>();
  if (d.contains("solver_point")) return warm_start_from_python(d["solver_point"]);
  for (const auto& item : d) {
    const std::string key = py::str(item.first);
    if (!is_solver_point_key(key)) throw InputError("warm_start." + key, "unknown field");
  }
  if (!d.contains("format") || py::str(d["format"]).cast<std::string>() != kSolverPointFormat) {
    throw InputError("warm_start.format", std::string("must be \"") + kSolverPointFormat + "\"");
  }
  for (const char* key : {"layout", "grid"}) {
    const std::string path = std::string("warm_start.") + key;
    if (!d.contains(key)) throw InputError(path, "missing");
    try {
      (std::string(key) == "layout" ? p.layout : p.grid) = d[key].cast<std::uint64_t>();
    } catch (const py::cast_error&) {
      throw InputError(path, "must be a non-negative integer");
    }
  }
  p.x = finite_vector(d, "x");
  p.z_lo = finite_vector(d, "z_lo");
  p.z_hi = finite_vector(d, "z_hi");
  p.lambda = finite_vector(d, "lambda");
  p.var_keys = key_vector(d, "var_keys");
  p.row_keys = key_vector(d, "row_keys");
  check_solver_point(p, "warm_start");
  return p;
}

}  // namespace dercoord::bindings
