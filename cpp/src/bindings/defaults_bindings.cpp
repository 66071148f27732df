// `_core.defaults()`: every default the case format and the coordination take, read by the
// Python driver (study files, KPIs, cost helpers) instead of copies of the numbers.
#include <pybind11/pybind11.h>

#include "dercoord/case.hpp"
#include "dercoord/coordination.hpp"
#include "step_convert.hpp"

namespace py = pybind11;
using namespace dercoord;

namespace dercoord::bindings {

py::dict limits_dict(const Limits& l) {
  py::dict d;
  d["v_min_pu"] = l.v_min_pu;
  d["v_max_pu"] = l.v_max_pu;
  d["loading_max_percent"] = l.loading_max_percent;
  // Only when set: an absent limit is no limit, and a case without it reads as it always did.
  if (l.vuf_max_percent) d["vuf_max_percent"] = *l.vuf_max_percent;
  return d;
}

}  // namespace dercoord::bindings

namespace {

py::dict coordination_defaults() {
  const CoordinationOptions o;
  py::dict d;
  d["tol"] = o.tol;
  d["max_iter"] = o.max_iter;
  d["max_cpu_time_s"] = o.max_cpu_time_s;
  d["max_recheck_rounds"] = o.max_recheck_rounds;
  d["slack_penalty"] = o.slack_penalty;
  d["recheck_tol_vm_pu"] = o.recheck_tol_vm_pu;
  d["recheck_tol_loading_percent"] = o.recheck_tol_loading_percent;
  d["tighten_margin_vm_pu"] = o.tighten_margin_vm_pu;
  d["tighten_margin_loading_percent"] = o.tighten_margin_loading_percent;
  d["unmet_slack_tol"] = o.unmet_slack_tol;
  d["gap_tol_relative"] = o.gap_tol_relative;
  d["gap_loss_cost_factor"] = o.gap_loss_cost_factor;
  d["print_level"] = o.print_level;
  d["linear_solver"] = o.linear_solver;
  d["warm_start_bound_push"] = o.warm_start_bound_push;
  d["reduce_chains"] = o.reduce_chains;
  d["linear_bias_correction"] = o.linear_bias_correction;
  d["recheck_warm_start_bound_push"] = o.recheck_warm_start_bound_push;
  d["cone_form"] = cone_form_name(o.cone_form);
  d["mehrotra"] = o.mehrotra;
  return d;
}

py::dict cost_defaults() {
  const CostParams c;
  py::dict d;
  d["c_loss"] = c.c_loss;
  d["c_pv"] = c.c_pv;
  d["c0_ev"] = c.c0_ev;
  d["c_hp_min"] = c.c_hp_min;
  d["c_hp_slope"] = c.c_hp_slope;
  return d;
}

py::dict heat_pump_defaults() {
  const HeatPump hp;
  py::dict d;
  d["pf"] = hp.pf;
  d["temp_band_degc"] = hp.temp_band_degc;
  return d;
}

}  // namespace

void bind_defaults(py::module_& m) {
  m.def("defaults", [] {
    py::dict d;
    d["coordination"] = coordination_defaults();
    d["costs"] = cost_defaults();
    d["limits"] = bindings::limits_dict(Limits{});
    d["step"] = py::dict(py::arg("t_max") = StepInfo{}.t_max);
    d["heat_pump"] = heat_pump_defaults();
    return d;
  }, "Every default of the case format and the coordination options: {'coordination', "
     "'costs' (EUR/MWh), 'limits' (pu, %), 'step' (t_max), 'heat_pump' (pf, tank band degC)}.");
}
