#pragma once
/// The phase-frame (three-phase) network model, built from a validated `Network`.
///
/// The phase frame adds to every branch of the `Network` (same internal node order, same
/// branch order and orientation, radial or meshed alike) its two-port admittance in phase
/// coordinates: 3x3 complex blocks ff, ft, tf, tt (pu) with I_from = ff V_from + ft V_to and
/// I_to = tf V_from + tt V_to, currents into the branch, V and I per phase a, b, c.
///
/// Per-unit system: the phase voltage base is vn_kv / sqrt(3), the current and impedance bases
/// are the balanced model's (network.hpp), so a phase's power base is kBaseMva / 3 and the
/// positive-sequence network is exactly the balanced one.
///
/// Neutral: Kron-reduced, grounded at every node (what sequence data imply; docs/case_format.md,
/// "Three-phase (unbalanced) cases"); loads are phase to neutral.
///
/// Branch models:
/// - line: series Z_abc and shunt Y_abc (half at each end), either given (`r_abc_ohm`,
///   `x_abc_ohm`, `b_abc_us`) or from sequence data, a transposed line: Z_abc = A diag(Z0, Z1,
///   Z1) A^-1, i.e. Z_s = (Z0 + 2 Z1) / 3 on the diagonal and Z_m = (Z0 - Z1) / 3 off it.
/// - transformer: the balanced pi per sequence, put into the phase frame with A: positive
///   sequence with the ratio t = tap * exp(j shift) (as the balanced model), negative sequence
///   with conj(t) (the clock turns it the other way), zero sequence by vector group: Dyn blocks
///   it on the HV side (the delta) and grounds the LV side through the zero-sequence pi (vk0,
///   vkr0, the same magnetising branch) whose HV terminal the delta short-circuits; YNyn passes
///   it through that pi with the ratio t (physical for shift 0 or 180 deg).
/// Here A = [[1, 1, 1], [1, a^2, a], [1, a, a^2]], a = exp(j 120 deg), V_abc = A V_012.
///
/// The slack is a stiff balanced positive-sequence source: phase a at slack.vm_pu, va_deg,
/// phases b and c 120 deg behind and ahead.
#include <memory>
#include <vector>

#include "dercoord/case.hpp"
#include "dercoord/newton_power_flow.hpp"

namespace dercoord {

namespace detail {
template <class Block>
struct SweepBranches;  // sweep_core.hpp
}

/// One branch in the phase frame (pu, BranchPu orientation: from = slack side).
struct PhaseBranch {
  Matrix3c ff, ft, tf, tt;
};

/// A (3x3) from the sequence admittances or impedances of a symmetric element:
/// A diag(zero, positive, negative) A^-1.
Matrix3c phase_from_sequence(Complex zero, Complex positive, Complex negative);

/// Positive- and negative-sequence voltages of a phase triple (pu), V_012 = A^-1 V_abc.
Complex positive_sequence(const Vector3c& v_abc);
Complex negative_sequence(const Vector3c& v_abc);

class PhaseNetwork {
 public:
  /// The 3x3 blocks of every branch of `net`, which is copied: a PhaseNetwork stands alone
  /// (immutable, safe to share between threads, as Network).
  explicit PhaseNetwork(const Network& net);

  const Network& network() const noexcept { return net_; }
  Index n_nodes() const noexcept { return net_.n_nodes(); }
  /// Same index as Network::branches().
  const std::vector<PhaseBranch>& branches() const noexcept { return branches_; }
  /// The phase-frame bus admittance matrix (pu), 3 n x 3 n, row 3 k + p for internal node k
  /// and phase p (0 = a); the slack's three phases come first.
  SparseMatrixXc admittance_matrix() const;
  /// Flat start (3 n, the same layout): the balanced flat start times (1, a^2, a) per node.
  const VectorXc& flat_start_pu() const noexcept { return flat_pu_; }
  /// Unwrapped flat angle per phase node (rad): the balanced flat angle, -120 deg for b,
  /// +120 deg for c (so results keep the transformer shifts unwrapped, as the balanced ones).
  const VectorXd& flat_angle_rad() const noexcept { return flat_angle_rad_; }
  /// The sweep's per-branch matrices (sweep_core.hpp), built with the model: their 3x3
  /// inverses cost more than a solve's iterations, so no solve rebuilds them.
  const detail::SweepBranches<Matrix3c>& sweep_branches() const noexcept { return *sweep_; }

 private:
  Network net_;
  std::vector<PhaseBranch> branches_;
  std::shared_ptr<const detail::SweepBranches<Matrix3c>> sweep_;  // immutable, so shared by copies
  VectorXc flat_pu_;
  VectorXd flat_angle_rad_;
};

/// Net injection per node and phase (kW, kvar; NetworkData node order, nodes x 3, generation
/// positive) of all households at given set-points: the base load on the household's phase,
/// each device on its own (a third per phase for "abc"); the signs of household_injection.
void phase_node_injections(const Network& net, const std::vector<Household>& households,
                           const std::vector<HouseholdSetpoint>& setpoints, RowMatrixXd& p_kw,
                           RowMatrixXd& q_kvar);

}  // namespace dercoord
