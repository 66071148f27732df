#include "dercoord/network.hpp"

#include <cmath>
#include <cstdio>
#include <deque>
#include <unordered_map>

#include <Eigen/Dense>

#include "dercoord/errors.hpp"

namespace dercoord {
namespace {

constexpr double kPi = 3.14159265358979323846;

std::string element_path(const char* table, std::size_t pos) {
  return std::string(table) + "[" + std::to_string(pos) + "]";
}

bool finite_non_negative(double v) { return std::isfinite(v) && v >= 0.0; }
bool finite_positive(double v) { return std::isfinite(v) && v > 0.0; }

std::string number_text(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

/// The physical range of a value that passed its sign check (docs/case_format.md, "Value
/// ranges"): outside it the per-unit system means nothing (1e-300 kV, a tap ratio of 1e-300)
/// and the power flow would overflow.
void require_range(ProblemSink& sink, bool sign_ok, double v, double lo, double hi,
                   const std::string& path, const char* unit) {
  if (!sign_ok) return;
  sink.require(v >= lo && v <= hi, path,
               "must be within [" + number_text(lo) + ", " + number_text(hi) + "] " + unit +
                   ", got " + number_text(v));
}

constexpr double kVnMinKv = 0.01, kVnMaxKv = 1000.0;
constexpr double kImpedanceMaxOhm = 1e6, kShuntMaxUs = 1e6;
constexpr double kCurrentMinA = 1e-3, kCurrentMaxA = 1e6;
constexpr double kSnMinKva = 0.1, kSnMaxKva = 1e7;
constexpr double kTapMin = 0.5, kTapMax = 2.0;

void validate_node(const Node& n, const std::string& path, ProblemSink& sink) {
  const bool ok = sink.require(finite_positive(n.vn_kv), path + ".vn_kv", "must be finite and > 0");
  require_range(sink, ok, n.vn_kv, kVnMinKv, kVnMaxKv, path + ".vn_kv", "kV");
}

void validate_line_phase_data(const Line& l, const std::string& path, ProblemSink& sink);

void validate_line(const Line& l, const std::string& path, ProblemSink& sink) {
  const bool r_ok = sink.require(finite_non_negative(l.r_ohm), path + ".r_ohm", "must be finite and >= 0");
  const bool x_ok = sink.require(finite_non_negative(l.x_ohm), path + ".x_ohm", "must be finite and >= 0");
  if (r_ok && x_ok)
    sink.require(l.r_ohm > 0.0 || l.x_ohm > 0.0, path + ".r_ohm",
                 "r_ohm and x_ohm are both 0 (a zero-impedance branch): fuse the two nodes instead");
  require_range(sink, r_ok, l.r_ohm, 0.0, kImpedanceMaxOhm, path + ".r_ohm", "ohm");
  require_range(sink, x_ok, l.x_ohm, 0.0, kImpedanceMaxOhm, path + ".x_ohm", "ohm");
  const bool g_ok = sink.require(finite_non_negative(l.g_us), path + ".g_us", "must be finite and >= 0");
  require_range(sink, g_ok, l.g_us, 0.0, kShuntMaxUs, path + ".g_us", "uS");
  const bool b_ok = sink.require(finite_non_negative(l.b_us), path + ".b_us", "must be finite and >= 0");
  require_range(sink, b_ok, l.b_us, 0.0, kShuntMaxUs, path + ".b_us", "uS");
  const bool i_ok = sink.require(finite_positive(l.i_max_a), path + ".i_max_a", "must be finite and > 0");
  require_range(sink, i_ok, l.i_max_a, kCurrentMinA, kCurrentMaxA, path + ".i_max_a", "A");
  sink.require(l.from_node != l.to_node, path + ".to_node", "equals from_node (a self-loop)");
  validate_line_phase_data(l, path, sink);
}

/// An optional sequence value: finite and in [0, hi] when given.
bool optional_in_range(ProblemSink& sink, const std::optional<double>& v, double hi,
                       const std::string& path, const char* unit) {
  if (!v) return true;
  const bool ok = sink.require(finite_non_negative(*v), path, "must be finite and >= 0");
  require_range(sink, ok, *v, 0.0, hi, path, unit);
  return ok && *v <= hi;
}

/// The three-phase fields of a line (the reader has checked shapes and combinations).
void validate_line_phase_data(const Line& l, const std::string& path, ProblemSink& sink) {
  const bool r0_ok = optional_in_range(sink, l.r0_ohm, kImpedanceMaxOhm, path + ".r0_ohm", "ohm");
  const bool x0_ok = optional_in_range(sink, l.x0_ohm, kImpedanceMaxOhm, path + ".x0_ohm", "ohm");
  optional_in_range(sink, l.g0_us, kShuntMaxUs, path + ".g0_us", "uS");
  optional_in_range(sink, l.b0_us, kShuntMaxUs, path + ".b0_us", "uS");
  if ((l.r0_ohm || l.x0_ohm) && r0_ok && x0_ok)
    sink.require(l.r0_ohm.value_or(l.r_ohm) > 0.0 || l.x0_ohm.value_or(l.x_ohm) > 0.0,
                 path + (l.r0_ohm ? ".r0_ohm" : ".x0_ohm"),
                 "the zero-sequence impedance r0_ohm + j x0_ohm is 0 (a zero-impedance branch)");
  const auto check_matrix = [&](const std::optional<Matrix3d>& m, const char* field, double hi,
                                const char* unit) {
    if (!m) return true;
    const bool ok = m->allFinite() && m->cwiseAbs().maxCoeff() <= hi;
    return sink.require(ok, path + field, "every entry must be finite and within [-" +
                                              number_text(hi) + ", " + number_text(hi) + "] " + unit);
  };
  const bool r_ok = check_matrix(l.r_abc_ohm, ".r_abc_ohm", kImpedanceMaxOhm, "ohm");
  const bool x_ok = check_matrix(l.x_abc_ohm, ".x_abc_ohm", kImpedanceMaxOhm, "ohm");
  check_matrix(l.b_abc_us, ".b_abc_us", kShuntMaxUs, "uS");
  if (!(l.r_abc_ohm && l.x_abc_ohm && r_ok && x_ok)) return;
  sink.require(l.r_abc_ohm->diagonal().minCoeff() >= 0.0, path + ".r_abc_ohm",
               "the self resistances (diagonal) must be >= 0");
  const Matrix3c z = l.r_abc_ohm->cast<Complex>() + Complex(0.0, 1.0) * l.x_abc_ohm->cast<Complex>();
  // Relative to the largest entry: a phase impedance that cannot be inverted makes no branch.
  const double scale = z.cwiseAbs().maxCoeff();
  sink.require(scale > 0.0 && std::abs(z.determinant()) > 1e-12 * scale * scale * scale,
               path + ".r_abc_ohm", "the phase impedance r_abc_ohm + j x_abc_ohm is singular");
}

/// The three-phase fields of a transformer: the zero-sequence short-circuit voltage, with the
/// rules of vk_percent / vkr_percent.
void validate_transformer_phase_data(const Transformer& t, const std::string& path, ProblemSink& sink) {
  bool vk0_ok = true, vkr0_ok = true;
  if (t.vk0_percent) {
    vk0_ok = sink.require(finite_positive(*t.vk0_percent), path + ".vk0_percent", "must be finite and > 0");
    require_range(sink, vk0_ok, *t.vk0_percent, 0.0, 100.0, path + ".vk0_percent", "percent");
    vk0_ok = vk0_ok && *t.vk0_percent <= 100.0;
  }
  if (t.vkr0_percent)
    vkr0_ok = sink.require(finite_non_negative(*t.vkr0_percent), path + ".vkr0_percent", "must be finite and >= 0");
  if (!(t.vk0_percent || t.vkr0_percent) || !vk0_ok || !vkr0_ok) return;
  const double vk0 = t.vk0_percent.value_or(t.vk_percent), vkr0 = t.vkr0_percent.value_or(t.vkr_percent);
  if (std::isfinite(vk0) && std::isfinite(vkr0))
    sink.require(vkr0 <= vk0, path + (t.vkr0_percent ? ".vkr0_percent" : ".vk0_percent"),
                 t.vkr0_percent ? "must be <= vk0_percent (vk_percent when absent)"
                                : "must be >= vkr0_percent (vkr_percent when absent)");
}

void validate_transformer(const Transformer& t, const std::string& path, ProblemSink& sink) {
  validate_transformer_phase_data(t, path, sink);
  const bool sn_ok = sink.require(finite_positive(t.sn_kva), path + ".sn_kva", "must be finite and > 0");
  require_range(sink, sn_ok, t.sn_kva, kSnMinKva, kSnMaxKva, path + ".sn_kva", "kVA");
  const bool hv_ok = sink.require(finite_positive(t.vn_hv_kv), path + ".vn_hv_kv", "must be finite and > 0");
  require_range(sink, hv_ok, t.vn_hv_kv, kVnMinKv, kVnMaxKv, path + ".vn_hv_kv", "kV");
  const bool lv_ok = sink.require(finite_positive(t.vn_lv_kv), path + ".vn_lv_kv", "must be finite and > 0");
  require_range(sink, lv_ok, t.vn_lv_kv, kVnMinKv, kVnMaxKv, path + ".vn_lv_kv", "kV");
  const bool vk_ok = sink.require(finite_positive(t.vk_percent), path + ".vk_percent", "must be finite and > 0");
  require_range(sink, vk_ok, t.vk_percent, 0.0, 100.0, path + ".vk_percent", "percent");
  const bool vkr_ok =
      sink.require(finite_non_negative(t.vkr_percent), path + ".vkr_percent", "must be finite and >= 0");
  if (vk_ok && vkr_ok)
    sink.require(t.vkr_percent <= t.vk_percent, path + ".vkr_percent", "must be <= vk_percent");
  sink.require(finite_non_negative(t.pfe_kw), path + ".pfe_kw", "must be finite and >= 0");
  sink.require(finite_non_negative(t.i0_percent), path + ".i0_percent", "must be finite and >= 0");
  sink.require(std::isfinite(t.shift_deg), path + ".shift_deg", "must be finite");
  const bool tap_ok = sink.require(finite_positive(t.tap_ratio), path + ".tap_ratio", "must be finite and > 0");
  require_range(sink, tap_ok, t.tap_ratio, kTapMin, kTapMax, path + ".tap_ratio", "(HV/LV ratio over nominal)");
  sink.require(t.hv_node != t.lv_node, path + ".lv_node", "equals hv_node (a self-loop)");
}

/// An undirected edge of the topology before orientation.
struct Edge {
  Index a = 0, b = 0;     // node positions
  BranchKind kind = BranchKind::Line;
  Index source = 0;       // position in lines / transformers
};

std::string edge_name(const NetworkData& d, const Edge& e) {
  if (e.kind == BranchKind::Line)
    return element_path("lines", e.source) + " (id " + std::to_string(d.lines[e.source].id) + ")";
  return element_path("transformers", e.source) + " (id " +
         std::to_string(d.transformers[e.source].id) + ")";
}

std::string node_name(const NetworkData& d, Index pos) {
  return element_path("nodes", pos) + " (id " + std::to_string(d.nodes[pos].id) + ")";
}

}  // namespace

/// Series impedance and exact pi equivalent of pandapower's T model of a two-winding
/// transformer, in per-unit of the system base referred to the LV node's nominal voltage.
void detail::transformer_pu(const Transformer& t, double vn_hv_node_kv, double vn_lv_node_kv,
                    BranchPu& br) {
  // Rated LV voltage differing from the node's nominal voltage rescales the impedance base.
  const double lv_scale = (t.vn_lv_kv / vn_lv_node_kv) * (t.vn_lv_kv / vn_lv_node_kv);
  const double z_pu = t.vk_percent / 100.0 * (kBaseMva * 1000.0 / t.sn_kva) * lv_scale;
  const double r_pu = t.vkr_percent / 100.0 * (kBaseMva * 1000.0 / t.sn_kva) * lv_scale;
  const double x_pu = std::sqrt(std::max(0.0, z_pu * z_pu - r_pu * r_pu));
  br.r_pu = r_pu;
  br.x_pu = x_pu;

  const double g_m = t.pfe_kw / 1000.0 / kBaseMva / lv_scale;
  const double y_m = t.i0_percent / 100.0 * (t.sn_kva / 1000.0) / kBaseMva / lv_scale;
  const double b_m = -std::sqrt(std::max(0.0, y_m * y_m - g_m * g_m));  // inductive
  const Complex z(r_pu, x_pu);
  const Complex ym(g_m, b_m);
  if (std::abs(ym) == 0.0) {
    br.z_pf_pu = z;
    br.y_from_pu = br.y_to_pu = Complex(0.0, 0.0);
  } else {
    // Star (z/2, z/2, 1/ym) to delta: exact, so the sweep reproduces the T model.
    const Complex za = 0.5 * z, zb = 0.5 * z, zc = 1.0 / ym;
    const Complex sum = za * zb + za * zc + zb * zc;
    br.z_pf_pu = sum / zc;
    br.y_from_pu = zb / sum;  // 1 / (sum / zb)
    br.y_to_pu = za / sum;
  }
  const double nominal = (t.vn_hv_kv / vn_hv_node_kv) / (t.vn_lv_kv / vn_lv_node_kv);
  br.ratio = std::polar(t.tap_ratio * nominal, t.shift_deg * kPi / 180.0);
  // Current through the winding at each end, rated: sn / (sqrt3 vn) of the winding's voltage.
  br.i_max_from_a = t.sn_kva / (std::sqrt(3.0) * t.vn_hv_kv);
  br.i_max_to_a = t.sn_kva / (std::sqrt(3.0) * t.vn_lv_kv);
}

namespace {

void line_pu(const Line& l, double vn_kv, BranchPu& br) {
  const double z_base_ohm = vn_kv * vn_kv / kBaseMva;
  br.r_pu = l.r_ohm / z_base_ohm;
  br.x_pu = l.x_ohm / z_base_ohm;
  br.z_pf_pu = Complex(br.r_pu, br.x_pu);
  const Complex y_half = 0.5 * Complex(l.g_us, l.b_us) * 1e-6 * z_base_ohm;
  br.y_from_pu = br.y_to_pu = y_half;
  br.ratio = Complex(1.0, 0.0);
  br.i_max_from_a = br.i_max_to_a = l.i_max_a;
}

}  // namespace

std::string to_string(VectorGroup g) { return g == VectorGroup::Dyn ? "Dyn" : "YNyn"; }

VectorGroup parse_vector_group(const std::string& text, const std::string& path) {
  if (text == "Dyn") return VectorGroup::Dyn;
  if (text == "YNyn") return VectorGroup::YNyn;
  throw InputError(path, "must be \"Dyn\" or \"YNyn\", got \"" + text + "\"");
}

/// Every element becomes a branch in element order, oriented as the element itself: the Newton
/// power flow needs no tree, and this keeps branch_of_element() the identity.
void Network::build_meshed_branches() {
  const NetworkData& d = data_;
  const std::size_t n_lines = d.lines.size();
  branches_.resize(n_lines + d.transformers.size());
  children_.assign(d.nodes.size(), {});
  branch_of_element_.resize(branches_.size());
  for (std::size_t k = 0; k < branches_.size(); ++k) {
    BranchPu& br = branches_[k];
    const bool line = k < n_lines;
    const Index src = static_cast<Index>(line ? k : k - n_lines);
    const Index a = node_position_.at(line ? d.lines[src].from_node : d.transformers[src].hv_node);
    const Index b = node_position_.at(line ? d.lines[src].to_node : d.transformers[src].lv_node);
    br.from = internal_of_node_[a];
    br.to = internal_of_node_[b];
    br.kind = line ? BranchKind::Line : BranchKind::Transformer;
    br.source = src;
    br.reversed = false;
    if (line)
      line_pu(d.lines[src], d.nodes[a].vn_kv, br);
    else
      detail::transformer_pu(d.transformers[src], d.nodes[a].vn_kv, d.nodes[b].vn_kv, br);
    br.i_base_from_a = kBaseMva * 1000.0 / (std::sqrt(3.0) * vn_kv_[br.from]);
    br.i_base_to_a = kBaseMva * 1000.0 / (std::sqrt(3.0) * vn_kv_[br.to]);
    branch_of_element_[k] = static_cast<Index>(k);
  }
}

void Network::require_radial(const std::string& who) const {
  if (is_radial()) return;
  const Index loops = n_loops();
  const std::string opening = loops == 1 ? "opening this branch would make it radial"
                                         : "opening this branch removes one of them";
  throw TopologyError(loop_branch_, "is on a loop; " + who + " needs a radial network and this "
                                        "one has " + std::to_string(loops) +
                                        (loops == 1 ? " loop (" : " independent loops (") +
                                        opening + ")");
}

Index Network::position_of(Id id) const noexcept {
  const auto it = node_position_.find(id);
  return it == node_position_.end() ? -1 : it->second;
}

Index Network::node_position(Id id, const std::string& path) const {
  const Index pos = position_of(id);
  if (pos < 0) throw InputError(path, "unknown node id " + std::to_string(id));
  return pos;
}

namespace {

using NodeIndex = std::unordered_map<Id, Index>;

/// Node positions by id; reports bad nodes and repeated ids.
NodeIndex index_nodes(const NetworkData& d, ProblemSink& sink) {
  NodeIndex pos;
  for (std::size_t i = 0; i < d.nodes.size(); ++i) {
    const std::string path = element_path("nodes", i);
    validate_node(d.nodes[i], path, sink);
    const auto [it, fresh] = pos.emplace(d.nodes[i].id, static_cast<Index>(i));
    if (!fresh)
      sink.input(path + ".id", "duplicate id " + std::to_string(d.nodes[i].id) + " (also nodes[" +
                                   std::to_string(it->second) + "])");
  }
  return pos;
}

/// The position of node `id`; nullopt (reported as Network::node_position words it) if unknown.
std::optional<Index> find_node(const NodeIndex& pos, Id id, const std::string& path, ProblemSink& sink) {
  const auto it = pos.find(id);
  if (it != pos.end()) return it->second;
  sink.input(path, "unknown node id " + std::to_string(id));
  return std::nullopt;
}

void validate_slack(const Slack& s, ProblemSink& sink) {
  const bool vm_ok = sink.require(std::isfinite(s.vm_pu) && s.vm_pu > 0.0, "slack.vm_pu", "must be finite and > 0");
  require_range(sink, vm_ok, s.vm_pu, 0.5, 2.0, "slack.vm_pu", "pu");
  sink.require(std::isfinite(s.va_deg), "slack.va_deg", "must be finite");
}

/// "duplicate id 7 (also lines[2])" unless `id` is new in `seen`.
void check_unique(std::unordered_map<Id, std::size_t>& seen, Id id, std::size_t k,
                  const char* table, ProblemSink& sink) {
  const auto [it, fresh] = seen.emplace(id, k);
  if (!fresh)
    sink.input(element_path(table, k) + ".id", "duplicate id " + std::to_string(id) + " (also " +
                                                  element_path(table, it->second) + ")");
}

/// The branches as undirected edges, lines then transformers (edge index = element index when
/// nothing was reported). Branch ids are unique per table: they are separate id spaces.
std::vector<Edge> branch_edges(const NetworkData& d, const NodeIndex& pos, ProblemSink& sink) {
  std::vector<Edge> edges;
  std::unordered_map<Id, std::size_t> seen;
  for (std::size_t k = 0; k < d.lines.size(); ++k) {
    const std::string path = element_path("lines", k);
    const Line& l = d.lines[k];
    check_unique(seen, l.id, k, "lines", sink);
    const std::optional<Index> a = find_node(pos, l.from_node, path + ".from_node", sink);
    const std::optional<Index> b = find_node(pos, l.to_node, path + ".to_node", sink);
    validate_line(l, path, sink);
    if (!a || !b) continue;
    // A bad vn_kv is reported with its node, not again as a mismatch.
    const bool rated = finite_positive(d.nodes[*a].vn_kv) && finite_positive(d.nodes[*b].vn_kv);
    if (rated && d.nodes[*a].vn_kv != d.nodes[*b].vn_kv)
      sink.input(path, "connects nodes of different nominal voltage (" +
                           std::to_string(d.nodes[*a].vn_kv) + " and " +
                           std::to_string(d.nodes[*b].vn_kv) + " kV)");
    edges.push_back({*a, *b, BranchKind::Line, static_cast<Index>(k)});
  }
  seen.clear();
  for (std::size_t k = 0; k < d.transformers.size(); ++k) {
    const std::string path = element_path("transformers", k);
    const Transformer& t = d.transformers[k];
    check_unique(seen, t.id, k, "transformers", sink);
    const std::optional<Index> a = find_node(pos, t.hv_node, path + ".hv_node", sink);
    const std::optional<Index> b = find_node(pos, t.lv_node, path + ".lv_node", sink);
    validate_transformer(t, path, sink);
    if (a && b) edges.push_back({*a, *b, BranchKind::Transformer, static_cast<Index>(k)});
  }
  return edges;
}

/// The outcome of the breadth-first search from the slack.
struct Search {
  std::vector<Index> order;             // internal -> position
  std::vector<Index> internal_of_node;  // position -> internal
  std::vector<Index> parent_edge;       // position -> edge reaching it first (-1: the slack)
  std::string loop_branch;              // meshed: a branch on a loop
};

/// Breadth-first from the slack: orients every branch and finds loops and islands (reported to
/// `sink` as TopologyError; a loop only under RadialOnly).
Search search_from_slack(const NetworkData& d, const std::vector<Edge>& edges, Index slack,
                         Topology topology, ProblemSink& sink) {
  const auto n = static_cast<Index>(d.nodes.size());
  std::vector<std::vector<Index>> incident(n);
  for (std::size_t e = 0; e < edges.size(); ++e) {
    incident[edges[e].a].push_back(static_cast<Index>(e));
    incident[edges[e].b].push_back(static_cast<Index>(e));
  }
  Search s;
  s.order.reserve(n);
  s.internal_of_node.assign(n, -1);
  s.parent_edge.assign(n, -1);
  std::vector<char> edge_used(edges.size(), 0);
  std::deque<Index> queue{slack};
  s.internal_of_node[slack] = 0;
  s.order.push_back(slack);
  while (!queue.empty()) {
    const Index u = queue.front();
    queue.pop_front();
    for (Index e : incident[u]) {
      if (edge_used[e]) continue;
      edge_used[e] = 1;
      const Index w = edges[e].a == u ? edges[e].b : edges[e].a;
      if (s.internal_of_node[w] >= 0) {
        if (topology == Topology::RadialOnly)
          sink.topology(edge_name(d, edges[e]),
                        "closes a loop (node " + std::to_string(d.nodes[w].id) +
                            " is reached twice from the slack); the network must be radial");
        // Meshed on request: the first loop-closing edge is on a cycle, the one to name.
        else if (s.loop_branch.empty())
          s.loop_branch = edge_name(d, edges[e]);
        continue;
      }
      s.internal_of_node[w] = static_cast<Index>(s.order.size());
      s.order.push_back(w);
      s.parent_edge[w] = e;
      queue.push_back(w);
    }
  }
  for (Index i = 0; i < n; ++i)
    if (s.internal_of_node[i] < 0) sink.topology(node_name(d, i), "has no path to the slack (an island)");
  return s;
}

/// The edge of element `e` (lines, then transformers).
Edge edge_of_element(const NetworkData& d, const NodeIndex& pos, Index e) {
  const auto n_lines = static_cast<Index>(d.lines.size());
  if (e < n_lines) return {pos.at(d.lines[e].from_node), pos.at(d.lines[e].to_node), BranchKind::Line, e};
  const Transformer& t = d.transformers[e - n_lines];
  return {pos.at(t.hv_node), pos.at(t.lv_node), BranchKind::Transformer, e - n_lines};
}

}  // namespace

Network Network::build(NetworkData data, Topology topology) {
  ProblemSink first_error;  // throws at the first problem, so the optional is always set
  return std::move(*build_checked(std::move(data), topology, first_error));
}

std::optional<Network> Network::build_checked(NetworkData data, Topology topology, ProblemSink& sink) {
  Network net;
  net.data_ = std::move(data);
  const NetworkData& d = net.data_;
  const auto n = static_cast<Index>(d.nodes.size());
  if (n == 0) {
    sink.input("nodes", "the network has no nodes");
    return std::nullopt;
  }
  const std::size_t before = sink.count();
  net.node_position_ = index_nodes(d, sink);
  validate_slack(d.slack, sink);
  const std::optional<Index> slack = find_node(net.node_position_, d.slack.node, "slack.node", sink);
  const std::vector<Edge> edges = branch_edges(d, net.node_position_, sink);
  if (sink.count() > before) return std::nullopt;  // the topology of bad tables is guesswork

  Search s = search_from_slack(d, edges, *slack, topology, sink);
  if (sink.count() > before) return std::nullopt;
  net.order_ = std::move(s.order);
  net.internal_of_node_ = std::move(s.internal_of_node);
  net.loop_branch_ = std::move(s.loop_branch);
  net.vn_kv_.resize(n);
  for (Index k = 0; k < n; ++k) net.vn_kv_[k] = d.nodes[net.order_[k]].vn_kv;
  if (!net.is_radial()) {
    net.build_meshed_branches();
    return net;
  }
  if (!net.build_radial_branches(s.parent_edge, sink)) return std::nullopt;
  net.build_sweep_arrays();
  return net;
}

bool Network::build_radial_branches(const std::vector<Index>& parent_element, ProblemSink& sink) {
  const NetworkData& d = data_;
  const auto n = static_cast<Index>(d.nodes.size());
  const std::size_t before = sink.count();
  branches_.resize(n - 1);
  children_.assign(n, {});
  branch_of_element_.assign(d.lines.size() + d.transformers.size(), -1);
  for (Index k = 1; k < n; ++k) {
    const Index child_pos = order_[k];
    const Index element = parent_element[child_pos];
    const Edge e = edge_of_element(d, node_position_, element);
    BranchPu& br = branches_[k - 1];
    const Index parent_pos = e.a == child_pos ? e.b : e.a;
    br.from = internal_of_node_[parent_pos];
    br.to = k;
    br.kind = e.kind;
    br.reversed = parent_pos != e.a;
    br.source = e.source;
    if (e.kind == BranchKind::Line) {
      line_pu(d.lines[e.source], d.nodes[parent_pos].vn_kv, br);
    } else if (br.reversed) {
      sink.topology(edge_name(d, e),
                    "is fed from its LV side; the slack must be on the HV side of every transformer");
      continue;
    } else {
      detail::transformer_pu(d.transformers[e.source], d.nodes[parent_pos].vn_kv, d.nodes[child_pos].vn_kv, br);
    }
    br.i_base_from_a = kBaseMva * 1000.0 / (std::sqrt(3.0) * vn_kv_[br.from]);
    br.i_base_to_a = kBaseMva * 1000.0 / (std::sqrt(3.0) * vn_kv_[br.to]);
    children_[br.from].push_back(k - 1);
    branch_of_element_[element] = k - 1;
  }
  return sink.count() == before;
}

void Network::build_sweep_arrays() {
  SweepArrays& sw = sweep_;
  for (const BranchPu& br : branches_) {
    sw.from.push_back(br.from);
    sw.z_pu.push_back(br.z_pf_pu);
    sw.y_from_pu.push_back(br.y_from_pu);
    sw.y_to_pu.push_back(br.y_to_pu);
    sw.inv_ratio.push_back(1.0 / br.ratio);
    sw.inv_conj_ratio.push_back(1.0 / std::conj(br.ratio));
    sw.unit_ratio.push_back(br.ratio == Complex(1.0, 0.0));
    sw.plain.push_back(sw.unit_ratio.back() && br.y_from_pu == Complex(0.0, 0.0) &&
                       br.y_to_pu == Complex(0.0, 0.0));
  }
}

}  // namespace dercoord
