#pragma once
// Small hand-made feeders shared by the network and power-flow tests.
#include <initializer_list>

#include "dercoord/network.hpp"

namespace dercoord::test {

/// A vector from a literal list, e.g. node injections vec({0.0, -10.0}).
inline VectorXd vec(std::initializer_list<double> v) {
  VectorXd out(static_cast<Eigen::Index>(v.size()));
  Eigen::Index i = 0;
  for (double x : v) out[i++] = x;
  return out;
}

/// Slack (id 0) -- line 10 -- node 1, all at 0.4 kV; r = 0.1 ohm, x = 0.
inline NetworkData two_bus() {
  NetworkData d;
  d.nodes = {{0, 0.4, "slack"}, {1, 0.4, "load"}};
  d.lines = {{10, 0, 1, 0.1, 0.0, 0.0, 0.0, 200.0, "l10"}};
  d.slack = {0, 1.0, 0.0};
  return d;
}

/// Slack (id 0) -- line 10 -- node 1 -- line 11 -- node 2, r only.
inline NetworkData three_bus() {
  NetworkData d;
  d.nodes = {{0, 0.4, ""}, {1, 0.4, ""}, {2, 0.4, ""}};
  d.lines = {{10, 0, 1, 0.05, 0.0, 0.0, 0.0, 200.0, ""}, {11, 1, 2, 0.08, 0.0, 0.0, 0.0, 150.0, ""}};
  d.slack = {0, 1.0, 0.0};
  return d;
}

/// 20 kV slack -- 400 kVA Dyn5 transformer (with magnetising branch) -- 0.4 kV node.
inline NetworkData transformer_feeder() {
  NetworkData d;
  d.nodes = {{100, 20.0, "mv"}, {200, 0.4, "lv"}};
  Transformer t;
  t.id = 1;
  t.hv_node = 100;
  t.lv_node = 200;
  t.sn_kva = 400.0;
  t.vn_hv_kv = 20.0;
  t.vn_lv_kv = 0.4;
  t.vk_percent = 6.0;
  t.vkr_percent = 1.2;
  t.pfe_kw = 1.2;
  t.i0_percent = 0.3;
  t.shift_deg = 150.0;
  d.transformers = {t};
  d.slack = {100, 1.02, 0.0};
  return d;
}

}  // namespace dercoord::test
