#pragma once
/// Exact reduction of injection-free chains before the coordination model is built
/// (docs/coordination.md, "Chain reduction").
///
/// A node without a household, with exactly one child branch, whose parent and child branches
/// are both lines of its own voltage level without shunts, carries no injection: the current
/// through its two lines is one and the same. Every maximal run of such nodes is cut out and
/// its lines become one line of the model:
/// - series r, x summed (ohm; one voltage level, so the per-unit values add as well);
/// - the rating: the chain's tightest i_max_a (the current is the same in every segment);
/// - no shunts: a section with line charging is never merged. Moving the charging of the
///   inner nodes to the chain's ends (half to each, or by the lever rule, which is the same on
///   equal sections) moved the optimum by 1.8e-5 relative at 5 uS per section and 1e-4 at
///   30 uS on the stress feeder (tests/cpp/test_chain_reduction.cpp): second-order loss
///   errors, amplified when a re-check round weighs the losses with the raised loss cost.
///   So the SimBench grids (every line charged) are not reduced; the IEEE European LV feeder
///   and the synthetic chains (no line charging) are;
/// - transformers are never merged, nor a node that has a household (with or without devices:
///   the set of merged nodes depends only on the network and the households' nodes).
/// Voltage limits: the model enforces the band at the chain's end nodes only. Along a chain of
/// one current, v_k = v_0 - 2 t_k (R P + X Q) + t_k^2 |Z|^2 l when the segments share r/x
/// (t_k: the fraction of the chain's impedance Z = R + jX before node k), a convex function
/// of t_k: the upper bound at the inner nodes is implied by the ends, the lower one unless
/// 0 < R P + X Q < |Z|^2 l (active and reactive flow pushing the voltage opposite ways, e.g.
/// PV export with reactive import: the minimum is then inside the chain). Whatever is not
/// implied (the lower bound in that case, segments with different r/x) the AC re-check on the
/// full network sees, and its violation tightens the bound of the nearer chain end (by
/// impedance).
/// The merged line's element is named by its first segment (the one nearest the slack): its
/// warm-start keys, relaxation gap; an unmet loading limit names the tightest-rated segment.
#include <memory>
#include <mutex>
#include <vector>

#include "dercoord/coordination_model.hpp"
#include "dercoord/distflow_model.hpp"
#include "dercoord/network.hpp"

namespace dercoord {

/// The reduced network and the maps between its elements and the full network's.
struct ChainReduction {
  Network net;                 ///< the model's network (kept nodes, merged lines)
  SocpStructure structure;     ///< DistFlow on `net`, keys and grid hash of the full network
  /// Per reduced internal branch: the full network's internal branches it stands for, slack
  /// side first (one for a branch that was not merged).
  std::vector<std::vector<Index>> segments;
  /// Per reduced internal branch: the segment with the tightest rating.
  std::vector<Index> tightest_segment;
  /// Per full internal node: the reduced internal node that stands for it (itself when kept;
  /// the nearer chain end by series impedance when it is an inner node).
  std::vector<Index> model_node;
  /// Per full internal node: whether it is kept in the model.
  std::vector<char> kept;
  /// Per full internal branch: the reduced internal branch it belongs to.
  std::vector<Index> model_branch;
};

/// Build the reduction for `households` (only their nodes matter) and its DistFlow structure
/// (`cone_form`); null when no chain can be merged. Throws InputError if a household's node
/// is unknown.
std::shared_ptr<const ChainReduction> reduce_chains(const Network& full, const std::vector<Household>& households,
                             ConeForm cone_form);

/// Built once per structure, on first use (`coordinate` with `reduce_chains`): the structure
/// is shared between threads, so the first caller builds it under `once`.
struct ChainReductionCache {
  std::once_flag once;
  std::shared_ptr<const ChainReduction> value;
};

/// DistFlow on the reduced network as the round loop sees it: every readout is mapped back to
/// the full network's elements, every re-check violation on the full network onto the model.
class ReducedDistFlowModel final : public CoordinationModel {
 public:
  /// `full`, `c`, `red` and `opt` must outlive the model.
  ReducedDistFlowModel(const Network& full, const Case& c, const ChainReduction& red,
                       const CoordinationOptions& opt);

  const QcqpStructure& qcqp() const override { return inner_.qcqp(); }
  QcqpStepData step_data() const override { return inner_.step_data(); }
  std::vector<HouseholdSetpoint> setpoints(const std::vector<double>& x) const override {
    return inner_.setpoints(x);
  }
  ObjectiveParts objective(const QcqpStepData& d, const std::vector<double>& x) const override {
    return inner_.objective(d, x);
  }
  RelaxationGap relaxation_gap(const std::vector<double>& x) const override;
  std::vector<UnmetLimit> unmet(const std::vector<double>& x) const override;
  /// Inner nodes: voltages interpolated along the chain from its one current and the segment
  /// impedances (exact for the model: the drops add up to the merged line's); every segment:
  /// the chain's current over its own rating.
  void state(const std::vector<double>& x, VectorXd& vm_pu,
             VectorXd& loading_percent) const override;
  bool raise_loss_weights(const std::vector<double>& x, const std::vector<double>& lambda,
                          int& n_inexact) override {
    return inner_.raise_loss_weights(x, lambda, n_inexact);
  }
  /// Each violation moves to the model element that stands for it; of several on one model
  /// element (segments of one chain) only the worst tightens it.
  void tighten(const std::vector<Violation>& violations, const std::vector<double>& x) override;

 private:
  const Network& full_;
  const ChainReduction& red_;
  DistFlowModel inner_;
};

}  // namespace dercoord
