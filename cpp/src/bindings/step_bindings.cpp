// Python bindings of one operation step (`run_step`) and of the cost formulas.
// Results cross as plain dicts (households keyed by household id) with numpy arrays for the
// per-node / per-branch vectors; the C++ call runs with the GIL released.
#include <cmath>
#include <cstdint>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "case_handle.hpp"
#include "dercoord/cost_terms.hpp"
#include "dercoord/errors.hpp"
#include "dercoord/step.hpp"
#include "dercoord/step_io.hpp"
#include "step_convert.hpp"

namespace py = pybind11;
using namespace dercoord;
using bindings::CaseHandle;
using namespace dercoord::bindings;

namespace {

/// nlohmann::json -> Python objects (objects become dicts, arrays lists).
py::object to_python(const nlohmann::json& j) {
  switch (j.type()) {
    case nlohmann::json::value_t::object: {
      py::dict d;
      for (const auto& [k, v] : j.items()) d[py::str(k)] = to_python(v);
      return std::move(d);
    }
    case nlohmann::json::value_t::array: {
      py::list l;
      for (const auto& v : j) l.append(to_python(v));
      return std::move(l);
    }
    case nlohmann::json::value_t::boolean: return py::bool_(j.get<bool>());
    case nlohmann::json::value_t::number_integer: return py::int_(j.get<std::int64_t>());
    case nlohmann::json::value_t::number_unsigned: return py::int_(j.get<std::uint64_t>());
    case nlohmann::json::value_t::number_float: return py::float_(j.get<double>());
    case nlohmann::json::value_t::string: return py::str(j.get<std::string>());
    default: return py::none();
  }
}

/// The step as a dict: the JSON document's content, with household keys as ints and numpy
/// arrays for the node / branch vectors (case node order; lines then transformers).
py::dict step_dict(const CaseHandle& h, const StepResult& r) {
  py::dict d = to_python(step_result_to_json(h.net, h.case_, r));
  py::dict households;
  for (auto item : d["households"].cast<py::dict>()) {
    households[py::int_(std::stoll(py::str(item.first)))] = item.second;
  }
  d["households"] = households;
  if (h.case_.phase_model == PhaseModel::Unbalanced) {
    // (nodes, 3) and (branches, 3): phases a, b, c
    d["vm_pu_before"] = array_of(r.power_flow_before_3ph.vm_pu);
    d["vm_pu_after"] = array_of(r.power_flow_after_3ph.vm_pu);
    d["loading_percent_before"] = array_of(r.power_flow_before_3ph.loading_percent);
    d["loading_percent_after"] = array_of(r.power_flow_after_3ph.loading_percent);
  } else {
    d["vm_pu_before"] = array_of(r.power_flow_before.vm_pu);
    d["vm_pu_after"] = array_of(r.power_flow_after.vm_pu);
    d["loading_percent_before"] = array_of(r.power_flow_before.loading_percent);
    d["loading_percent_after"] = array_of(r.power_flow_after.loading_percent);
  }
  const Eigen::Index per_element = h.case_.phase_model == PhaseModel::Unbalanced ? 3 : 1;
  d["socp_vm_pu"] = array_of(r.coordination.socp_vm_pu, per_element);
  d["socp_loading_percent"] = array_of(r.coordination.socp_loading_percent, per_element);
  d["solver_point"] = solver_point_dict(r.coordination.solver_point);
  return d;
}

}  // namespace

void bind_step_session(py::module_& m);  // session_bindings.cpp
void bind_defaults(py::module_& m);      // defaults_bindings.cpp

void bind_step(py::module_& m) {
  bind_step_session(m);
  bind_defaults(m);
  m.def(
      "run_step",
      [](const CaseHandle& h, py::kwargs kwargs) {
        StepOptions opt;
        py::dict options;  // the coordination options: every keyword but warm_start
        for (const auto& [key, value] : kwargs) {
          if (py::str(key).cast<std::string>() == "warm_start") {
            opt.warm_start = warm_start_from_python(py::reinterpret_borrow<py::object>(value));
          } else {
            options[key] = value;
          }
        }
        opt.coordination = read_coordination_options(options_json(h.coordination_raw, options));
        StepResult r;
        {
          py::gil_scoped_release release;
          r = h.case_.phase_model == PhaseModel::Unbalanced ? run_step(*h.phase_net, h.case_, opt)
                                                             : run_step(h.net, h.case_, opt);
        }
        return step_dict(h, r);
      },
      py::arg("case"),
      "One operation step: power flow on the schedules; if a limit is violated, solve the "
      "coordination SOCP (Ipopt) and re-check with the power flow. Keyword options override "
      "the case's `coordination` object (tol, max_iter, max_recheck_rounds, slack_penalty, "
      "...). Returns a dict: households keyed by id (kW / kvar), before / after grid state, "
      "status, iterations, objective parts (EUR/h), rounds, timings_s, and numpy arrays "
      "vm_pu_before/after, loading_percent_before/after, socp_vm_pu, socp_loading_percent "
      "((nodes, 3) / (branches, 3) for a case with phase_model \"unbalanced\"), "
      "and solver_point (None unless the SOCP was solved). warm_start=<an earlier step's "
      "result or its solver_point> starts the solve there (result key \"warm_start\" says "
      "whether it was used).");
  m.def("cost_ev", &ev_curtailment_cost_eur_per_mwh, py::arg("soc"), py::arg("t"),
        py::arg("t_max") = StepInfo{}.t_max, py::arg("c0") = CostParams{}.c0_ev,
        "EV curtailment cost c0 (1 - SoC) / (T_max - t + 1) (EUR/MWh); SoC clipped to [0, 1], "
        "denominator at least 1.");
  m.def(
      "cost_hp",
      [](double temp_dev_degc, double band_degc, double c_min, double slope) {
        const HpRegulationCost c = hp_regulation_cost(temp_dev_degc, band_degc, c_min, slope);
        return std::make_pair(c.up_eur_per_mwh, c.dn_eur_per_mwh);
      },
      py::arg("temp_dev_degc"), py::arg("band_degc") = HeatPump{}.temp_band_degc,
      py::arg("c_min") = CostParams{}.c_hp_min, py::arg("slope") = CostParams{}.c_hp_slope,
      "HP regulation costs (up, dn) = (max(c_min, slope dT), max(c_min, -slope dT)) "
      "(EUR/MWh), dT = temp_dev / band clipped to [-1, 1].");
}
