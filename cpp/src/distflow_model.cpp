#include "dercoord/distflow_model.hpp"

#include <algorithm>
#include <cmath>

#include "dercoord/chain_reduction.hpp"
#include "dercoord/errors.hpp"
#include "dercoord/model_keys.hpp"

namespace dercoord {

namespace {

constexpr double kW_per_pu = 1000.0;  // system base 1 MVA

/// Squared rating of a branch in pu of the current through its series impedance (the model's
/// l). That current is the from-node current in pu for a line; behind a transformer's ideal
/// ratio t it is |t| times the HV-side pu current. The rating is known at both ends; the
/// tighter one is used, so the SOCP limit matches the power flow's "loading = max over ends".
double rating_sq_pu(const BranchPu& b) {
  const double from = b.i_max_from_a / b.i_base_from_a * std::abs(b.ratio);
  const double to = b.i_max_to_a / b.i_base_to_a;
  const double rating = std::min(from, to);
  return rating * rating;
}

/// From-end current |I_s + y_f V_i'|^2 over its rating squared (internal current base: the
/// HV-side rating times |ratio|).
TerminalCurrent from_terminal_current(const SocpStructure& s, const BranchPu& br, Index b) {
  const double rating = br.i_max_from_a / br.i_base_from_a * std::abs(br.ratio);
  const double w = 1.0 / (rating * rating);
  const Complex y = br.y_from_pu;
  TerminalCurrent t;
  t.v = s.var_v[br.from];
  t.c_l = w;
  t.c_P = 2.0 * y.real() * w;
  t.c_Q = -2.0 * y.imag() * w;
  t.c_v = std::norm(y) * s.v_from_factor[b] * w;
  return t;
}

/// To-end current |I_s - y_t V_j|^2 over its rating squared; the received power is
/// S - z l, hence the r, x terms on l.
TerminalCurrent to_terminal_current(const SocpStructure& s, const BranchPu& br, Index b) {
  const double rating = br.i_max_to_a / br.i_base_to_a;
  const double w = 1.0 / (rating * rating);
  const Complex y = br.y_to_pu;
  TerminalCurrent t;
  t.v = s.var_v[br.to];
  t.c_l = (1.0 + 2.0 * y.real() * s.r_pu[b] - 2.0 * y.imag() * s.x_pu[b]) * w;
  t.c_P = -2.0 * y.real() * w;
  t.c_Q = 2.0 * y.imag() * w;
  t.c_v = std::norm(y) * w;
  return t;
}

void add_terminal_current_terms(QcqpBuilder& sb, const SocpStructure& s, Index b,
                                const TerminalCurrent& t) {
  sb.linear(t.row, s.var_l[b], t.c_l);
  if (t.c_P != 0.0) sb.linear(t.row, s.var_P[b], t.c_P);
  if (t.c_Q != 0.0) sb.linear(t.row, s.var_Q[b], t.c_Q);
  if (t.c_v != 0.0) sb.linear(t.row, t.v, t.c_v);
}

void add_inverter_rows(QcqpBuilder& sb, Index p, Index q, double s_kva, double pf_min,
                       Index& row_disc, Index& row_hi, Index& row_lo) {
  const double s_pu = s_kva / kW_per_pu;
  const double tan_max = wedge_tan(pf_min);
  row_disc = sb.row();  // (p^2 + q^2) / S^2 <= 1
  sb.product(row_disc, p, p, 1.0 / (s_pu * s_pu));
  sb.product(row_disc, q, q, 1.0 / (s_pu * s_pu));
  // (+-q - p tan) / (S max(1, tan)) <= 0: divided by the larger coefficient as well, so that a
  // steep wedge (pf_min near 0) keeps coefficients of order 1 / S; unchanged for pf_min >= 0.71.
  const double w = 1.0 / (s_pu * std::max(1.0, tan_max));
  row_hi = sb.row();
  sb.linear(row_hi, q, w);
  sb.linear(row_hi, p, -tan_max * w);
  row_lo = sb.row();
  sb.linear(row_lo, q, -w);
  sb.linear(row_lo, p, -tan_max * w);
}

}  // namespace

void add_household_variables(QcqpBuilder& sb, const Household& h, HouseholdVariables& hv) {
  if (ev_in_model(h)) {
    hv.p_ev = sb.variable();
    hv.q_ev = sb.variable();
  }
  if (pv_in_model(h)) {
    hv.p_pv = sb.variable();
    hv.q_pv = sb.variable();
  }
  if (h.hp) {
    // p_hp = p_set + p_up - p_dn is substituted (no p_hp variable, no rows (10)/(11)).
    hv.p_hp_up = sb.variable();
    hv.p_hp_dn = sb.variable();
    hv.tan_hp = std::sqrt(1.0 - h.hp->pf * h.hp->pf) / h.hp->pf;
  }
}

void add_household_rows(QcqpBuilder& sb, const Household& h, HouseholdVariables& hv) {
  if (hv.p_ev >= 0) {
    add_inverter_rows(sb, hv.p_ev, hv.q_ev, h.ev->s_kva, h.ev->pf_min, hv.row_ev_disc,
                      hv.row_ev_wedge_hi, hv.row_ev_wedge_lo);
  }
  if (hv.p_pv >= 0) {
    add_inverter_rows(sb, hv.p_pv, hv.q_pv, h.pv->s_kva, h.pv->pf_min, hv.row_pv_disc,
                      hv.row_pv_wedge_hi, hv.row_pv_wedge_lo);
  }
}

namespace {

/// Power drawn by a shunt admittance y at a node whose squared voltage is a * v: conj(y) a v,
/// linear in v, so the branch-flow model carries line charging and a transformer's
/// magnetising branch exactly (Farivar-Low with shunts); without them the optimum leaves a
/// transformer ~0.3 % above its rating in the AC power flow.
void add_shunt_terms(QcqpBuilder& sb, Complex y, double a, Index v, Index row_p,
                     Index row_q) {
  if (y.real() != 0.0) sb.linear(row_p, v, a * y.real());
  if (y.imag() != 0.0) sb.linear(row_q, v, -a * y.imag());
}

/// Device terms of the balance rows: the household's injection with the sign of (12)/(13).
void add_household_balance_terms(QcqpBuilder& sb, const HouseholdVariables& hv, Index row_p,
                                 Index row_q) {
  if (hv.p_ev >= 0) {
    sb.linear(row_p, hv.p_ev, 1.0);
    sb.linear(row_q, hv.q_ev, -1.0);
  }
  if (hv.p_pv >= 0) {
    sb.linear(row_p, hv.p_pv, -1.0);
    sb.linear(row_q, hv.q_pv, -1.0);
  }
  if (hv.p_hp_up >= 0) {  // p_hp - p_set = p_up - p_dn; the p_set part is in the row bounds
    sb.linear(row_p, hv.p_hp_up, 1.0);
    sb.linear(row_q, hv.p_hp_up, hv.tan_hp);
    sb.linear(row_p, hv.p_hp_dn, -1.0);
    sb.linear(row_q, hv.p_hp_dn, -hv.tan_hp);
  }
}

}  // namespace

double wedge_tan(double pf_min) noexcept {
  return std::min(std::sqrt(1.0 - pf_min * pf_min) / pf_min, kMaxWedgeTan);
}

double cost_scale_eur_per_mwh(const std::vector<HouseholdCosts>& costs, const CostParams& params) {
  return std::max(largest_cost_eur_per_mwh(costs, params), kMinCostScaleEurPerMwh);
}

bool ev_in_model(const Household& h) noexcept {
  return h.ev && h.ev->p_sched_kw > kMinDeviceHeadroomKw;
}
bool pv_in_model(const Household& h) noexcept {
  return h.pv && h.pv->p_fore_kw > kMinDeviceHeadroomKw;
}

bool socp_structure_fits(const SocpStructure& s, const std::vector<Household>& households) {
  return household_layout_fits(s.households, households);
}

bool household_layout_fits(const std::vector<HouseholdVariables>& vars,
                           const std::vector<Household>& households) {
  if (vars.size() != households.size()) return false;
  for (std::size_t k = 0; k < households.size(); ++k) {
    const Household& h = households[k];
    const HouseholdVariables& hv = vars[k];
    if (ev_in_model(h) != (hv.p_ev >= 0) || pv_in_model(h) != (hv.p_pv >= 0) ||
        static_cast<bool>(h.hp) != (hv.p_hp_up >= 0)) {
      return false;
    }
  }
  return true;
}

namespace {

std::vector<Index> internal_nodes_of_households(const Network& net,
                                                const std::vector<Household>& households) {
  std::vector<Index> out(households.size());
  for (std::size_t k = 0; k < households.size(); ++k) {
    const std::string path = "households[" + std::to_string(k) + "].node";
    out[k] = net.internal_of_node()[net.node_position(households[k].node, path)];
  }
  return out;
}

}  // namespace

namespace {

/// Variables in layout order: households, then P, Q, l per branch, v per node, the voltage
/// slacks per non-slack node, the loading slack per branch.
void add_variables(QcqpBuilder& sb, SocpStructure& s, const Network& net,
                   const std::vector<Household>& households) {
  const Index n_nodes = net.n_nodes();
  const Index n_br = net.n_branches();
  s.households.resize(households.size());
  const std::vector<Index> hh_node = internal_nodes_of_households(net, households);
  for (std::size_t k = 0; k < households.size(); ++k) {
    s.households[k].node = hh_node[k];
    add_household_variables(sb, households[k], s.households[k]);
  }
  s.var_P.resize(n_br);
  s.var_Q.resize(n_br);
  s.var_l.resize(n_br);
  for (Index b = 0; b < n_br; ++b) {
    s.var_P[b] = sb.variable();
    s.var_Q[b] = sb.variable();
    s.var_l[b] = sb.variable();
  }
  s.var_v.resize(n_nodes);
  for (Index i = 0; i < n_nodes; ++i) s.var_v[i] = sb.variable();
  s.var_s_lo.assign(n_nodes, -1);
  s.var_s_hi.assign(n_nodes, -1);
  for (Index i = 1; i < n_nodes; ++i) {
    s.var_s_lo[i] = sb.variable();
    s.var_s_hi[i] = sb.variable();
  }
  s.var_s_l.resize(n_br);
  for (Index b = 0; b < n_br; ++b) s.var_s_l[b] = sb.variable();
}

/// (12)/(13) node balances. Branch b feeds internal node b + 1.
void add_balance_rows(QcqpBuilder& sb, SocpStructure& s, const Network& net) {
  const Index n_nodes = net.n_nodes();
  const auto& branches = net.branches();
  s.row_balance_p.assign(n_nodes, -1);
  s.row_balance_q.assign(n_nodes, -1);
  for (Index j = 1; j < n_nodes; ++j) {
    const Index rp = s.row_balance_p[j] = sb.row();
    const Index rq = s.row_balance_q[j] = sb.row();
    const Index parent = j - 1;
    sb.linear(rp, s.var_P[parent], -1.0);
    sb.linear(rp, s.var_l[parent], s.r_pu[parent]);
    sb.linear(rq, s.var_Q[parent], -1.0);
    sb.linear(rq, s.var_l[parent], s.x_pu[parent]);
    add_shunt_terms(sb, branches[parent].y_to_pu, 1.0, s.var_v[j], rp, rq);
    for (Index child : net.children()[j]) {
      sb.linear(rp, s.var_P[child], 1.0);
      sb.linear(rq, s.var_Q[child], 1.0);
      add_shunt_terms(sb, branches[child].y_from_pu, 1.0 / std::norm(branches[child].ratio),
                      s.var_v[j], rp, rq);
    }
  }
  for (const HouseholdVariables& hv : s.households) {
    if (hv.node == 0) continue;  // the slack absorbs whatever is connected to it
    add_household_balance_terms(sb, hv, s.row_balance_p[hv.node], s.row_balance_q[hv.node]);
  }
}

/// (14) voltage drop, (15) cone, (17) loading at both terminals, of branch b.
void add_branch_rows(QcqpBuilder& sb, SocpStructure& s, const BranchPu& br, Index b) {
  const double a = 1.0 / std::norm(br.ratio);
  const double l_rating = rating_sq_pu(br);
  s.v_from_factor[b] = a;
  s.l_rating_sq_pu[b] = l_rating;
  const Index rv = s.row_voltage_drop[b] = sb.row();
  sb.linear(rv, s.var_v[br.to], 1.0);
  sb.linear(rv, s.var_v[br.from], -a);
  sb.linear(rv, s.var_P[b], 2.0 * s.r_pu[b]);
  sb.linear(rv, s.var_Q[b], 2.0 * s.x_pu[b]);
  sb.linear(rv, s.var_l[b], -(s.r_pu[b] * s.r_pu[b] + s.x_pu[b] * s.x_pu[b]));
  const Index rc = s.row_cone[b] = sb.row();
  s.var_v_from[b] = s.var_v[br.from];
  if (s.cone_form == ConeForm::QuadraticOverLinear) {
    // (P^2 / (a v) + Q^2 / (a v) - l) / l_rating: each term convex for v > 0.
    sb.quad_over_linear(rc, s.var_P[b], s.var_v[br.from], 1.0 / (a * l_rating));
    sb.quad_over_linear(rc, s.var_Q[b], s.var_v[br.from], 1.0 / (a * l_rating));
    sb.linear(rc, s.var_l[b], -1.0 / l_rating);
  } else {
    sb.product(rc, s.var_P[b], s.var_P[b], 1.0 / l_rating);
    sb.product(rc, s.var_Q[b], s.var_Q[b], 1.0 / l_rating);
    sb.product(rc, s.var_l[b], s.var_v[br.from], -a / l_rating);
  }
  s.loading_from[b] = from_terminal_current(s, br, b);
  s.loading_to[b] = to_terminal_current(s, br, b);
  for (TerminalCurrent* t : {&s.loading_from[b], &s.loading_to[b]}) {
    t->row = sb.row();
    add_terminal_current_terms(sb, s, b, *t);
    sb.linear(t->row, s.var_s_l[b], -1.0);
  }
}

void add_all_branch_rows(QcqpBuilder& sb, SocpStructure& s, const Network& net) {
  const Index n_br = net.n_branches();
  s.row_voltage_drop.resize(n_br);
  s.row_cone.resize(n_br);
  s.loading_from.resize(n_br);
  s.loading_to.resize(n_br);
  s.l_rating_sq_pu.resize(n_br);
  s.v_from_factor.resize(n_br);
  s.var_v_from.resize(n_br);
  for (Index b = 0; b < n_br; ++b) add_branch_rows(sb, s, net.branches()[b], b);
}

/// (16) soft voltage limits, both in one range row: v_min^2 <= v + s_lo - s_hi <= v_max^2.
/// Same optimum as the two rows v + s_lo >= v_min^2, v - s_hi <= v_max^2: with a positive
/// penalty at most one slack is non-zero, and each then takes exactly the violation.
void add_voltage_band_rows(QcqpBuilder& sb, SocpStructure& s, Index n_nodes) {
  s.row_v_band.assign(n_nodes, -1);
  for (Index i = 1; i < n_nodes; ++i) {
    const Index r = s.row_v_band[i] = sb.row();
    sb.linear(r, s.var_v[i], 1.0);
    sb.linear(r, s.var_s_lo[i], 1.0);
    sb.linear(r, s.var_s_hi[i], -1.0);
  }
}

}  // namespace

SocpStructure build_socp_structure(const Network& net, const std::vector<Household>& households,
                                   ConeForm cone_form) {
  net.require_radial("the coordination model (its branch-flow SOCP is exact only on radial networks)");
  SocpStructure s;
  s.cone_form = cone_form;
  QcqpBuilder sb(s);
  add_variables(sb, s, net, households);
  s.r_pu.resize(net.n_branches());
  s.x_pu.resize(net.n_branches());
  for (Index b = 0; b < net.n_branches(); ++b) {
    s.r_pu[b] = net.branches()[b].z_pf_pu.real();
    s.x_pu[b] = net.branches()[b].z_pf_pu.imag();
  }
  // Row order: balances, branch rows, voltage bands, device rows. The layout hash follows from
  // it: a stored solver point fits as it is only while the order stays.
  add_balance_rows(sb, s, net);
  add_all_branch_rows(sb, s, net);
  add_voltage_band_rows(sb, s, net.n_nodes());
  for (std::size_t k = 0; k < households.size(); ++k) {
    add_household_rows(sb, households[k], s.households[k]);
  }
  sb.finish_patterns();
  s.layout_hash = layout_hash_of(s);
  assign_element_keys(s, households);
  s.grid_hash = grid_hash_of(net);
  s.chain_reduction = std::make_shared<ChainReductionCache>();
  return s;
}

EffectiveLimits effective_limits_from(const Network& net, const Limits& limits) {
  EffectiveLimits e;
  e.vm_min_pu.assign(net.n_nodes(), limits.v_min_pu);
  e.vm_max_pu.assign(net.n_nodes(), limits.v_max_pu);
  e.loading_max_percent.assign(net.n_branches(), limits.loading_max_percent);
  return e;
}

namespace {

void set_bounds(std::vector<double>& lo, std::vector<double>& hi, Index k, double l, double h) {
  lo[k] = l;
  hi[k] = h;
}

/// Bounds of an inverter (EV charger or PV) whose active power may range over [0, p_max_pu].
/// Without headroom (p_max = 0) or at unity power factor (tan phi = 0) the wedge
/// |q| <= p tan phi pins q to 0: fix it and drop the wedges, which would otherwise leave Ipopt
/// an empty interior (two rows q <= 0, -q <= 0; with them a unity-power-factor EV next to one
/// with pf_min 0.01 ended only "acceptable" after 33-43 iterations).
void set_inverter_bounds(SocpStepData& d, Index p, Index q, Index row_hi, Index row_lo,
                         double p_max_pu, double s_pu, double tan_max) {
  set_bounds(d.x_lo, d.x_hi, p, 0.0, p_max_pu);
  if (p_max_pu > 0.0 && tan_max > 0.0) {
    set_bounds(d.x_lo, d.x_hi, q, -s_pu, s_pu);
  } else {
    set_bounds(d.x_lo, d.x_hi, q, 0.0, 0.0);
    set_bounds(d.g_lo, d.g_hi, row_hi, -kSocpInfinity, kSocpInfinity);
    set_bounds(d.g_lo, d.g_hi, row_lo, -kSocpInfinity, kSocpInfinity);
  }
}

/// An EV charger or PV whose schedule / forecast is p_max_pu: its bounds, the cost of what it
/// is curtailed by, cost (p_max - p), and the start at its schedule.
void fill_inverter_step_data(SocpStepData& d, Index p, Index q, Index row_hi, Index row_lo,
                             double p_max_pu, double s_kva, double pf_min,
                             double cost_eur_per_mwh) {
  set_inverter_bounds(d, p, q, row_hi, row_lo, p_max_pu, s_kva / kW_per_pu, wedge_tan(pf_min));
  d.objective_coef[p] = -cost_eur_per_mwh;
  d.objective_constant += cost_eur_per_mwh * p_max_pu;
  d.x_start[p] = p_max_pu;
}

}  // namespace

void fill_household_step_data(QcqpStepData& d, const Household& h, const HouseholdVariables& hv,
                              const HouseholdCosts& c) {
  if (hv.p_ev >= 0) {
    fill_inverter_step_data(d, hv.p_ev, hv.q_ev, hv.row_ev_wedge_hi, hv.row_ev_wedge_lo,
                            h.ev->p_sched_kw / kW_per_pu, h.ev->s_kva, h.ev->pf_min,
                            c.ev_eur_per_mwh);
  }
  if (hv.p_pv >= 0) {
    fill_inverter_step_data(d, hv.p_pv, hv.q_pv, hv.row_pv_wedge_hi, hv.row_pv_wedge_lo,
                            h.pv->p_fore_kw / kW_per_pu, h.pv->s_kva, h.pv->pf_min,
                            c.pv_eur_per_mwh);
  }
  if (h.hp) {
    const double p_max = h.hp->p_max_kw / kW_per_pu;
    const double p_set = h.hp->p_set_kw / kW_per_pu;
    // 0 <= p_set + up - dn <= p_max with up, dn >= 0 and (costs >= 0) never both positive.
    set_bounds(d.x_lo, d.x_hi, hv.p_hp_up, 0.0, std::max(0.0, p_max - p_set));
    set_bounds(d.x_lo, d.x_hi, hv.p_hp_dn, 0.0, p_set);
    d.objective_coef[hv.p_hp_up] = c.hp_up_eur_per_mwh;
    d.objective_coef[hv.p_hp_dn] = c.hp_dn_eur_per_mwh;
  }
}

namespace {

/// Starting point for the flows: the scheduled injections summed up the tree without losses,
/// voltages from the linearised drop (LinDistFlow), l from the cone at equality.
void fill_flow_start(SocpStepData& d, const SocpStructure& s, const Network& net,
                     const std::vector<double>& p_node_pu, const std::vector<double>& q_node_pu,
                     double v_slack) {
  const Index n_br = net.n_branches();
  std::vector<double> p_flow(n_br, 0.0), q_flow(n_br, 0.0);
  for (Index b = n_br - 1; b >= 0; --b) {  // children come after parents: reverse is leaves-first
    const Index j = b + 1;
    p_flow[b] -= p_node_pu[j];
    q_flow[b] -= q_node_pu[j];
    const Index parent_branch = net.branches()[b].from - 1;
    if (parent_branch >= 0) {
      p_flow[parent_branch] += p_flow[b];
      q_flow[parent_branch] += q_flow[b];
    }
  }
  std::vector<double> v(net.n_nodes(), v_slack);
  for (Index b = 0; b < n_br; ++b) {
    const BranchPu& br = net.branches()[b];
    const double drop = 2.0 * (s.r_pu[b] * p_flow[b] + s.x_pu[b] * q_flow[b]);
    v[br.to] = std::max(0.25, s.v_from_factor[b] * v[br.from] - drop);
    d.x_start[s.var_P[b]] = p_flow[b];
    d.x_start[s.var_Q[b]] = q_flow[b];
    d.x_start[s.var_l[b]] =
        (p_flow[b] * p_flow[b] + q_flow[b] * q_flow[b]) / (s.v_from_factor[b] * v[br.from]);
  }
  for (Index i = 0; i < net.n_nodes(); ++i) d.x_start[s.var_v[i]] = v[i];
}

}  // namespace

SocpStepData build_socp_step_data(const SocpStructure& s, const Network& net, const Case& c,
                                  const std::vector<HouseholdCosts>& costs,
                                  const EffectiveLimits& limits, double slack_penalty) {
  return build_socp_step_data(s, net, c, costs, limits, slack_penalty,
                              std::vector<double>(net.n_branches(), c.costs.c_loss));
}

namespace {

/// Scheduled injections (generation positive) and fixed loads per internal node, pu.
struct NodePowers {
  std::vector<double> p_node, q_node, p_load, q_load;
};

/// Household bounds and costs into `d`; the households' scheduled injections and loads.
NodePowers fill_households(SocpStepData& d, const SocpStructure& s, const Network& net,
                           const Case& c, const std::vector<HouseholdCosts>& costs) {
  NodePowers n;
  for (auto* v : {&n.p_node, &n.q_node, &n.p_load, &n.q_load}) v->assign(net.n_nodes(), 0.0);
  for (std::size_t k = 0; k < c.households.size(); ++k) {
    const Household& h = c.households[k];
    const HouseholdVariables& hv = s.households[k];
    fill_household_step_data(d, h, hv, costs[k]);
    double p_kw = 0.0, q_kvar = 0.0;
    household_injection(h, scheduled_setpoint(h), p_kw, q_kvar);
    n.p_node[hv.node] += p_kw / kW_per_pu;
    n.q_node[hv.node] += q_kvar / kW_per_pu;
    n.p_load[hv.node] += h.p_load_kw / kW_per_pu;
    n.q_load[hv.node] += h.q_load_kvar / kW_per_pu;
    if (h.hp) {  // the scheduled HP power is a fixed load; up / dn are the variables
      n.p_load[hv.node] += h.hp->p_set_kw / kW_per_pu;
      n.q_load[hv.node] += hv.tan_hp * h.hp->p_set_kw / kW_per_pu;
    }
  }
  return n;
}

/// Bounds and weights of the flows, losses and loading rows of every branch.
void fill_branches(SocpStepData& d, const SocpStructure& s, Index n_br,
                   const EffectiveLimits& limits, double penalty,
                   const std::vector<double>& loss_cost_eur_per_mwh) {
  for (Index b = 0; b < n_br; ++b) {
    set_bounds(d.x_lo, d.x_hi, s.var_l[b], 0.0, kSocpInfinity);
    set_bounds(d.x_lo, d.x_hi, s.var_s_l[b], 0.0, kSocpInfinity);
    d.objective_coef[s.var_l[b]] = loss_cost_eur_per_mwh[b] * s.r_pu[b];
    d.objective_coef[s.var_s_l[b]] = penalty;
    set_bounds(d.g_lo, d.g_hi, s.row_cone[b], -kSocpInfinity, 0.0);
    const double frac = limits.loading_max_percent[b] / 100.0;
    set_bounds(d.g_lo, d.g_hi, s.loading_from[b].row, -kSocpInfinity, frac * frac);
    set_bounds(d.g_lo, d.g_hi, s.loading_to[b].row, -kSocpInfinity, frac * frac);
  }
}

/// Voltage bounds (the slack's fixed), the soft band rows and their slacks' penalty.
void fill_nodes(SocpStepData& d, const SocpStructure& s, Index n_nodes,
                const EffectiveLimits& limits, double penalty, double v_slack) {
  set_bounds(d.x_lo, d.x_hi, s.var_v[0], v_slack, v_slack);
  for (Index i = 1; i < n_nodes; ++i) {
    set_bounds(d.x_lo, d.x_hi, s.var_v[i], 0.0, kSocpInfinity);
    set_bounds(d.x_lo, d.x_hi, s.var_s_lo[i], 0.0, kSocpInfinity);
    set_bounds(d.x_lo, d.x_hi, s.var_s_hi[i], 0.0, kSocpInfinity);
    d.objective_coef[s.var_s_lo[i]] = penalty;
    d.objective_coef[s.var_s_hi[i]] = penalty;
    const double vmin = limits.vm_min_pu[i], vmax = limits.vm_max_pu[i];
    set_bounds(d.g_lo, d.g_hi, s.row_v_band[i], vmin * vmin, vmax * vmax);
  }
}

}  // namespace

/// Inverter discs: (p^2 + q^2) / S^2 <= 1; wedges <= 0 unless set_inverter_bounds dropped them.
void fill_inverter_rows(QcqpStepData& d, const std::vector<HouseholdVariables>& households) {
  for (const HouseholdVariables& hv : households) {
    for (Index r : {hv.row_ev_disc, hv.row_pv_disc}) {
      if (r >= 0) set_bounds(d.g_lo, d.g_hi, r, -kSocpInfinity, 1.0);
    }
    for (Index r : {hv.row_ev_wedge_hi, hv.row_ev_wedge_lo, hv.row_pv_wedge_hi,
                    hv.row_pv_wedge_lo}) {
      if (r >= 0 && d.g_hi[r] < kSocpInfinity) set_bounds(d.g_lo, d.g_hi, r, -kSocpInfinity, 0.0);
    }
  }
}

SocpStepData build_socp_step_data(const SocpStructure& s, const Network& net, const Case& c,
                                  const std::vector<HouseholdCosts>& costs,
                                  const EffectiveLimits& limits, double slack_penalty,
                                  const std::vector<double>& loss_cost_eur_per_mwh) {
  SocpStepData d;
  d.x_lo.assign(s.n_vars, -kSocpInfinity);
  d.x_hi.assign(s.n_vars, kSocpInfinity);
  d.g_lo.assign(s.n_cons, 0.0);
  d.g_hi.assign(s.n_cons, 0.0);
  d.objective_coef.assign(s.n_vars, 0.0);
  d.x_start.assign(s.n_vars, 0.0);

  const NodePowers n = fill_households(d, s, net, c, costs);
  for (Index j = 1; j < net.n_nodes(); ++j) {
    set_bounds(d.g_lo, d.g_hi, s.row_balance_p[j], -n.p_load[j], -n.p_load[j]);
    set_bounds(d.g_lo, d.g_hi, s.row_balance_q[j], -n.q_load[j], -n.q_load[j]);
  }
  const double c_max = cost_scale_eur_per_mwh(costs, c.costs);
  const double penalty = std::min(slack_penalty * c_max, kMaxPenaltyEurPerMwh);
  fill_branches(d, s, net.n_branches(), limits, penalty, loss_cost_eur_per_mwh);
  const double v_slack = c.network.slack.vm_pu * c.network.slack.vm_pu;
  fill_nodes(d, s, net.n_nodes(), limits, penalty, v_slack);
  fill_inverter_rows(d, s.households);
  fill_flow_start(d, s, net, n.p_node, n.q_node, v_slack);
  // Ipopt sees the objective divided by the largest device cost: device gradients are then of
  // order one (so tol applies to relative cost accuracy) and the slack penalty of order
  // slack_penalty.
  d.objective_scale = 1.0 / c_max;
  return d;
}

double socp_loading_fraction_sq(const SocpStructure& s, Index b, const double* x) {
  auto value = [&](const TerminalCurrent& t) {
    return t.c_l * x[s.var_l[b]] + t.c_P * x[s.var_P[b]] + t.c_Q * x[s.var_Q[b]] + t.c_v * x[t.v];
  };
  return std::max(value(s.loading_from[b]), value(s.loading_to[b]));
}

}  // namespace dercoord
