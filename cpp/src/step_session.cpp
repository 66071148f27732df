#include "dercoord/step_session.hpp"

#include <cmath>
#include <string>
#include <utility>

#include "dercoord/errors.hpp"
#include "step_path.hpp"

namespace dercoord {

namespace {

template <class Vector>
void require_size(const Vector& v, std::size_t n, const char* name) {
  if (static_cast<std::size_t>(v.size()) != n) {
    throw InputError(std::string("step_inputs.") + name,
                     "has " + std::to_string(v.size()) + " entries, expected one per household (" +
                         std::to_string(n) + ")");
  }
}

}  // namespace

void apply_step_inputs(const StepInputs& in, std::vector<Household>& households) {
  const std::size_t n = households.size();
  require_size(in.p_load_kw, n, "p_load_kw");
  require_size(in.q_load_kvar, n, "q_load_kvar");
  require_size(in.pv_p_fore_kw, n, "pv_p_fore_kw");
  require_size(in.ev_p_sched_kw, n, "ev_p_sched_kw");
  require_size(in.ev_soc, n, "ev_soc");
  require_size(in.hp_p_set_kw, n, "hp_p_set_kw");
  require_size(in.hp_temp_dev_degc, n, "hp_temp_dev_degc");
  const bool departures = in.ev_departure_step.size() > 0;
  if (departures) require_size(in.ev_departure_step, n, "ev_departure_step");
  for (std::size_t k = 0; k < n; ++k) {
    const Eigen::Index i = static_cast<Eigen::Index>(k);
    Household& h = households[k];
    h.p_load_kw = in.p_load_kw[i];
    h.q_load_kvar = in.q_load_kvar[i];
    if (h.pv) h.pv->p_fore_kw = in.pv_p_fore_kw[i];
    if (h.ev) {
      h.ev->p_sched_kw = in.ev_p_sched_kw[i];
      h.ev->soc = in.ev_soc[i];
      if (departures) h.ev->departure_step = in.ev_departure_step[i];
    }
    if (h.hp) {
      h.hp->p_set_kw = in.hp_p_set_kw[i];
      h.hp->temp_dev_degc = in.hp_temp_dev_degc[i];
    }
  }
}

namespace {

void require_shape(const RowMatrixXd& m, Eigen::Index steps, std::size_t households,
                   const char* name) {
  if (m.rows() != steps || static_cast<std::size_t>(m.cols()) != households) {
    throw InputError(std::string("schedule_rows.") + name,
                     "has shape (" + std::to_string(m.rows()) + ", " + std::to_string(m.cols()) +
                         "), expected (" + std::to_string(steps) + ", " +
                         std::to_string(households) + ") (steps x households)");
  }
}

}  // namespace

void scheduled_node_injections(const Network& net, const std::vector<Household>& households,
                               const ScheduleRows& rows, RowMatrixXd& p_kw, RowMatrixXd& q_kvar) {
  const Eigen::Index steps = rows.p_load_kw.rows();
  const std::size_t n = households.size();
  require_shape(rows.p_load_kw, steps, n, "p_load_kw");
  require_shape(rows.q_load_kvar, steps, n, "q_load_kvar");
  require_shape(rows.pv_p_fore_kw, steps, n, "pv_p_fore_kw");
  require_shape(rows.ev_p_sched_kw, steps, n, "ev_p_sched_kw");
  require_shape(rows.hp_p_set_kw, steps, n, "hp_p_set_kw");
  std::vector<Index> node_of(n);
  for (std::size_t k = 0; k < n; ++k)
    node_of[k] = net.node_position(households[k].node, "households[" + std::to_string(k) + "].node");
  p_kw = RowMatrixXd::Zero(steps, net.n_nodes());
  q_kvar = RowMatrixXd::Zero(steps, net.n_nodes());
  std::vector<Household> at_step = households;
  for (Eigen::Index t = 0; t < steps; ++t) {
    for (std::size_t k = 0; k < n; ++k) {
      const Eigen::Index j = static_cast<Eigen::Index>(k);
      Household& h = at_step[k];
      h.p_load_kw = rows.p_load_kw(t, j);
      h.q_load_kvar = rows.q_load_kvar(t, j);
      if (h.pv) h.pv->p_fore_kw = rows.pv_p_fore_kw(t, j);
      if (h.ev) h.ev->p_sched_kw = rows.ev_p_sched_kw(t, j);
      if (h.hp) h.hp->p_set_kw = rows.hp_p_set_kw(t, j);
      double p = 0.0, q = 0.0;
      household_injection(h, scheduled_setpoint(h), p, q);
      p_kw(t, node_of[k]) += p;
      q_kvar(t, node_of[k]) += q;
    }
  }
}

StepSession::StepSession(Network net, Case c) : net_(std::move(net)), case_(std::move(c)) {
  validate_case_data(case_);
  if (case_.phase_model != PhaseModel::Unbalanced) return;
  pnet_.emplace(net_);
  // What the three-phase model cannot take (a YNyn transformer) is refused now, naming the
  // element, not at the first step that needs coordination.
  lin3_branches(*pnet_);
}

StepResult StepSession::step(const StepInputs& in, const StepOptions& opt) {
  // Checked on a copy of the households first: a bad input leaves the session as it was.
  std::vector<Household> next = case_.households;
  apply_step_inputs(in, next);
  std::swap(case_.households, next);
  const StepInfo previous_step = case_.step;
  case_.step = in.step;
  try {
    validate_step_values(case_);
  } catch (...) {
    std::swap(case_.households, next);
    case_.step = previous_step;
    throw;
  }
  return step(opt);
}

StepResult StepSession::step(const StepOptions& opt) {
  StepResult r;
  if (opt.warm_start.empty() && warm_from_last_ && !last_point_.empty()) {
    StepOptions warm = opt;
    warm.warm_start = last_point_;
    r = run(warm);
  } else {
    r = run(opt);
  }
  if (!r.coordination.solver_point.empty()) last_point_ = r.coordination.solver_point;
  return r;
}

StepResult StepSession::run(const StepOptions& opt) {
  if (pnet_) {
    const detail::Lin3StructureSource source = [this](int& builds) -> const Lin3Structure& {
      return structure_3ph_for_step(builds);
    };
    return detail::run_step_3ph_on(*pnet_, case_, opt, &source);
  }
  const detail::StructureSource source = [this](int& builds) -> const SocpStructure& {
    return structure_for_step(builds);
  };
  // A session that warm starts already carries its last solve into the next; it keeps that
  // solve's Ipopt application too. Without warm starts a step equals run_step bit for bit.
  return detail::run_step_on(net_, case_, opt, &source, warm_from_last_ ? &kept_solver_ : nullptr);
}

ImplementedState StepSession::implemented(const VectorXd& p_load_kw, const VectorXd& q_load_kvar,
                                          const std::vector<HouseholdSetpoint>& setpoints,
                                          const Limits& limits,
                                          const CoordinationOptions& opt) const {
  const std::size_t n = case_.households.size();
  require_size(p_load_kw, n, "p_load_kw");
  require_size(q_load_kvar, n, "q_load_kvar");
  std::vector<Household> actual = case_.households;
  for (std::size_t k = 0; k < n; ++k) {
    const Eigen::Index i = static_cast<Eigen::Index>(k);
    if (!std::isfinite(p_load_kw[i]) || !std::isfinite(q_load_kvar[i])) {
      throw InputError("households[" + std::to_string(k) + "].p_load_kw", "must be finite");
    }
    actual[k].p_load_kw = p_load_kw[i];
    actual[k].q_load_kvar = q_load_kvar[i];
  }
  ImplementedState out;
  if (pnet_) {
    RowMatrixXd p_kw, q_kvar;
    phase_node_injections(net_, actual, setpoints, p_kw, q_kvar);
    out.power_flow_3ph = solve_power_flow_3ph(*pnet_, p_kw, q_kvar, case_.power_flow);
    out.state = grid_state(*pnet_, out.power_flow_3ph, limits, opt);
    return out;
  }
  VectorXd p_kw, q_kvar;
  node_injections(net_, actual, setpoints, p_kw, q_kvar);
  out.power_flow = solve_power_flow_auto(net_, p_kw, q_kvar, case_.power_flow);
  out.state = grid_state(net_, out.power_flow, limits, opt);
  return out;
}

const SocpStructure& StepSession::structure_for_step(int& builds) {
  if (!has_structure_ || !socp_structure_fits(structure_, case_.households)) {
    structure_ = build_socp_structure(net_, case_.households);
    has_structure_ = true;
    ++structure_builds_;
    ++builds;
  }
  return structure_;
}

const Lin3Structure& StepSession::structure_3ph_for_step(int& builds) {
  if (!has_structure_ || !lin3_structure_fits(structure_3ph_, case_.households)) {
    structure_3ph_ = build_lin3_structure(*pnet_, case_);
    has_structure_ = true;
    ++structure_builds_;
    ++builds;
  }
  return structure_3ph_;
}

}  // namespace dercoord
