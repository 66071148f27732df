// Python bindings of StepSession and of the typed step result: enums for statuses, numpy
// arrays in household / node / branch order for every vector, read-only. The step runs with
// the GIL released; the result is converted once, after it.
#include <optional>
#include <string>
#include <vector>

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "case_handle.hpp"
#include "dercoord/errors.hpp"
#include "dercoord/result_json.hpp"
#include "dercoord/step_io.hpp"
#include "dercoord/step_session.hpp"
#include "step_convert.hpp"

namespace py = pybind11;
using namespace dercoord;
using namespace dercoord::bindings;

namespace {

/// A violated (or unmet) limit as Python sees it: element kind as a word, not a position.
struct PyLimitBreach {
  std::string kind;     ///< under_voltage | over_voltage | overloading | unbalance
  std::string element;  ///< node | line | transformer
  Id id = 0;
  double value = 0.0;   ///< vm_pu, loading_percent or vuf_percent (the SOCP's for unmet limits)
  double limit = 0.0;
  double excess = 0.0;
  std::optional<std::string> phase;  ///< a | b | c of an unbalanced grid, else None
};

std::optional<std::string> phase_of(int phase) {
  if (phase < 0) return std::nullopt;
  return phase_name(phase);
}

std::vector<PyLimitBreach> breaches(const Network& net, const std::vector<Violation>& vs) {
  std::vector<PyLimitBreach> out;
  for (const Violation& v : vs)
    out.push_back({to_string(v.kind), element_kind(net, v.kind, v.element), v.id, v.value,
                   v.limit, v.excess(), phase_of(v.phase)});
  return out;
}

std::vector<PyLimitBreach> breaches(const Network& net, const std::vector<UnmetLimit>& us) {
  std::vector<PyLimitBreach> out;
  for (const UnmetLimit& u : us)
    out.push_back({to_string(u.kind), element_kind(net, u.kind, u.element), u.id, u.value,
                   u.limit, u.excess(), phase_of(u.phase)});
  return out;
}

struct PyGridState {
  PowerFlowStatus status = PowerFlowStatus::Diverged;
  double vm_min_pu = 0.0, vm_max_pu = 0.0, loading_max_percent = 0.0, losses_kw = 0.0;
  double vuf_max_percent = 0.0;
  std::vector<PyLimitBreach> violations;
};

PyGridState grid_state_of(const Network& net, const GridState& g) {
  return {g.status,    g.vm_min_pu,       g.vm_max_pu, g.loading_max_percent,
          g.losses_kw, g.vuf_max_percent, breaches(net, g.violations)};
}

struct PyRound {
  RoundReport report;
  std::vector<PyLimitBreach> violations, unmet;
};

/// A step result with its element labels resolved (the network is not kept).
struct PyStepResult {
  StepResult r;
  bool unbalanced = false;  ///< the per-phase power flows and model readouts are the arrays
  PyGridState before, after;
  std::vector<PyLimitBreach> unmet_limits, remaining_violations;
  std::vector<PyRound> rounds;
};

PyStepResult typed_result(const Network& net, StepResult r, bool unbalanced) {
  PyStepResult out;
  out.unbalanced = unbalanced;
  out.before = grid_state_of(net, r.before);
  out.after = grid_state_of(net, r.after);
  out.unmet_limits = breaches(net, r.coordination.unmet_limits);
  out.remaining_violations = breaches(net, r.coordination.remaining_violations);
  for (const RoundReport& rep : r.coordination.rounds)
    out.rounds.push_back({rep, breaches(net, rep.violations), breaches(net, rep.unmet)});
  out.r = std::move(r);
  return out;
}

/// One member of every household set-point (or curtailment) as an array in household order.
template <class Struct>
py::array_t<double> per_household(const std::vector<Struct>& rows, double Struct::*member) {
  py::array_t<double> a(static_cast<py::ssize_t>(rows.size()));
  double* out = a.mutable_data();
  for (std::size_t k = 0; k < rows.size(); ++k) out[k] = rows[k].*member;
  return a;
}

py::array_t<double> read_only(py::array_t<double> a) {
  py::detail::array_proxy(a.ptr())->flags &= ~py::detail::npy_api::NPY_ARRAY_WRITEABLE_;
  return a;
}

/// A read-only numpy view of a vector owned by the Python object `owner`; with cols 3, a
/// (size / 3, 3) view (a three-phase model's readouts, 3 k + phase).
py::array_t<double> view(const VectorXd& v, py::handle owner, Eigen::Index cols = 1) {
  if (cols > 1) {
    const auto row = static_cast<py::ssize_t>(cols * sizeof(double));
    return read_only(py::array_t<double>({v.size() / cols, cols}, {row, static_cast<py::ssize_t>(sizeof(double))},
                                         v.data(), owner));
  }
  return read_only(py::array_t<double>({v.size()}, {sizeof(double)}, v.data(), owner));
}

/// The same of a row-major matrix (nodes or branches x 3).
py::array_t<double> view(const RowMatrixXd& m, py::handle owner) {
  const auto row = static_cast<py::ssize_t>(m.cols() * sizeof(double));
  return read_only(py::array_t<double>({m.rows(), m.cols()},
                                       {row, static_cast<py::ssize_t>(sizeof(double))}, m.data(), owner));
}

void bind_enums(py::module_& m) {
  py::enum_<SolveStatus>(m, "SolveStatus", "How a coordination solve ended.")
      .value("not_run", SolveStatus::NotRun)
      .value("solved", SolveStatus::Solved)
      .value("solved_acceptable", SolveStatus::SolvedAcceptable)
      .value("max_iterations", SolveStatus::MaxIterations)
      .value("restoration_failed", SolveStatus::RestorationFailed)
      .value("infeasible_detected", SolveStatus::InfeasibleDetected)
      .value("numerical_error", SolveStatus::NumericalError)
      .value("other_failure", SolveStatus::OtherFailure);
  py::enum_<PowerFlowStatus>(m, "PowerFlowStatus", "How a power flow ended.")
      .value("converged", PowerFlowStatus::Converged)
      .value("iteration_limit", PowerFlowStatus::IterationLimit)
      .value("diverged", PowerFlowStatus::Diverged);
}

void bind_parts(py::module_& m) {
  py::class_<PyLimitBreach>(m, "LimitBreach",
                            "A violated limit (power flow) or an unmet one (the SOCP's soft "
                            "limit): value and limit in pu (voltage) or % (loading).")
      .def_readonly("kind", &PyLimitBreach::kind)
      .def_readonly("element", &PyLimitBreach::element)
      .def_readonly("id", &PyLimitBreach::id)
      .def_readonly("value", &PyLimitBreach::value)
      .def_readonly("limit", &PyLimitBreach::limit)
      .def_readonly("excess", &PyLimitBreach::excess)
      .def_readonly("phase", &PyLimitBreach::phase,
                    "\"a\", \"b\" or \"c\" on an unbalanced grid; None on a balanced one and "
                    "for unbalance (value and limit in %)")
      .def("__repr__", [](const PyLimitBreach& b) {
        return "LimitBreach(" + b.kind + ", " + b.element + " " + std::to_string(b.id) +
               (b.phase ? " phase " + *b.phase : std::string()) + ", " +
               std::to_string(b.value) + " vs " + std::to_string(b.limit) + ")";
      });
  py::class_<PyGridState>(m, "GridState", "One power flow's summary over non-slack nodes.")
      .def_readonly("status", &PyGridState::status)
      .def_readonly("vm_min_pu", &PyGridState::vm_min_pu)
      .def_readonly("vm_max_pu", &PyGridState::vm_max_pu)
      .def_readonly("loading_max_percent", &PyGridState::loading_max_percent)
      .def_readonly("losses_kw", &PyGridState::losses_kw)
      .def_readonly("vuf_max_percent", &PyGridState::vuf_max_percent,
                    "Largest voltage unbalance factor (%) of an unbalanced grid; NaN if balanced.")
      .def_readonly("violations", &PyGridState::violations);
  py::class_<ObjectiveParts>(m, "ObjectiveParts", "The objective's terms (EUR/h).")
      .def_readonly("loss_eur_per_h", &ObjectiveParts::loss_eur_per_h)
      .def_readonly("ev_eur_per_h", &ObjectiveParts::ev_eur_per_h)
      .def_readonly("pv_eur_per_h", &ObjectiveParts::pv_eur_per_h)
      .def_readonly("hp_up_eur_per_h", &ObjectiveParts::hp_up_eur_per_h)
      .def_readonly("hp_dn_eur_per_h", &ObjectiveParts::hp_dn_eur_per_h)
      .def_readonly("slack_penalty_eur_per_h", &ObjectiveParts::slack_penalty_eur_per_h)
      .def_readonly("total_eur_per_h", &ObjectiveParts::total_eur_per_h);
  py::class_<PyRound>(m, "RoundReport", "One solve of the coordination and its re-check.")
      .def_property_readonly("round", [](const PyRound& p) { return p.report.round; })
      .def_property_readonly("status", [](const PyRound& p) { return p.report.status; })
      .def_property_readonly("iterations", [](const PyRound& p) { return p.report.iterations; })
      .def_property_readonly("linear_solver", [](const PyRound& p) { return p.report.linear_solver; })
      .def_property_readonly("warm_started", [](const PyRound& p) { return p.report.warm_started; })
      .def_property_readonly("objective_eur_per_h",
                             [](const PyRound& p) { return p.report.objective_eur_per_h; })
      .def_property_readonly("relaxation_gap_max_pu",
                             [](const PyRound& p) { return p.report.relaxation_gap_max_pu; })
      .def_property_readonly("power_flow_status", [](const PyRound& p) { return p.report.pf_status; })
      .def_readonly("violations", &PyRound::violations)
      .def_readonly("unmet_limits", &PyRound::unmet)
      .def_property_readonly("solve_s", [](const PyRound& p) { return p.report.solve_s; })
      .def_property_readonly("recheck_s", [](const PyRound& p) { return p.report.recheck_s; });
}

void def_household_arrays(py::class_<PyStepResult>& c) {
  const std::pair<const char*, double HouseholdSetpoint::*> setpoints[] = {
      {"p_ev_kw", &HouseholdSetpoint::p_ev_kw}, {"q_ev_kvar", &HouseholdSetpoint::q_ev_kvar},
      {"p_pv_kw", &HouseholdSetpoint::p_pv_kw}, {"q_pv_kvar", &HouseholdSetpoint::q_pv_kvar},
      {"p_hp_kw", &HouseholdSetpoint::p_hp_kw}, {"q_hp_kvar", &HouseholdSetpoint::q_hp_kvar}};
  for (const auto& [name, member] : setpoints)
    c.def_property_readonly(name, [member = member](const PyStepResult& s) {
      return per_household(s.r.setpoints, member);
    }, "Set-point per household (household order; kW / kvar, natural signs).");
  const std::pair<const char*, double HouseholdCurtailment::*> curtailments[] = {
      {"p_ev_dn_kw", &HouseholdCurtailment::p_ev_dn_kw},
      {"p_pv_dn_kw", &HouseholdCurtailment::p_pv_dn_kw},
      {"p_hp_up_kw", &HouseholdCurtailment::p_hp_up_kw},
      {"p_hp_dn_kw", &HouseholdCurtailment::p_hp_dn_kw}};
  for (const auto& [name, member] : curtailments)
    c.def_property_readonly(name, [member = member](const PyStepResult& s) {
      return per_household(s.r.curtailments, member);
    }, "Deviation from the schedule per household (kW, >= 0).");
}

void def_grid_arrays(py::class_<PyStepResult>& c) {
  using Pf = const PowerFlowResult& (*)(const StepResult&);
  using Pf3 = const PowerFlowResult3& (*)(const StepResult&);
  const std::tuple<const char*, Pf, Pf3> power_flows[] = {
      {"before", [](const StepResult& r) -> const PowerFlowResult& { return r.power_flow_before; },
       [](const StepResult& r) -> const PowerFlowResult3& { return r.power_flow_before_3ph; }},
      {"after", [](const StepResult& r) -> const PowerFlowResult& { return r.power_flow_after; },
       [](const StepResult& r) -> const PowerFlowResult3& { return r.power_flow_after_3ph; }}};
  for (const auto& [when, get, get3] : power_flows) {
    c.def_property_readonly(("vm_pu_" + std::string(when)).c_str(), [get = get, get3 = get3](py::object self) {
      const PyStepResult& s = self.cast<const PyStepResult&>();
      return s.unbalanced ? view(get3(s.r).vm_pu, self) : view(get(s.r).vm_pu, self);
    }, "Per node (case order; (nodes, 3) on an unbalanced case); read-only.");
    c.def_property_readonly(("loading_percent_" + std::string(when)).c_str(), [get = get, get3 = get3](py::object self) {
      const PyStepResult& s = self.cast<const PyStepResult&>();
      return s.unbalanced ? view(get3(s.r).loading_percent, self) : view(get(s.r).loading_percent, self);
    }, "Per branch (lines, then transformers; (branches, 3) on an unbalanced case); read-only.");
  }
  c.def_property_readonly("socp_vm_pu", [](py::object self) {
    const PyStepResult& s = self.cast<const PyStepResult&>();
    return view(s.r.coordination.socp_vm_pu, self, s.unbalanced ? 3 : 1);
  }, "The coordination model's voltage per node (case order; (nodes, 3) on an unbalanced case).");
  c.def_property_readonly("socp_loading_percent", [](py::object self) {
    const PyStepResult& s = self.cast<const PyStepResult&>();
    return view(s.r.coordination.socp_loading_percent, self, s.unbalanced ? 3 : 1);
  }, "The coordination model's loading per branch (lines, then transformers; (branches, 3) on "
     "an unbalanced case).");
}

void bind_step_result(py::module_& m) {
  py::class_<PyStepResult> c(m, "StepResult",
                             "One real-time step: set-points per household, the grid state at "
                             "the schedules (before) and at the set-points (after), the solve.");
  c.def_property_readonly("coordinated", [](const PyStepResult& s) { return s.r.coordinated; })
      .def_property_readonly("status", [](const PyStepResult& s) { return s.r.coordination.status; },
                             "SolveStatus of the round the set-points come from (not_run: "
                             "no coordination).")
      .def_property_readonly("ipopt_status",
                             [](const PyStepResult& s) { return s.r.coordination.ipopt_status; })
      .def_property_readonly("iterations",
                             [](const PyStepResult& s) { return s.r.coordination.iterations; })
      .def_property_readonly("objective",
                             [](const PyStepResult& s) { return s.r.coordination.objective; })
      .def_property_readonly("relaxation_gap_max_pu",
                             [](const PyStepResult& s) { return s.r.coordination.relaxation_gap_max_pu; })
      .def_readonly("before", &PyStepResult::before)
      .def_readonly("after", &PyStepResult::after)
      .def_readonly("unmet_limits", &PyStepResult::unmet_limits,
                    "Soft limits the SOCP could not meet (its slack is active).")
      .def_readonly("remaining_violations", &PyStepResult::remaining_violations)
      .def_property_readonly("feasible", [](const PyStepResult& s) { return s.r.feasible; },
                             "Whether the after-state converged and violates no limit (False "
                             "whenever after_unmet is not empty).")
      .def_property_readonly("after_unmet", [](const PyStepResult& s) {
        py::list out;
        for (const AfterUnmet& u : s.r.after_unmet) {
          py::dict d;
          d["kind"] = u.has_violation ? to_string(u.violation.kind) : std::string("power_flow_not_converged");
          d["element"] = u.has_violation ? py::object(py::str(u.element)) : py::object(py::none());
          d["id"] = u.has_violation ? py::object(py::int_(u.violation.id)) : py::object(py::none());
          d["value"] = u.has_violation ? py::object(py::float_(u.violation.value)) : py::object(py::none());
          d["limit"] = u.has_violation ? py::object(py::float_(u.violation.limit)) : py::object(py::none());
          d["excess"] = u.has_violation ? py::object(py::float_(u.violation.excess())) : py::object(py::none());
          d["cause"] = to_string(u.cause);
          if (u.has_violation && u.violation.phase >= 0) d["phase"] = phase_name(u.violation.phase);
          else if (u.has_violation && u.violation.kind == ViolationKind::Unbalance) d["phase"] = py::none();
          out.append(d);
        }
        return out;
      }, "Every limit the after-state still violates, with its cause: soft_limit_slack, "
         "rounds_exhausted, solver_failure, power_flow_not_converged or not_controlled (the "
         "same entries as the step JSON's after_unmet).")
      .def_readonly("rounds", &PyStepResult::rounds)
      .def_property_readonly("warm_start", [](const PyStepResult& s) { return s.r.warm_start; })
      .def_property_readonly("power_flow_solves",
                             [](const PyStepResult& s) { return s.r.power_flow_solves; })
      .def_property_readonly("structure_builds",
                             [](const PyStepResult& s) { return s.r.structure_builds; })
      .def_property_readonly("model_size", [](const PyStepResult& s) {
        const CoordinationResult& c = s.r.coordination;
        py::dict d;
        d["model_nodes"] = c.model_nodes;
        d["model_branches"] = c.model_branches;
        d["network_nodes"] = c.network_nodes;
        d["network_branches"] = c.network_branches;
        return d;
      }, "Nodes and branches of the coordination model against the network's (chains of lines "
         "without households are one model line); zeros when the step did not coordinate.")
      .def_property_readonly("timings_s", [](const PyStepResult& s) {
        const StepTimings& t = s.r.timings;
        py::dict d;
        d["power_flow_before"] = t.power_flow_before_s;
        d["model_build"] = t.model_build_s;
        d["solve"] = t.solve_s;
        d["recheck"] = t.recheck_s;
        d["total"] = t.total_s;
        return d;
      })
      .def_property_readonly("solver_point", [](const PyStepResult& s) {
        return solver_point_dict(s.r.coordination.solver_point);
      }, "Where the solver stopped (a warm start for a later step of this grid), or None.");
  def_household_arrays(c);
  def_grid_arrays(c);
}

/// The grid state of what was implemented, with its node and branch arrays.
struct PyImplemented {
  PowerFlowResult pf;
  PowerFlowResult3 pf3;
  bool unbalanced = false;
  PyGridState state;
};

/// The session with the case's `coordination` object, which keyword options override.
struct BoundSession {
  StepSession session;
  nlohmann::json coordination_raw;
};

void bind_implemented(py::module_& m) {
  py::class_<PyImplemented> c(m, "ImplementedState", "The power flow of what was implemented.");
  c.def_readonly("state", &PyImplemented::state);
  c.def_property_readonly("vm_pu", [](py::object self) {
    const PyImplemented& s = self.cast<const PyImplemented&>();
    return s.unbalanced ? view(s.pf3.vm_pu, self) : view(s.pf.vm_pu, self);
  }, "Per node (case order; (nodes, 3) on an unbalanced case).");
  c.def_property_readonly("loading_percent", [](py::object self) {
    const PyImplemented& s = self.cast<const PyImplemented&>();
    return s.unbalanced ? view(s.pf3.loading_percent, self) : view(s.pf.loading_percent, self);
  }, "Per branch (lines, then transformers; (branches, 3) on an unbalanced case).");
}

void bind_session(py::module_& m) {
  bind_implemented(m);
  py::class_<BoundSession> s(m, "StepSession",
                            "A case bound once and stepped with new inputs: the network, "
                            "ratings, limits and costs are kept; the model structure is "
                            "rebuilt only when the device layout changes. One per thread.");
  s.def(py::init([](const CaseHandle& h, bool warm_start) {
          BoundSession b{StepSession(h.net, h.case_), h.coordination_raw};
          b.session.set_warm_start_from_last(warm_start);
          return b;
        }),
        py::arg("case"), py::arg("warm_start") = false,
        "warm_start=True: each coordinated step starts from the last coordinated step's "
        "solver point and reuses its Ipopt application (the LDL' ordering and symbolic "
        "analysis) where the model's sparsity is the same.");
  s.def(
      "step",
      [](BoundSession& self, Eigen::Ref<const VectorXd> p_load_kw,
         Eigen::Ref<const VectorXd> q_load_kvar, Eigen::Ref<const VectorXd> pv_p_fore_kw,
         Eigen::Ref<const VectorXd> ev_p_sched_kw, Eigen::Ref<const VectorXd> ev_soc,
         Eigen::Ref<const VectorXd> hp_p_set_kw, Eigen::Ref<const VectorXd> hp_temp_dev_degc,
         int t, int t_max, std::optional<VectorXi> ev_departure_step, bool control,
         py::kwargs kwargs) {
        StepInputs in{p_load_kw,   q_load_kvar, pv_p_fore_kw,     ev_p_sched_kw,
                      ev_soc,      hp_p_set_kw, hp_temp_dev_degc,
                      ev_departure_step.value_or(VectorXi()), StepInfo{t, t_max}};
        StepOptions opt;
        opt.control = control;
        opt.coordination = read_coordination_options(options_json(self.coordination_raw, kwargs));
        StepResult r;
        {
          py::gil_scoped_release release;
          r = self.session.step(in, opt);
        }
        const bool unbalanced = self.session.current_case().phase_model == PhaseModel::Unbalanced;
        return typed_result(self.session.network(), std::move(r), unbalanced);
      },
      py::arg("p_load_kw"), py::arg("q_load_kvar"), py::arg("pv_p_fore_kw"),
      py::arg("ev_p_sched_kw"), py::arg("ev_soc"), py::arg("hp_p_set_kw"),
      py::arg("hp_temp_dev_degc"), py::arg("t"), py::arg("t_max"),
      py::arg("ev_departure_step") = py::none(), py::arg("control") = true,
      "One step on per-household arrays (household order; kW, kvar, degC). ev_departure_step: "
      "each EV's departure in the frame of t (first step it is gone; 0 or None: t_max), for "
      "the EV cost term c0 (1 - SoC) / (T_dep - t + 1). Keyword options "
      "override the case's `coordination` object, as for run_step. control=False: never coordinate. Keyword options as for run_step.");
  s.def(
      "implemented_power_flow",
      [](const BoundSession& self, Eigen::Ref<const VectorXd> p_load_kw,
         Eigen::Ref<const VectorXd> q_load_kvar, const PyStepResult& step,
         std::optional<Eigen::Ref<const VectorXd>> p_pv_kw, py::object limits) {
        Limits lim = self.session.current_case().limits;
        if (!limits.is_none()) {
          const py::dict d = limits.cast<py::dict>();
          lim.v_min_pu = d["v_min_pu"].cast<double>();
          lim.v_max_pu = d["v_max_pu"].cast<double>();
          lim.loading_max_percent = d["loading_max_percent"].cast<double>();
          lim.vuf_max_percent.reset();
          if (d.contains("vuf_max_percent") && !d["vuf_max_percent"].is_none())
            lim.vuf_max_percent = d["vuf_max_percent"].cast<double>();
          validate_limits(lim, "limits");
        }
        std::vector<HouseholdSetpoint> sp = step.r.setpoints;
        if (p_pv_kw) {
          if (static_cast<std::size_t>(p_pv_kw->size()) != sp.size())
            throw InputError("p_pv_kw", "expected one value per household (" +
                                            std::to_string(sp.size()) + ")");
          for (std::size_t k = 0; k < sp.size(); ++k) sp[k].p_pv_kw = (*p_pv_kw)[static_cast<Eigen::Index>(k)];
        }
        ImplementedState st;
        {
          py::gil_scoped_release release;
          st = self.session.implemented(p_load_kw, q_load_kvar, sp, lim);
        }
        const bool unbalanced = self.session.current_case().phase_model == PhaseModel::Unbalanced;
        PyImplemented out{std::move(st.power_flow), std::move(st.power_flow_3ph), unbalanced,
                          grid_state_of(self.session.network(), st.state)};
        return out;
      },
      py::arg("p_load_kw"), py::arg("q_load_kvar"), py::arg("step"), py::arg("p_pv_kw") = py::none(),
      py::arg("limits") = py::none(),
      "The grid as implemented: the actual base loads (kW / kvar per household) with the "
      "step's set-points; p_pv_kw replaces the PV set-points by what the PV actually gave "
      "(min of the set-point and the actual sun). Checked against `limits` (dict; default: "
      "the session's) with the re-check tolerances.");
  s.def(
      "scheduled_injections",
      [](const BoundSession& self, RowMatrixXd p_load_kw, RowMatrixXd q_load_kvar,
         RowMatrixXd pv_p_fore_kw, RowMatrixXd ev_p_sched_kw, RowMatrixXd hp_p_set_kw) {
        const ScheduleRows rows{std::move(p_load_kw), std::move(q_load_kvar),
                                std::move(pv_p_fore_kw), std::move(ev_p_sched_kw),
                                std::move(hp_p_set_kw)};
        RowMatrixXd p_kw, q_kvar;
        {
          py::gil_scoped_release release;
          scheduled_node_injections(self.session.network(), self.session.current_case().households,
                                    rows, p_kw, q_kvar);
        }
        return std::make_pair(std::move(p_kw), std::move(q_kvar));
      },
      py::arg("p_load_kw"), py::arg("q_load_kvar"), py::arg("pv_p_fore_kw"),
      py::arg("ev_p_sched_kw"), py::arg("hp_p_set_kw"),
      "(p_kw, q_kvar), steps x nodes (generation positive), of steps x households values with "
      "every device at its schedule (the heat pump at its power factor): the input of "
      "CaseHandle.power_flow_batch.");
  s.def_property_readonly("structure_builds",
                          [](const BoundSession& self) { return self.session.structure_builds(); },
                          "Model structures built over the session's life.");
  s.def_property_readonly("n_households", [](const BoundSession& self) {
    return self.session.current_case().households.size();
  });
}

}  // namespace

void bind_step_session(py::module_& m) {
  m.def("tan_of_power_factor", &tan_of_power_factor, py::arg("pf"),
        "tan(acos(pf)): reactive per active power at power factor pf in (0, 1] (a heat pump's "
        "q = p tan).");
  bind_enums(m);
  bind_parts(m);
  bind_step_result(m);
  bind_session(m);
}
