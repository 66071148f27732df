#pragma once
/// The radial network model.
///
/// Input: `NetworkData` (nodes, lines, transformers, slack) in engineering units, as read from a
/// case or built by the pandapower importer. `Network::build` validates it (finite, non-negative
/// impedances; positive ratings; unique ids; every reference resolves; radial: exactly one path
/// from every node to the slack) and throws `InputError` / `TopologyError` naming the element.
///
/// Branch models (pandapower's conventions, so results match `runpp`):
/// - line: series z = r + jx (ohm), shunt y = g + jb split half to each end (pi model).
/// - two-winding transformer: series z from vk%, vkr% on its rating, magnetising admittance from
///   pfe_kw and i0% in the middle of a T (leakage split 50/50), converted exactly to a pi
///   (star-delta), behind an ideal transformer on the HV side with complex ratio
///   t = tap_ratio * exp(j shift): LV angle = HV angle - shift (Dyn5: -150 deg).
/// The power flow and the coordination model both use the full pi: its series impedance
/// (`BranchPu::z_pf_pu`) and its shunts (`y_from_pu`, `y_to_pu`), which the SOCP carries in its
/// node balances and terminal currents (distflow_model.hpp).
///
/// Internally nodes are renumbered in breadth-first order from the slack (`order()`), so each
/// sweep is a single pass over contiguous arrays; this is computed once in `build`.
///
/// Meshed networks (loops, parallel branches) are accepted only on request
/// (`Topology::AllowMeshed`), for the Newton-Raphson power flow. A meshed network keeps every
/// branch in element order (lines, then transformers), each oriented as the element itself
/// (from_node / hv_node is `from`); it has no sweep arrays and no children. The sweep and the
/// coordination model call `require_radial()`, which names a branch on a loop.
#include <array>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "dercoord/errors.hpp"
#include "dercoord/types.hpp"

namespace dercoord {

struct Node {
  Id id = 0;           ///< user id (unique)
  double vn_kv = 0.4;  ///< nominal line-to-line voltage (kV), > 0
  std::string name;    ///< free text
};

struct Line {
  Id id = 0;
  Id from_node = 0;     ///< node id
  Id to_node = 0;       ///< node id
  double r_ohm = 0.0;   ///< series resistance of the whole line (ohm), >= 0
  double x_ohm = 0.0;   ///< series reactance (ohm), >= 0
  double g_us = 0.0;    ///< total shunt conductance (microsiemens), >= 0
  double b_us = 0.0;    ///< total shunt susceptance (microsiemens), >= 0 (capacitive)
  double i_max_a = 0.0; ///< thermal rating (A), > 0, per conductor
  std::string name;
  // Three-phase data (docs/case_format.md, "Three-phase (unbalanced) cases"); only the
  // unbalanced engines read them. Absent sequence data default to the positive sequence.
  std::optional<double> r0_ohm, x0_ohm;  ///< zero-sequence series impedance (ohm), >= 0
  std::optional<double> g0_us, b0_us;    ///< zero-sequence shunt (microsiemens), >= 0
  /// Phase-frame series impedance (ohm, symmetric, neutral Kron-reduced): both or neither.
  std::optional<Matrix3d> r_abc_ohm, x_abc_ohm;
  std::optional<Matrix3d> b_abc_us;      ///< phase-frame shunt susceptance (microsiemens)
};

/// Winding connection of a two-winding transformer (HV, LV); the clock angle is shift_deg.
enum class VectorGroup : std::uint8_t { Dyn = 0, YNyn = 1 };
std::string to_string(VectorGroup g);
/// "Dyn" | "YNyn"; throws InputError(path, ...) otherwise.
VectorGroup parse_vector_group(const std::string& text, const std::string& path);

struct Transformer {
  Id id = 0;
  Id hv_node = 0;
  Id lv_node = 0;
  double sn_kva = 0.0;        ///< rated power (kVA), > 0
  double vn_hv_kv = 0.0;      ///< rated HV voltage (kV), > 0
  double vn_lv_kv = 0.0;      ///< rated LV voltage (kV), > 0
  double vk_percent = 0.0;    ///< short-circuit voltage (% of rated), > 0
  double vkr_percent = 0.0;   ///< its real part (%), 0 <= vkr <= vk
  double pfe_kw = 0.0;        ///< iron losses (kW), >= 0
  double i0_percent = 0.0;    ///< no-load current (% of rated), >= 0
  double shift_deg = 0.0;     ///< phase shift HV -> LV (deg); Dyn5 = 150
  double tap_ratio = 1.0;     ///< off-nominal ratio on the HV side (pu), > 0
  std::string name;
  VectorGroup vector_group = VectorGroup::Dyn;  ///< only the unbalanced engines read it
  std::optional<double> vk0_percent;   ///< zero-sequence short-circuit voltage (%); vk_percent
  std::optional<double> vkr0_percent;  ///< its real part (%); vkr_percent when absent
};

struct Slack {
  Id node = 0;          ///< node id of the slack (MV side of the MV/LV transformer)
  double vm_pu = 1.0;   ///< fixed voltage magnitude (pu), > 0
  double va_deg = 0.0;  ///< fixed voltage angle (deg)
};

struct NetworkData {
  std::vector<Node> nodes;
  std::vector<Line> lines;
  std::vector<Transformer> transformers;
  Slack slack;
  double f_hz = 50.0;  ///< system frequency (Hz), for nothing but documentation today
};

enum class BranchKind : std::uint8_t { Line = 0, Transformer = 1 };

/// Per-unit parameters of one branch, oriented from the slack side (`from`) to the far side.
struct BranchPu {
  Index from = 0;          ///< internal node index on the slack side (parent)
  Index to = 0;            ///< internal node index on the far side (child)
  BranchKind kind = BranchKind::Line;
  Index source = 0;        ///< position in NetworkData::lines or ::transformers
  /// Series resistance / reactance as given (system base): for a transformer the short-circuit
  /// impedance from vk%, vkr% before the T is converted to the pi, for a line equal to z_pf_pu.
  /// Neither the power flow nor the SOCP reads them (both use z_pf_pu); kept for inspection.
  double r_pu = 0.0;
  double x_pu = 0.0;
  Complex z_pf_pu;         ///< series impedance of the power-flow pi model
  Complex y_from_pu;       ///< pi shunt at the from end (after the ideal transformer)
  Complex y_to_pu;         ///< pi shunt at the to end
  Complex ratio{1.0, 0.0}; ///< ideal transformer on the from side: V_internal = V_from / ratio
  bool reversed = false;   ///< the element's own from end (from_node / hv_node) is `to` here
  double i_base_from_a = 0.0;  ///< current base at the from node (A per pu)
  double i_base_to_a = 0.0;    ///< current base at the to node (A per pu)
  double i_max_from_a = 0.0;   ///< rating expressed at the from end (A); loading = max over ends
  double i_max_to_a = 0.0;     ///< rating expressed at the to end (A)
};

/// The admittances of one branch's two-port, I = Y V with currents into the branch at each
/// end: the pi (series z, shunts y_from, y_to) behind an ideal transformer V_internal =
/// V_from / ratio on the from side, with power conservation through it (I_from = I_internal /
/// conj(ratio)).
struct TwoPort {
  Complex ff, ft, tf, tt;
};
inline TwoPort pi_two_port(Complex z, Complex y_from, Complex y_to, Complex ratio) {
  const Complex ys = 1.0 / z;
  return {(ys + y_from) / std::norm(ratio), -ys / std::conj(ratio), -ys / ratio, ys + y_to};
}

/// The branch data the sweep touches, as contiguous arrays (branch b feeds internal node b + 1).
/// Kept beside `BranchPu` because the sweep's inner loop is memory-bound on large feeders.
struct SweepArrays {
  std::vector<Index> from;            ///< parent internal node of each branch
  std::vector<Complex> z_pu;          ///< series impedance (pi model)
  std::vector<Complex> y_from_pu;     ///< pi shunt, from end
  std::vector<Complex> y_to_pu;       ///< pi shunt, to end
  std::vector<Complex> inv_ratio;     ///< 1 / ratio: V_internal = V_from * inv_ratio
  std::vector<Complex> inv_conj_ratio;///< 1 / conj(ratio): I_from = I_internal * inv_conj_ratio
  std::vector<char> unit_ratio;       ///< ratio == 1 (every line): the sweep skips the ideal transformer
  std::vector<char> plain;            ///< unit ratio and no shunts: the sweep's cheapest case
};

/// What topology `Network::build` accepts. RadialOnly rejects loops (the sweep and the
/// coordination model need a tree); AllowMeshed keeps them for the Newton power flow.
enum class Topology : std::uint8_t { RadialOnly = 0, AllowMeshed = 1 };

/// An immutable, validated network (radial unless built with AllowMeshed). Safe to share
/// between threads.
class Network {
 public:
  /// Validate and build. Throws InputError / TopologyError naming the element. With
  /// AllowMeshed, a loop is kept (is_radial() false) instead of being a TopologyError; a radial
  /// network is built the same way under both options.
  static Network build(NetworkData data, Topology topology = Topology::RadialOnly);
  /// The same checks, reported to `sink`: nullopt when any was reported. The topology is
  /// checked only when the element tables are valid (a bad reference would make it guesswork).
  static std::optional<Network> build_checked(NetworkData data, Topology topology, ProblemSink& sink);

  /// False when the network has a loop (only possible with Topology::AllowMeshed).
  bool is_radial() const noexcept { return loop_branch_.empty(); }
  /// Independent loops: branches - nodes + 1 (0 when radial).
  Index n_loops() const noexcept { return n_branches() - n_nodes() + 1; }
  /// A branch on a loop, e.g. "lines[7] (id 42)" (the first one breadth-first search from the
  /// slack finds closing a loop); empty when radial.
  const std::string& loop_branch() const noexcept { return loop_branch_; }
  /// Throws TopologyError(loop_branch(), ...) saying that `who` needs a radial network and that
  /// opening that branch would make it radial (or remove one of the loops). No-op when radial.
  void require_radial(const std::string& who) const;

  const NetworkData& data() const noexcept { return data_; }
  Index n_nodes() const noexcept { return static_cast<Index>(data_.nodes.size()); }
  Index n_branches() const noexcept { return static_cast<Index>(branches_.size()); }
  Index n_lines() const noexcept { return static_cast<Index>(data_.lines.size()); }
  Index n_transformers() const noexcept { return static_cast<Index>(data_.transformers.size()); }

  /// Internal node index -> position in data().nodes. Internal index 0 is the slack; the
  /// internal order is breadth-first, so a parent always comes before its children (meshed: a
  /// node comes after the node it was first reached from).
  const std::vector<Index>& order() const noexcept { return order_; }
  /// Position in data().nodes -> internal node index.
  const std::vector<Index>& internal_of_node() const noexcept { return internal_of_node_; }
  /// Radial: branch b feeds internal node b + 1 (every non-slack node has exactly one parent
  /// branch). Meshed: element order (lines, then transformers), the element's own orientation.
  const std::vector<BranchPu>& branches() const noexcept { return branches_; }
  /// Position in lines then transformers (lines first) -> branch index.
  const std::vector<Index>& branch_of_element() const noexcept { return branch_of_element_; }
  /// Branch b's position in lines then transformers (the inverse of branch_of_element).
  Index element_of_branch(Index b) const noexcept {
    const BranchPu& br = branches_[b];
    return br.kind == BranchKind::Line ? br.source : n_lines() + br.source;
  }
  /// The user id of the element at `position` in lines then transformers.
  Id element_id(Index position) const noexcept {
    return position < n_lines() ? data_.lines[position].id : data_.transformers[position - n_lines()].id;
  }
  /// Children branches of each internal node.
  const std::vector<std::vector<Index>>& children() const noexcept { return children_; }
  /// The same branch data as contiguous arrays, for the power-flow sweeps.
  const SweepArrays& sweep_arrays() const noexcept { return sweep_; }
  /// Voltage base of each internal node (kV).
  const std::vector<double>& vn_kv() const noexcept { return vn_kv_; }

  /// Position in data().nodes of a node id; throws InputError(path, ...) if unknown.
  Index node_position(Id id, const std::string& path) const;
  /// Position of node `id`, or -1 if there is none (no error, no string: for hot loops).
  Index position_of(Id id) const noexcept;

 private:
  /// Meshed: every element becomes a branch, element order and orientation (network.cpp).
  void build_meshed_branches();
  /// Radial: branch b feeds internal node b + 1, from the breadth-first search's parent edges
  /// (`parent_element[pos]`: lines then transformers; -1 for the slack). False if a
  /// transformer is fed from its LV side (reported to `sink`).
  bool build_radial_branches(const std::vector<Index>& parent_element, ProblemSink& sink);
  void build_sweep_arrays();

  NetworkData data_;
  std::vector<Index> order_;
  std::vector<Index> internal_of_node_;
  std::vector<BranchPu> branches_;
  std::vector<Index> branch_of_element_;
  std::vector<std::vector<Index>> children_;
  std::vector<double> vn_kv_;
  SweepArrays sweep_;
  std::unordered_map<Id, Index> node_position_;
  std::string loop_branch_;  // empty when radial
};

namespace detail {
/// Per-unit pi of a transformer (network.cpp), from vk_percent / vkr_percent and the
/// magnetising data; the phase frame calls it again with the zero-sequence vk0 / vkr0.
void transformer_pu(const Transformer& t, double vn_hv_node_kv, double vn_lv_node_kv, BranchPu& br);
}  // namespace detail

}  // namespace dercoord
