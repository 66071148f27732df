// CaseHandle's unbalanced power flow: (nodes, 3) and (steps, nodes, 3) numpy arrays in,
// read-only views of the result out, the GIL released around every solve.
#include "phase_bindings.hpp"

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <optional>
#include <string>
#include <vector>

#include "dercoord/errors.hpp"
#include "dercoord/power_flow_3ph.hpp"
#include "dercoord/result_json.hpp"

namespace py = pybind11;

namespace dercoord::bindings {
namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

/// One violation as Python sees it: phase None for unbalance.
struct ViolationRow {
  std::string kind, element;
  Id id;
  std::optional<std::string> phase;
  double value, limit;
};

struct PyPowerFlowResult3 {
  PowerFlowResult3 pf;
  Index n_lines = 0, n_transformers = 0;
  std::vector<ViolationRow> violations;
};

struct PyPowerFlowBatchResult3 {
  PowerFlowBatchResult3 pf;
  Index n_nodes = 0, n_lines = 0, n_transformers = 0;
};

/// A read-only numpy view of `count` rows of `width` doubles starting at `data` (no copy):
/// `shape` and `strides` in elements, owned by `owner`.
py::array_t<double> view(const double* data, std::vector<py::ssize_t> shape,
                         std::vector<py::ssize_t> strides, py::handle owner) {
  for (py::ssize_t& s : strides) s *= static_cast<py::ssize_t>(sizeof(double));
  py::array_t<double> a(shape, strides, data, owner);
  py::detail::array_proxy(a.ptr())->flags &= ~py::detail::npy_api::NPY_ARRAY_WRITEABLE_;
  return a;
}

/// `rows` rows of a branches x 3 (or nodes x 3) row-major matrix from row `first`.
py::array_t<double> rows_view(const RowMatrixXd& m, Index first, Index rows, py::handle owner) {
  return view(m.data() + 3 * first, {rows, 3}, {3, 1}, owner);
}

/// Steps x (elements * 3) as (steps, count, 3) from element `first`.
py::array_t<double> steps_view(const RowMatrixXd& m, Index first, Index count, py::handle owner) {
  return view(m.data() + 3 * first, {static_cast<py::ssize_t>(m.rows()), count, 3},
              {static_cast<py::ssize_t>(m.cols()), 3, 1}, owner);
}

/// A float64 array of exactly `shape`, else InputError naming `name` and the shape wanted.
Array shaped(const py::object& v, const char* name, const std::vector<py::ssize_t>& shape,
             const std::string& wanted) {
  Array a;
  try {
    a = Array::ensure(v);
  } catch (const py::error_already_set&) {
  }
  if (!a) throw InputError(name, "must be an array of numbers of shape " + wanted);
  bool ok = a.ndim() == static_cast<py::ssize_t>(shape.size());
  for (std::size_t k = 0; ok && k < shape.size(); ++k) ok = shape[k] < 0 || a.shape(k) == shape[k];
  if (!ok) {
    std::string got = "(";
    for (py::ssize_t k = 0; k < a.ndim(); ++k) got += (k ? ", " : "") + std::to_string(a.shape(k));
    throw InputError(name, "shape must be " + wanted + ", got " + got + (a.ndim() == 1 ? ",)" : ")"));
  }
  return a;
}

RowMatrixXd node_phase_matrix(const CaseHandle& h, const py::object& v, const char* name,
                              const RowMatrixXd& scheduled) {
  if (v.is_none()) return scheduled;
  const Index n = h.net.n_nodes();
  const Array a = shaped(v, name, {n, 3}, "(nodes, 3) = (" + std::to_string(n) + ", 3)");
  return Eigen::Map<const RowMatrixXd>(a.data(), n, 3);
}

std::vector<ViolationRow> violation_rows(const Network& net, const std::vector<Violation>& vs) {
  std::vector<ViolationRow> out;
  out.reserve(vs.size());
  for (const Violation& v : vs)
    out.push_back({to_string(v.kind), element_kind(net, v.kind, v.element), v.id,
                   v.phase < 0 ? std::nullopt : std::optional<std::string>(phase_name(v.phase)),
                   v.value, v.limit});
  return out;
}

PyPowerFlowResult3 solve_one(const CaseHandle& h, const RowMatrixXd& p, const RowMatrixXd& q,
                             const PowerFlowOptions& opt) {
  PyPowerFlowResult3 r;
  r.pf = solve_power_flow_3ph(*h.phase_net, p, q, opt);
  r.n_lines = h.net.n_lines();
  r.n_transformers = h.net.n_transformers();
  if (r.pf.converged()) r.violations = violation_rows(h.net, check_limits_3ph(h.net, r.pf, h.case_.limits));
  return r;
}

py::list violations_list(const std::vector<ViolationRow>& rows) {
  py::list out;
  for (const ViolationRow& v : rows) {
    py::dict d;
    d["kind"] = v.kind;
    d["element"] = v.element;
    d["id"] = v.id;
    d["phase"] = v.phase ? py::object(py::str(*v.phase)) : py::object(py::none());
    d["value"] = v.value;
    d["limit"] = v.limit;
    out.append(std::move(d));
  }
  return out;
}

void bind_result(py::module_& m) {
  using R = PyPowerFlowResult3;
  py::class_<R> r(m, "PowerFlowResult3",
                  "One unbalanced power-flow solution. Node arrays (nodes, 3) follow the case's "
                  "node order, phases a, b, c; line_* (lines, 3) and trafo_* (transformers, 3) "
                  "arrays the case's order (from = from_node / HV side). NaN when not converged.");
  r.def_property_readonly("status", [](const R& s) { return to_string(s.pf.status); })
      .def_property_readonly("converged", [](const R& s) { return s.pf.converged(); })
      .def_property_readonly("iterations", [](const R& s) { return s.pf.iterations; })
      .def_property_readonly("method", [](const R& s) { return to_string(s.pf.method_used); },
                             "The engine of these numbers: sweep | newton.")
      .def_property_readonly("method_reason", [](const R& s) { return s.pf.method_reason; })
      .def_property_readonly("losses_kw", [](const R& s) { return s.pf.losses_kw; }, "kW, all phases")
      .def_property_readonly("losses_kvar", [](const R& s) { return s.pf.losses_kvar; })
      .def_property_readonly("p_slack_kw", [](const R& s) { return s.pf.p_slack_kw; }, "kW, all phases")
      .def_property_readonly("q_slack_kvar", [](const R& s) { return s.pf.q_slack_kvar; })
      .def_property_readonly("violations", [](const R& s) { return violations_list(s.violations); },
                             "[{kind, element, id, phase, value, limit}]: kind under_voltage | "
                             "over_voltage | overloading | unbalance; phase 'a' | 'b' | 'c' (None "
                             "for unbalance); value in pu, % or % VUF")
      .def_property_readonly("vuf_percent", [](py::object self) {
        const R& s = self.cast<const R&>();
        return view(s.pf.vuf_percent.data(), {s.pf.vuf_percent.size()}, {1}, self);
      }, "voltage unbalance factor |V2| / |V1| per node (%)");
  const std::pair<const char*, RowMatrixXd PowerFlowResult3::*> nodes[] = {
      {"vm_pu", &PowerFlowResult3::vm_pu}, {"va_deg", &PowerFlowResult3::va_deg}};
  for (const auto& [name, member] : nodes)
    r.def_property_readonly(name, [member = member](py::object self) {
      const R& s = self.cast<const R&>();
      return rows_view(s.pf.*member, 0, static_cast<Index>((s.pf.*member).rows()), self);
    });
  const std::pair<const char*, RowMatrixXd PowerFlowResult3::*> branches[] = {
      {"i_from_a", &PowerFlowResult3::i_from_a},     {"i_to_a", &PowerFlowResult3::i_to_a},
      {"p_from_kw", &PowerFlowResult3::p_from_kw},   {"q_from_kvar", &PowerFlowResult3::q_from_kvar},
      {"p_to_kw", &PowerFlowResult3::p_to_kw},       {"q_to_kvar", &PowerFlowResult3::q_to_kvar},
      {"loading_percent", &PowerFlowResult3::loading_percent}};
  for (const auto& [name, member] : branches) {
    r.def_property_readonly(("line_" + std::string(name)).c_str(), [member = member](py::object self) {
      const R& s = self.cast<const R&>();
      return rows_view(s.pf.*member, 0, s.n_lines, self);
    });
    r.def_property_readonly(("trafo_" + std::string(name)).c_str(), [member = member](py::object self) {
      const R& s = self.cast<const R&>();
      return rows_view(s.pf.*member, s.n_lines, s.n_transformers, self);
    });
  }
}

void bind_batch_result(py::module_& m) {
  using B = PyPowerFlowBatchResult3;
  py::class_<B> b(m, "PowerFlowBatchResult3",
                  "Many unbalanced steps: (steps, nodes, 3), (steps, nodes), (steps, lines, 3), "
                  "(steps, transformers, 3) arrays; rows of steps that did not converge are NaN.");
  b.def_property_readonly("status", [](const B& s) {
       std::vector<std::string> out;
       for (PowerFlowStatus st : s.pf.status) out.push_back(to_string(st));
       return out;
     })
      .def_property_readonly("iterations", [](const B& s) { return s.pf.iterations; })
      .def_property_readonly("n_not_converged", [](const B& s) { return s.pf.n_not_converged; })
      .def_property_readonly("n_fallbacks", [](const B& s) { return s.pf.n_fallbacks; })
      .def_property_readonly("method", [](const B& s) {
        std::vector<std::string> out;
        for (PowerFlowMethod mm : s.pf.method_used) out.push_back(to_string(mm));
        return out;
      }, "Engine per step: sweep | newton.")
      .def_property_readonly("method_reason", [](const B& s) { return s.pf.method_reason; })
      .def_property_readonly("vm_pu", [](py::object self) {
        const B& s = self.cast<const B&>();
        return steps_view(s.pf.vm_pu, 0, s.n_nodes, self);
      }, "(steps, nodes, 3) pu")
      .def_property_readonly("va_deg", [](py::object self) {
        const B& s = self.cast<const B&>();
        return steps_view(s.pf.va_deg, 0, s.n_nodes, self);
      }, "(steps, nodes, 3) deg")
      .def_property_readonly("vuf_percent", [](py::object self) {
        const B& s = self.cast<const B&>();
        return view(s.pf.vuf_percent.data(), {s.pf.vuf_percent.rows(), s.n_nodes}, {s.n_nodes, 1}, self);
      }, "(steps, nodes) %")
      .def_property_readonly("line_loading_percent", [](py::object self) {
        const B& s = self.cast<const B&>();
        return steps_view(s.pf.loading_percent, 0, s.n_lines, self);
      }, "(steps, lines, 3) %")
      .def_property_readonly("trafo_loading_percent", [](py::object self) {
        const B& s = self.cast<const B&>();
        return steps_view(s.pf.loading_percent, s.n_lines, s.n_transformers, self);
      }, "(steps, transformers, 3) %")
      .def_property_readonly("losses_kw", [](py::object self) {
        const B& s = self.cast<const B&>();
        return view(s.pf.losses_kw.data(), {s.pf.losses_kw.size()}, {1}, self);
      }, "(steps,) kW")
      .def_property_readonly("p_slack_kw", [](py::object self) {
        const B& s = self.cast<const B&>();
        return view(s.pf.p_slack_kw.data(), {s.pf.p_slack_kw.size()}, {1}, self);
      }, "(steps,) kW");
}

}  // namespace

void bind_phase_methods(py::module_& m, py::class_<CaseHandle>& h) {
  bind_result(m);
  bind_batch_result(m);
  h.def_property_readonly("phase_model", [](const CaseHandle& s) { return to_string(s.case_.phase_model); },
                          "\"balanced\" | \"unbalanced\": what dercoord_cli --power-flow solves.")
      .def("scheduled_injections_3ph",
           [](const CaseHandle& s) { return std::make_pair(s.scheduled_p3_kw, s.scheduled_q3_kvar); },
           "(p_kw, q_kvar): (nodes, 3) net injection per node and phase at the schedules (kW, "
           "kvar, generation positive), case node order.")
      .def("power_flow_3ph",
           [](const CaseHandle& s, py::object p_kw, py::object q_kvar, py::object tol_pu,
              py::object max_iter, py::object method) {
             const PowerFlowOptions opt = pf_options(s, tol_pu, max_iter, method, py::none());
             const RowMatrixXd p = node_phase_matrix(s, p_kw, "p_kw", s.scheduled_p3_kw);
             const RowMatrixXd q = node_phase_matrix(s, q_kvar, "q_kvar", s.scheduled_q3_kvar);
             py::gil_scoped_release release;
             return solve_one(s, p, q, opt);
           },
           py::arg("p_kw") = py::none(), py::arg("q_kvar") = py::none(), py::kw_only(),
           py::arg("tol_pu") = py::none(), py::arg("max_iter") = py::none(),
           py::arg("method") = py::none(),
           "Unbalanced power flow from (nodes, 3) injections (kW, kvar, generation positive; "
           "None: the schedules on their phases) and the per-phase limit check. method: "
           "\"auto\" | \"sweep\" | \"newton\" (None: the case's).")
      .def("power_flow_3ph_batch",
           [](const CaseHandle& s, py::object p_kw, py::object q_kvar, py::object tol_pu,
              py::object max_iter, py::object method) {
             const PowerFlowOptions opt = pf_options(s, tol_pu, max_iter, method, py::none());
             const Index n = s.net.n_nodes();
             const std::string wanted = "(steps, nodes, 3) = (steps, " + std::to_string(n) + ", 3)";
             const Array p = shaped(p_kw, "p_kw", {-1, n, 3}, wanted);
             const Array q = shaped(q_kvar, "q_kvar", {p.shape(0), n, 3}, wanted + " like p_kw");
             const Eigen::Map<const RowMatrixXd> pm(p.data(), p.shape(0), 3 * n), qm(q.data(), q.shape(0), 3 * n);
             PyPowerFlowBatchResult3 r;
             r.n_nodes = n;
             r.n_lines = s.net.n_lines();
             r.n_transformers = s.net.n_transformers();
             {
               py::gil_scoped_release release;
               r.pf = solve_power_flow_3ph_batch(*s.phase_net, pm, qm, opt);
             }
             return r;
           },
           py::arg("p_kw"), py::arg("q_kvar"), py::kw_only(), py::arg("tol_pu") = py::none(),
           py::arg("max_iter") = py::none(), py::arg("method") = py::none(),
           "Unbalanced power flow of (steps, nodes, 3) injections (kW, kvar) in one call, each "
           "step warm-started from the previous one; method as for power_flow_3ph.");
}

}  // namespace dercoord::bindings
