// The `dercoord._core` extension: numpy in, numpy out, GIL released around every solve.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <tuple>

#include "case_handle.hpp"
#include "phase_bindings.hpp"
#include "step_convert.hpp"
#include "dercoord/case_io.hpp"
#include "dercoord/errors.hpp"
#include "dercoord/limits.hpp"
#include "dercoord/power_flow.hpp"
#include "dercoord/result_json.hpp"

namespace py = pybind11;
using namespace dercoord;
using bindings::CaseHandle;

void bind_step(py::module_& m);  // step_bindings.cpp

namespace dercoord::bindings {

/// The Python type of `v`, for messages.
std::string type_name(const py::handle& v) { return py::str(py::type::of(v).attr("__name__")); }

/// The case's power-flow options with the call's overrides (None keeps the case's value).
/// Each argument's type is checked here: pybind11's own casts fail with an opaque
/// "RuntimeError: Unable to cast ..." that names no argument.
PowerFlowOptions pf_options(const CaseHandle& h, py::object tol_pu, py::object max_iter,
                            py::object method, py::object verify) {
  PowerFlowOptions opt = h.case_.power_flow;
  if (!tol_pu.is_none()) {
    const bool real = (py::isinstance<py::float_>(tol_pu) || py::isinstance<py::int_>(tol_pu)) &&
                      !py::isinstance<py::bool_>(tol_pu);
    if (!real) throw InputError("power_flow.tol_pu", "must be a number, got " + type_name(tol_pu));
    opt.tol_pu = tol_pu.cast<double>();
  }
  if (!max_iter.is_none()) {
    if (!py::isinstance<py::int_>(max_iter) || py::isinstance<py::bool_>(max_iter))
      throw InputError("power_flow.max_iter", "must be an integer, got " + type_name(max_iter));
    int overflow = 0;
    const long long v = PyLong_AsLongLongAndOverflow(max_iter.ptr(), &overflow);
    if (overflow != 0 || v < 1 || v > 1000000000LL)
      throw InputError("power_flow.max_iter", "must be in [1, 1000000000], got " +
                                                  std::string(py::str(max_iter)));
    opt.max_iter = static_cast<int>(v);
  }
  if (!method.is_none()) {
    if (!py::isinstance<py::str>(method))
      throw InputError("power_flow.method", "must be a string (auto, sweep or newton), got " + type_name(method));
    opt.method = parse_power_flow_method(method.cast<std::string>(), "power_flow.method");
  }
  if (!verify.is_none()) {
    if (!py::isinstance<py::bool_>(verify))
      throw InputError("power_flow.verify", "must be True or False, got " + type_name(verify));
    opt.verify = verify.cast<bool>();
  }
  return opt;
}

}  // namespace dercoord::bindings

using bindings::pf_options;

namespace {

using ViolationTuple = std::tuple<std::string, std::string, Id, double, double>;

/// A power-flow result with its limit check, as Python sees it.
struct PyPowerFlowResult {
  PowerFlowResult pf;
  std::vector<ViolationTuple> violations;
};

std::vector<ViolationTuple> violation_tuples(const Network& net, const std::vector<Violation>& vs) {
  std::vector<ViolationTuple> out;
  out.reserve(vs.size());
  for (const Violation& v : vs) {
    out.emplace_back(to_string(v.kind), element_kind(net, v.kind, v.element), v.id, v.value, v.limit);
  }
  return out;
}

/// A read-only numpy view of an Eigen vector owned by `owner` (no copy).
py::array_t<double> view(const VectorXd& v, py::handle owner) {
  py::array_t<double> a({v.size()}, {sizeof(double)}, v.data(), owner);
  py::detail::array_proxy(a.ptr())->flags &= ~py::detail::npy_api::NPY_ARRAY_WRITEABLE_;
  return a;
}

py::array_t<double> view(const RowMatrixXd& m, py::handle owner) {
  py::array_t<double> a({m.rows(), m.cols()},
                        {static_cast<py::ssize_t>(m.cols() * sizeof(double)),
                         static_cast<py::ssize_t>(sizeof(double))},
                        m.data(), owner);
  py::detail::array_proxy(a.ptr())->flags &= ~py::detail::npy_api::NPY_ARRAY_WRITEABLE_;
  return a;
}

template <typename Class, typename Owner, typename Member>
void def_view(Class& cls, const char* name, Member Owner::*member, const char* doc) {
  cls.def_property_readonly(
      name, [member](py::object self) { return view(self.cast<const Owner&>().*member, self); },
      doc);
}

py::array_t<Id> id_array(const std::vector<Id>& ids) {
  py::array_t<Id> a(static_cast<py::ssize_t>(ids.size()));
  std::copy(ids.begin(), ids.end(), a.mutable_data());
  return a;
}

PyPowerFlowResult handle_power_flow(const CaseHandle& h, std::optional<Eigen::Ref<const VectorXd>> p,
                                    std::optional<Eigen::Ref<const VectorXd>> q,
                                    const PowerFlowOptions& opt) {
  PyPowerFlowResult r;
  using CRef = Eigen::Ref<const VectorXd>;
  r.pf = solve_power_flow_auto(h.net, p ? *p : CRef(h.scheduled_p_kw),
                               q ? *q : CRef(h.scheduled_q_kvar), opt);
  if (r.pf.converged()) r.violations = violation_tuples(h.net, check_limits(h.net, r.pf, h.case_.limits));
  return r;
}

void bind_errors(py::module_& m) {
  static py::handle error = py::register_exception<Error>(m, "Error", PyExc_Exception).ptr();
  static py::handle input = py::register_exception<InputError>(m, "InputError", error).ptr();
  static py::handle topology = py::register_exception<TopologyError>(m, "TopologyError", error).ptr();
  // Translators run newest first: the specific classes get their field path as an attribute.
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const InputError& e) {
      py::object exc = py::reinterpret_borrow<py::object>(input)(e.what());
      exc.attr("path") = e.path();
      PyErr_SetObject(input.ptr(), exc.ptr());
    } catch (const TopologyError& e) {
      py::object exc = py::reinterpret_borrow<py::object>(topology)(e.what());
      exc.attr("element") = e.element();
      PyErr_SetObject(topology.ptr(), exc.ptr());
    }
  });
}

void bind_power_flow_results(py::module_& m) {
  py::class_<PyPowerFlowResult> r(m, "PowerFlowResult",
                                  "One power-flow solution. Node arrays follow the case's node "
                                  "order; branch arrays: lines, then transformers.");
  r.def_property_readonly("status", [](const PyPowerFlowResult& s) { return to_string(s.pf.status); })
      .def_property_readonly("converged", [](const PyPowerFlowResult& s) { return s.pf.converged(); })
      .def_property_readonly("iterations", [](const PyPowerFlowResult& s) { return s.pf.iterations; })
      .def_property_readonly("losses_kw", [](const PyPowerFlowResult& s) { return s.pf.losses_kw; })
      .def_property_readonly("losses_kvar", [](const PyPowerFlowResult& s) { return s.pf.losses_kvar; })
      .def_property_readonly("p_slack_kw", [](const PyPowerFlowResult& s) { return s.pf.p_slack_kw; })
      .def_property_readonly("q_slack_kvar", [](const PyPowerFlowResult& s) { return s.pf.q_slack_kvar; })
      .def_property_readonly("method", [](const PyPowerFlowResult& s) { return to_string(s.pf.method_used); },
                             "The engine of these numbers: sweep | newton.")
      .def_property_readonly("method_reason", [](const PyPowerFlowResult& s) { return s.pf.method_reason; },
                             "Why that engine ran (auto rule, fallback) and the cross-check's outcome.")
      .def_property_readonly("verify_max_dv_pu", [](const PyPowerFlowResult& s) { return s.pf.verify_max_dv_pu; },
                             "verify=True: max |V_sweep - V_newton| over nodes (pu); NaN if not run.")
      .def_readonly("violations", &PyPowerFlowResult::violations,
                    "[(kind, element, id, value, limit)]: kind under_voltage | over_voltage | "
                    "overloading; element node | line | transformer; value in pu or %");
  const std::pair<const char*, VectorXd PowerFlowResult::*> fields[] = {
      {"vm_pu", &PowerFlowResult::vm_pu},           {"va_deg", &PowerFlowResult::va_deg},
      {"i_from_a", &PowerFlowResult::i_from_a},     {"i_to_a", &PowerFlowResult::i_to_a},
      {"loading_percent", &PowerFlowResult::loading_percent},
      {"p_from_kw", &PowerFlowResult::p_from_kw},   {"q_from_kvar", &PowerFlowResult::q_from_kvar},
      {"p_to_kw", &PowerFlowResult::p_to_kw},       {"q_to_kvar", &PowerFlowResult::q_to_kvar}};
  for (const auto& [name, member] : fields)
    r.def_property_readonly(name, [member = member](py::object self) {
      return view(self.cast<const PyPowerFlowResult&>().pf.*member, self);
    });

  py::class_<PowerFlowBatchResult> b(m, "PowerFlowBatchResult",
                                     "Many steps of one network: steps x nodes and steps x "
                                     "branches arrays; rows of steps that did not converge are NaN.");
  b.def_property_readonly("status",
                          [](const PowerFlowBatchResult& s) {
                            std::vector<std::string> out;
                            out.reserve(s.status.size());
                            for (auto st : s.status) out.push_back(to_string(st));
                            return out;
                          })
      .def_readonly("iterations", &PowerFlowBatchResult::iterations)
      .def_readonly("n_not_converged", &PowerFlowBatchResult::n_not_converged)
      .def_property_readonly("method",
                             [](const PowerFlowBatchResult& s) {
                               std::vector<std::string> out;
                               out.reserve(s.method_used.size());
                               for (auto m : s.method_used) out.push_back(to_string(m));
                               return out;
                             },
                             "Engine per step: sweep | newton (auto may fall back on some steps).")
      .def_readonly("method_reason", &PowerFlowBatchResult::method_reason)
      .def_readonly("n_fallbacks", &PowerFlowBatchResult::n_fallbacks,
                    "auto: steps the sweep did not converge and Newton re-solved.");
  def_view(b, "vm_pu", &PowerFlowBatchResult::vm_pu, "steps x nodes (pu)");
  def_view(b, "va_deg", &PowerFlowBatchResult::va_deg, "steps x nodes (deg)");
  def_view(b, "loading_percent", &PowerFlowBatchResult::loading_percent, "steps x branches (%)");
  def_view(b, "i_from_a", &PowerFlowBatchResult::i_from_a, "steps x branches (A)");
  def_view(b, "i_to_a", &PowerFlowBatchResult::i_to_a, "steps x branches (A)");
  def_view(b, "p_from_kw", &PowerFlowBatchResult::p_from_kw, "steps x branches (kW)");
  def_view(b, "q_from_kvar", &PowerFlowBatchResult::q_from_kvar, "steps x branches (kvar)");
  def_view(b, "losses_kw", &PowerFlowBatchResult::losses_kw, "per step (kW)");
  def_view(b, "p_slack_kw", &PowerFlowBatchResult::p_slack_kw, "per step (kW)");
  def_view(b, "verify_max_dv_pu", &PowerFlowBatchResult::verify_max_dv_pu,
           "per step, verify=True: max |V_sweep - V_newton| (pu); NaN where not compared");
}

void bind_case_handle(py::module_& m) {
  py::class_<CaseHandle> h(m, "CaseHandle",
                           "A validated case with its network built once. Immutable: safe to "
                           "share between threads.");
  h.def_static("from_json", &CaseHandle::from_json_text, py::arg("text"),
               "Read a case from JSON text; raises InputError / TopologyError naming the field.")
      .def_property_readonly("n_nodes", [](const CaseHandle& s) { return s.net.n_nodes(); })
      .def_property_readonly("n_lines", [](const CaseHandle& s) { return s.net.n_lines(); })
      .def_property_readonly("n_transformers", [](const CaseHandle& s) { return s.net.n_transformers(); })
      .def_property_readonly("n_households", [](const CaseHandle& s) { return s.case_.households.size(); })
      .def_property_readonly("node_ids", [](const CaseHandle& s) {
        std::vector<Id> ids;
        for (const Node& n : s.net.data().nodes) ids.push_back(n.id);
        return id_array(ids);
      })
      .def_property_readonly("line_ids", [](const CaseHandle& s) {
        std::vector<Id> ids;
        for (const Line& l : s.net.data().lines) ids.push_back(l.id);
        return id_array(ids);
      })
      .def_property_readonly("trafo_ids", [](const CaseHandle& s) {
        std::vector<Id> ids;
        for (const Transformer& t : s.net.data().transformers) ids.push_back(t.id);
        return id_array(ids);
      })
      .def_property_readonly("household_ids", [](const CaseHandle& s) {
        std::vector<Id> ids;
        for (const Household& hh : s.case_.households) ids.push_back(hh.id);
        return id_array(ids);
      })
      .def_property_readonly("household_node_positions", [](const CaseHandle& s) {
        std::vector<Id> pos;
        for (const Household& hh : s.case_.households) pos.push_back(s.net.node_position(hh.node, "node"));
        return id_array(pos);
      }, "Position in the node arrays of each household's node (case household order).")
      .def("scheduled_injections", [](const CaseHandle& s) {
        return std::make_pair(s.scheduled_p_kw, s.scheduled_q_kvar);
      }, "(p_kw, q_kvar) net injection per node at the schedules, generation positive.")
      .def("power_flow",
           [](const CaseHandle& s, std::optional<Eigen::Ref<const VectorXd>> p_kw,
              std::optional<Eigen::Ref<const VectorXd>> q_kvar, py::object tol_pu,
              py::object max_iter, py::object method, py::object verify) {
             const PowerFlowOptions opt = pf_options(s, tol_pu, max_iter, method, verify);
             py::gil_scoped_release release;
             return handle_power_flow(s, p_kw, q_kvar, opt);
           },
           py::arg("p_kw") = py::none(), py::arg("q_kvar") = py::none(),
           py::arg("tol_pu") = py::none(), py::arg("max_iter") = py::none(),
           py::arg("method") = py::none(), py::arg("verify") = py::none(),
           "Solve one step from node injections (kW, kvar, generation positive; default: the "
           "schedules) and check the case's limits. method: \"auto\" | \"sweep\" | \"newton\" "
           "(None: the case's power_flow.method, default auto); verify: also solve with the "
           "other engine and report verify_max_dv_pu (None: the case's, default False).")
      .def("power_flow_batch",
           [](const CaseHandle& s, Eigen::Ref<const RowMatrixXd> p_kw,
              Eigen::Ref<const RowMatrixXd> q_kvar, py::object tol_pu, py::object max_iter,
              py::object method, py::object verify) {
             const PowerFlowOptions opt = pf_options(s, tol_pu, max_iter, method, verify);
             py::gil_scoped_release release;
             return solve_power_flow_batch_auto(s.net, p_kw, q_kvar, opt);
           },
           py::arg("p_kw"), py::arg("q_kvar"), py::arg("tol_pu") = py::none(),
           py::arg("max_iter") = py::none(), py::arg("method") = py::none(),
           py::arg("verify") = py::none(),
           "Solve steps x nodes injections (kW, kvar) in one call, each step warm-started "
           "from the previous one; method / verify as for power_flow.")
      .def_property_readonly("limits",
                             [](const CaseHandle& s) { return bindings::limits_dict(s.case_.limits); });
  bindings::bind_phase_methods(m, h);
}

using ProblemTuple = std::tuple<std::string, std::string, std::string>;

void bind_case_problems(py::module_& m) {
  m.def(
      "case_problems",
      [](const std::string& text, const std::string& source) {
        std::vector<CaseProblem> problems;
        {
          py::gil_scoped_release release;
          problems = case_problems(text, source);
        }
        std::vector<ProblemTuple> out;
        out.reserve(problems.size());
        for (const CaseProblem& p : problems) out.emplace_back(p.path, p.reason, to_string(p.kind));
        return out;
      },
      py::arg("text"), py::arg("source") = "<input>",
      "Every problem of the case in JSON `text` as [(path, reason, kind)], kind \"input\" "
      "(InputError) or \"topology\" (TopologyError), in the order the reader meets them; empty "
      "when the case is valid. Syntax errors name `source`.");
  m.def(
      "read_input_file",
      [](const std::string& path) {
        std::string text;
        {
          py::gil_scoped_release release;
          text = read_text_file(path, default_max_input_bytes());
        }
        return py::bytes(text);
      },
      py::arg("path"),
      "The bytes of a case (or solver point) file as dercoord_cli reads them: at most the input "
      "size cap (256 MiB, or DERCOORD_MAX_INPUT_MIB), a stream that cannot be a case refused "
      "after its first 64 KiB; InputError naming the path otherwise.");
}

}  // namespace

CaseHandle CaseHandle::from_json_text(const std::string& text) {
  ValidatedCase v = parse_validated_case(text);
  CaseHandle h{std::move(v.case_data), std::move(v.network), std::move(v.coordination_raw), {}, {}, {}, {}, {}};
  std::vector<HouseholdSetpoint> sched;
  sched.reserve(h.case_.households.size());
  for (const Household& hh : h.case_.households) sched.push_back(scheduled_setpoint(hh));
  node_injections(h.net, h.case_.households, sched, h.scheduled_p_kw, h.scheduled_q_kvar);
  phase_node_injections(h.net, h.case_.households, sched, h.scheduled_p3_kw, h.scheduled_q3_kvar);
  h.phase_net = std::make_shared<const PhaseNetwork>(h.net);
  return h;
}

PYBIND11_MODULE(_core, m) {
  m.doc() = "dercoord C++ core: radial network model, backward-forward sweep power flow, "
            "coordination SOCP (Ipopt).";
  m.attr("__version__") = DERCOORD_VERSION;
  bind_errors(m);
  bind_power_flow_results(m);
  bind_case_handle(m);
  bind_case_problems(m);
  bind_step(m);
}
