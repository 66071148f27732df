// Chain reduction (chain_reduction.hpp): the reduced network, its DistFlow structure keyed by
// the full network's elements, and the model that maps its readouts back.
#include "dercoord/chain_reduction.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <string>
#include <utility>

#include "dercoord/model_keys.hpp"

namespace dercoord {

namespace {

/// Internal nodes that the model leaves out: no household, one child, parent and child lines
/// of the node's own voltage level without shunts (a shunt at an inner node would make the
/// chain's current differ from section to section: moved to the chain's ends it changed the
/// optimum by 1.8e-5 relative on the stress feeder of tests/cpp/test_chain_reduction.cpp at
/// 5 uS per section, so such sections are kept).
std::vector<char> inner_nodes(const Network& net, const std::vector<Household>& households) {
  std::vector<char> has_household(net.n_nodes(), 0);
  for (std::size_t k = 0; k < households.size(); ++k) {
    const std::string path = "households[" + std::to_string(k) + "].node";
    has_household[net.internal_of_node()[net.node_position(households[k].node, path)]] = 1;
  }
  std::vector<char> inner(net.n_nodes(), 0);
  const auto& br = net.branches();
  for (Index j = 1; j < net.n_nodes(); ++j) {
    if (has_household[j] || net.children()[j].size() != 1) continue;
    const BranchPu& up = br[j - 1];
    const BranchPu& down = br[net.children()[j][0]];
    const auto no_shunt = [](const BranchPu& b) {
      return b.y_from_pu == Complex{} && b.y_to_pu == Complex{};
    };
    inner[j] = up.kind == BranchKind::Line && down.kind == BranchKind::Line && no_shunt(up) &&
               no_shunt(down) &&
               net.vn_kv()[up.from] == net.vn_kv()[j] && net.vn_kv()[down.to] == net.vn_kv()[j];
  }
  return inner;
}

bool is_branch_kind(std::uint64_t kind) {
  switch (static_cast<SocpElement>(kind)) {
    case SocpElement::P: case SocpElement::Q: case SocpElement::L:
    case SocpElement::SlackLoading: case SocpElement::VoltageDrop: case SocpElement::Cone:
    case SocpElement::LoadingFrom: case SocpElement::LoadingTo:
    case SocpElement::ConeQuadOverLin:
      return true;
    default:
      return false;
  }
}

bool is_node_kind(std::uint64_t kind) {
  switch (static_cast<SocpElement>(kind)) {
    case SocpElement::V: case SocpElement::SlackVlo: case SocpElement::SlackVhi:
    case SocpElement::BalanceP: case SocpElement::BalanceQ: case SocpElement::VBand:
      return true;
    default:
      return false;
  }
}

/// Keys of the reduced structure re-owned by the full network's elements (a merged line by its
/// first segment), so that solver points carry over between the reduced and the full model.
void rekey(std::vector<std::uint64_t>& keys, const std::vector<Index>& full_branch_of,
           const std::vector<Index>& full_node_of) {
  constexpr std::uint64_t kOwnerMask = (std::uint64_t{1} << 56) - 1;
  for (std::uint64_t& key : keys) {
    const std::uint64_t kind = key >> 56;
    const auto owner = static_cast<Index>(key & kOwnerMask);
    if (is_branch_kind(kind)) {
      key = socp_element_key(static_cast<SocpElement>(kind), full_branch_of[owner]);
    } else if (is_node_kind(kind)) {
      key = socp_element_key(static_cast<SocpElement>(kind), full_node_of[owner]);
    }
  }
}

}  // namespace

std::shared_ptr<const ChainReduction> reduce_chains(const Network& full,
                                                    const std::vector<Household>& households,
                                                    ConeForm cone_form) {
  const std::vector<char> inner = inner_nodes(full, households);
  if (std::none_of(inner.begin(), inner.end(), [](char c) { return c != 0; })) return nullptr;
  const NetworkData& fd = full.data();
  NetworkData rd;
  rd.slack = fd.slack;
  rd.f_hz = fd.f_hz;
  rd.transformers = fd.transformers;
  std::vector<Index> kept_pos;  // reduced node position -> full node position
  for (Index pos = 0; pos < full.n_nodes(); ++pos) {
    if (!inner[full.internal_of_node()[pos]]) {
      kept_pos.push_back(pos);
      rd.nodes.push_back(fd.nodes[pos]);
    }
  }
  // Lines: every chain from a kept node down to the next kept node; transformers as they are.
  std::vector<std::vector<Index>> line_segments;  // per reduced line
  for (Index i = 0; i < full.n_nodes(); ++i) {
    if (inner[i]) continue;
    for (Index first : full.children()[i]) {
      if (full.branches()[first].kind != BranchKind::Line) continue;
      std::vector<Index> seg{first};
      Index end = full.branches()[first].to;
      while (inner[end]) {
        seg.push_back(full.children()[end][0]);
        end = full.branches()[seg.back()].to;
      }
      Line merged = fd.lines[full.branches()[first].source];
      merged.from_node = fd.nodes[full.order()[i]].id;
      merged.to_node = fd.nodes[full.order()[end]].id;
      if (seg.size() > 1) {
        merged.r_ohm = merged.x_ohm = merged.g_us = merged.b_us = 0.0;
        for (Index b : seg) {
          const Line& l = fd.lines[full.branches()[b].source];
          merged.r_ohm += l.r_ohm;
          merged.x_ohm += l.x_ohm;
          merged.g_us += l.g_us;
          merged.b_us += l.b_us;
          merged.i_max_a = std::min(merged.i_max_a, l.i_max_a);
        }
      }
      rd.lines.push_back(merged);
      line_segments.push_back(std::move(seg));
    }
  }
  auto out = std::make_shared<ChainReduction>(
      ChainReduction{Network::build(std::move(rd)), {}, {}, {}, {}, {}, {}});
  ChainReduction& red = *out;
  const Network& net = red.net;
  red.segments.resize(net.n_branches());
  red.tightest_segment.resize(net.n_branches());
  std::vector<Index> full_branch_of(net.n_branches());
  for (Index b = 0; b < net.n_branches(); ++b) {
    const BranchPu& br = net.branches()[b];
    red.segments[b] = br.kind == BranchKind::Line
                          ? line_segments[br.source]
                          : std::vector<Index>{full.branch_of_element()[full.n_lines() + br.source]};
    full_branch_of[b] = red.segments[b].front();
    Index tight = red.segments[b].front();
    for (Index s : red.segments[b]) {
      if (full.branches()[s].i_max_from_a < full.branches()[tight].i_max_from_a) tight = s;
    }
    red.tightest_segment[b] = tight;
  }
  std::vector<Index> full_node_of(net.n_nodes());
  red.kept.assign(full.n_nodes(), 0);
  red.model_node.assign(full.n_nodes(), -1);
  for (Index k = 0; k < net.n_nodes(); ++k) {
    const Index fi = full.internal_of_node()[kept_pos[k]];
    const Index ri = net.internal_of_node()[k];
    full_node_of[ri] = fi;
    red.kept[fi] = 1;
    red.model_node[fi] = ri;
  }
  red.model_branch.assign(full.n_branches(), -1);
  for (Index b = 0; b < net.n_branches(); ++b) {
    const std::vector<Index>& seg = red.segments[b];
    double total = 0.0;
    for (Index s : seg) total += std::abs(full.branches()[s].z_pf_pu);
    double before = 0.0;
    for (std::size_t k = 0; k < seg.size(); ++k) {
      red.model_branch[seg[k]] = b;
      before += std::abs(full.branches()[seg[k]].z_pf_pu);
      if (k + 1 < seg.size()) {  // inner node at the segment's far end: the nearer chain end
        red.model_node[full.branches()[seg[k]].to] =
            before <= total - before ? net.branches()[b].from : net.branches()[b].to;
      }
    }
  }
  red.structure = build_socp_structure(net, households, cone_form);
  rekey(red.structure.var_keys, full_branch_of, full_node_of);
  rekey(red.structure.row_keys, full_branch_of, full_node_of);
  red.structure.grid_hash = grid_hash_of(full);
  return out;
}

ReducedDistFlowModel::ReducedDistFlowModel(const Network& full, const Case& c,
                                           const ChainReduction& red,
                                           const CoordinationOptions& opt)
    : full_(full), red_(red), inner_(red.net, c, red.structure, opt) {}

RelaxationGap ReducedDistFlowModel::relaxation_gap(const std::vector<double>& x) const {
  RelaxationGap g = inner_.relaxation_gap(x);
  if (g.branch >= 0) {
    const Index b = red_.net.branch_of_element()[g.branch];
    g.branch = full_.element_of_branch(red_.segments[b].front());
    g.branch_id = full_.element_id(full_.element_of_branch(red_.segments[b].front()));
  }
  return g;
}

std::vector<UnmetLimit> ReducedDistFlowModel::unmet(const std::vector<double>& x) const {
  std::vector<UnmetLimit> out = inner_.unmet(x);
  for (UnmetLimit& u : out) {
    if (u.kind == ViolationKind::Overloading) {
      // The merged line's loading is its current over the tightest rating: that segment's.
      const Index seg = red_.tightest_segment[red_.net.branch_of_element()[u.element]];
      u.element = full_.element_of_branch(seg);
      u.id = full_.element_id(full_.element_of_branch(seg));
    } else {
      u.element = full_.node_position(u.id, "nodes");
    }
  }
  return out;
}

void ReducedDistFlowModel::state(const std::vector<double>& x, VectorXd& vm_pu,
                                 VectorXd& loading_percent) const {
  VectorXd vm_red, loading_red;
  inner_.state(x, vm_red, loading_red);
  const Network& net = red_.net;
  const SocpStructure& s = red_.structure;
  vm_pu.resize(full_.n_nodes());
  for (Index k = 0; k < net.n_nodes(); ++k) {
    vm_pu[full_.node_position(net.data().nodes[k].id, "nodes")] = vm_red[k];
  }
  loading_percent.resize(full_.n_branches());
  for (Index b = 0; b < net.n_branches(); ++b) {
    const std::vector<Index>& seg = red_.segments[b];
    const double loading = loading_red[net.element_of_branch(b)];
    const double i_max = full_.branches()[red_.tightest_segment[b]].i_max_from_a;
    for (Index f : seg) {
      loading_percent[full_.element_of_branch(f)] =
          seg.size() == 1 ? loading : loading * i_max / full_.branches()[f].i_max_from_a;
    }
    // One current l through the chain: each segment's drop with the flow it receives (the
    // sending flow less the losses before it); the drops add up to the merged line's.
    double P = x[s.var_P[b]], Q = x[s.var_Q[b]], v = x[s.var_v[net.branches()[b].from]];
    const double l = x[s.var_l[b]];
    for (std::size_t k = 0; k + 1 < seg.size(); ++k) {
      const Complex z = full_.branches()[seg[k]].z_pf_pu;
      v += -2.0 * (z.real() * P + z.imag() * Q) + std::norm(z) * l;
      P -= z.real() * l;
      Q -= z.imag() * l;
      vm_pu[full_.order()[full_.branches()[seg[k]].to]] = std::sqrt(std::max(0.0, v));
    }
  }
}

void ReducedDistFlowModel::tighten(const std::vector<Violation>& violations,
                                   const std::vector<double>& x) {
  // Worst violation per (kind, model element): voltage by its excess, loading by value / limit
  // (tighten_one scales the limit by limit / value).
  std::map<std::pair<int, Index>, Violation> worst;
  const Network& net = red_.net;
  for (const Violation& v : violations) {
    Violation m = v;
    if (v.kind == ViolationKind::Overloading) {
      const Index b = red_.model_branch[full_.branch_of_element()[v.element]];
      m.element = net.element_of_branch(b);
      m.id = net.element_id(net.element_of_branch(b));
    } else {
      const Index ri = red_.model_node[full_.internal_of_node()[v.element]];
      m.element = net.order()[ri];
      m.id = net.data().nodes[m.element].id;
    }
    const auto key = std::make_pair(static_cast<int>(m.kind), m.element);
    const auto it = worst.find(key);
    const auto severity = [](const Violation& w) {
      return w.kind == ViolationKind::Overloading ? w.value / w.limit : w.excess();
    };
    if (it == worst.end() || severity(m) > severity(it->second)) worst[key] = m;
  }
  std::vector<Violation> mapped;
  for (const auto& kv : worst) mapped.push_back(kv.second);
  inner_.tighten(mapped, x);
}

}  // namespace dercoord
