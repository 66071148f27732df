#pragma once
// Small hand-made networks and cases shared by the SOCP and coordination tests.
#include <utility>

#include "dercoord/case.hpp"
#include "dercoord/network.hpp"

namespace dercoord::testing {

/// A 0.4 kV line between the slack (id 0) and node 1 (no shunts, so the SOCP is exact there).
inline Line cable(Id id, Id from, Id to, double r_ohm, double x_ohm, double i_max_a) {
  Line l;
  l.id = id;
  l.from_node = from;
  l.to_node = to;
  l.r_ohm = r_ohm;
  l.x_ohm = x_ohm;
  l.i_max_a = i_max_a;
  return l;
}

inline Node lv_node(Id id, double vn_kv = 0.4) {
  Node n;
  n.id = id;
  n.vn_kv = vn_kv;
  return n;
}

/// Slack 0 -- line 10 -- node 1, 0.4 kV.
inline NetworkData two_bus_feeder(double r_ohm, double x_ohm, double i_max_a) {
  NetworkData d;
  d.nodes = {lv_node(0), lv_node(1)};
  d.lines = {cable(10, 0, 1, r_ohm, x_ohm, i_max_a)};
  d.slack.node = 0;
  return d;
}

/// 20 kV slack (id 100) -- 400 kVA transformer -- LV busbar 0 -- lines to 1..5 with a branch:
/// 0-1-2-3 and 1-4-5. Line shunts included (the SOCP ignores them).
inline NetworkData small_lv_grid() {
  NetworkData d;
  d.nodes = {lv_node(100, 20.0), lv_node(0), lv_node(1), lv_node(2),
             lv_node(3), lv_node(4), lv_node(5)};
  d.lines = {cable(1, 0, 1, 0.0625, 0.024, 270), cable(2, 1, 2, 0.05, 0.02, 200),
             cable(3, 2, 3, 0.06, 0.02, 150), cable(4, 1, 4, 0.04, 0.016, 200),
             cable(5, 4, 5, 0.05, 0.02, 150)};
  for (Line& l : d.lines) l.b_us = 50.0;
  Transformer t;
  t.id = 7;
  t.hv_node = 100;
  t.lv_node = 0;
  t.sn_kva = 400;
  t.vn_hv_kv = 20;
  t.vn_lv_kv = 0.4;
  t.vk_percent = 6;
  t.vkr_percent = 1.5;
  t.shift_deg = 150;
  d.transformers = {t};
  d.slack.node = 100;
  return d;
}

inline Household household(Id id, Id node, double p_load_kw, double q_load_kvar) {
  Household h;
  h.id = id;
  h.node = node;
  h.p_load_kw = p_load_kw;
  h.q_load_kvar = q_load_kvar;
  return h;
}

inline EvCharger ev(double p_sched_kw, double soc, double s_kva = 3.68, double pf_min = 0.9) {
  EvCharger e;
  e.p_sched_kw = p_sched_kw;
  e.soc = soc;
  e.s_kva = s_kva;
  e.pf_min = pf_min;
  return e;
}

inline PvSystem pv(double p_fore_kw, double s_kva = 4.5, double pf_min = 0.9) {
  PvSystem p;
  p.p_fore_kw = p_fore_kw;
  p.s_kva = s_kva;
  p.pf_min = pf_min;
  return p;
}

inline HeatPump hp(double p_set_kw, double p_max_kw, double temp_dev_degc, double pf = 0.95) {
  HeatPump h;
  h.p_set_kw = p_set_kw;
  h.p_max_kw = p_max_kw;
  h.temp_dev_degc = temp_dev_degc;
  h.pf = pf;
  return h;
}

/// A case on `data` with the given households and the paper's costs.
inline Case make_case(NetworkData data, std::vector<Household> households) {
  Case c;
  c.name = "test";
  c.network = std::move(data);
  c.households = std::move(households);
  return c;
}

/// Twelve households with 4.4 kW of PV each on the branched grid, v_max 1.02 pu, slack at 1.0
/// pu: the SOCP's first optimum is inexact (fictitious losses), so the step needs re-check
/// rounds.
inline Case pv_over_voltage_case() {
  std::vector<Household> hh;
  for (Id k = 0; k < 12; ++k) {
    Household h = household(k + 1, 1 + k % 5, 0.3, 0.05);
    h.pv = pv(4.4, 4.5, 0.9);
    hh.push_back(h);
  }
  Case c = make_case(small_lv_grid(), hh);
  c.limits.v_max_pu = 1.02;
  c.network.slack.vm_pu = 1.0;
  return c;
}

/// Eight households with EV and heat pump on the branched grid: an evening peak that overloads
/// the transformer and sags the voltage below v_min 0.95 pu.
inline Case evening_overload_case() {
  std::vector<Household> hh;
  for (Id k = 0; k < 8; ++k) {
    Household h = household(1000 + k, 1 + k % 5, 9.0 + 0.3 * k, 1.8);
    h.ev = ev(3.68, 0.1 * k);
    h.hp = hp(1.5, 3.0, 1.0 - 0.5 * k);
    hh.push_back(h);
  }
  Case c = make_case(small_lv_grid(), hh);
  c.limits.v_min_pu = 0.95;
  return c;
}

}  // namespace dercoord::testing
