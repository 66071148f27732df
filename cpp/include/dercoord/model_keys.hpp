#pragma once
/// Warm-start identity of a model: which grid and which layout a solver point belongs to, and
/// what each of its variables and rows stands for.
///
/// A solver point (ipopt_socp.hpp, `PrimalDualPoint`) carries the two hashes and the keys of
/// the structure it came from. Same layout: it is used as it is. Same grid, other layout (an
/// EV began charging, so its variables appeared): it is carried over element by element
/// through the keys. Other grid: never used. Kept apart from the formulation so that a second
/// one (LinDist3Flow) keys its elements the same way; a key is (kind, owner) and a phase would
/// go into the owner bits.
#include <cstdint>
#include <vector>

#include "dercoord/household.hpp"
#include "dercoord/network.hpp"

namespace dercoord {

struct SocpStructure;
struct QcqpStructure;
struct HouseholdVariables;

/// FNV-1a over 64-bit values, byte by byte (the hashes are stored in solver points: the
/// mixing must not change).
class Fingerprint {
 public:
  void mix(std::int64_t v) {
    for (int k = 0; k < 8; ++k) {
      h_ ^= static_cast<std::uint64_t>(v >> (8 * k)) & 0xffU;
      h_ *= 1099511628211ULL;
    }
  }
  std::uint64_t value() const noexcept { return h_; }

 private:
  std::uint64_t h_ = 1469598103934665603ULL;
};

/// Kinds of model elements, for socp_element_key. Values are stored in solver points:
/// append only.
enum class SocpElement : std::uint8_t {
  Pev = 1, Qev, Ppv, Qpv, HpUp, HpDn,            // household variables (household_key_owner)
  P, Q, L, SlackLoading,                         // branch variables (owner: branch position)
  V, SlackVlo, SlackVhi,                         // node variables (owner: internal node)
  BalanceP, BalanceQ, VBand,                     // node rows
  VoltageDrop, Cone, LoadingFrom, LoadingTo,     // branch rows
  EvDisc, EvWedgeHi, EvWedgeLo, PvDisc, PvWedgeHi, PvWedgeLo,  // household rows
  /// The cone row in ConeForm::QuadraticOverLinear (Cone is the product form): its multiplier
  /// has another scale (a v_from times the product row's), so one form's multiplier is never
  /// carried to the other.
  ConeQuadOverLin,
  // The three-phase model (lindist3flow_model.hpp): owner 3 k + phase, or the node / branch.
  P3, Q3, W3, SlackVlo3, SlackVhi3, SlackLoading3, Loss3,               // variables
  BalanceP3, BalanceQ3, VBand3, Drop3, CurrentFrom3, CurrentTo3, LossRow3,  // rows
  VufRe, VufIm, VufD, SlackVuf, VufReRow, VufImRow, VufDRow, VufRow,   // per node
};
/// The last kind: a key of a kind above it comes from no model of this version.
inline constexpr SocpElement kLastSocpElement = SocpElement::VufRow;
/// (kind, owner) as one integer: kind in the top byte, the owner's low 56 bits below.
std::uint64_t socp_element_key(SocpElement kind, std::int64_t owner) noexcept;

/// Owner of a household's elements: its position in the case (top 28 of the 56 owner bits) and
/// 28 bits of a hash of its id. Positions make the keys of one model collision-free whatever
/// the ids (the owner used to be the id's low 56 bits, so ids 2^56 apart shared every key and
/// one household's point was carried over to the other); the id hash keeps a point from being
/// carried to another household that took the position (a household set that changed between
/// steps: its elements then start cold, which costs iterations, never the optimum). Points
/// written with id-based keys still fit element by element on their branch and node elements;
/// their household elements start cold.
inline constexpr int kHouseholdIdBits = 28;
inline constexpr std::size_t kMaxKeyedHouseholds = std::size_t{1} << 28;
/// Throws InputError beyond kMaxKeyedHouseholds households.
std::uint64_t household_key_owner(std::size_t position, Id id);

/// The layout of a DistFlow structure: sizes, every household's variable indices, both
/// sparsity patterns.
std::uint64_t layout_hash_of(const SocpStructure& s);
/// The same of any structure with these household variables.
std::uint64_t layout_hash_of(const QcqpStructure& s, const std::vector<HouseholdVariables>& households);

/// The grid: node ids in internal order, each branch's ends, kind and element id.
std::uint64_t grid_hash_of(const Network& net);
/// The grid as the three-phase model sees it: another hash than the balanced model's of the
/// same grid, so that neither model's point is ever taken for the other's.
std::uint64_t grid_hash_3ph_of(const Network& net);

struct Lin3Structure;
/// var_keys / row_keys of a built three-phase structure.
void assign_element_keys(Lin3Structure& s, const std::vector<Household>& households);

/// var_keys / row_keys of a built structure, from its index vectors (households in the order
/// the structure was built for).
void assign_element_keys(SocpStructure& s, const std::vector<Household>& households);

}  // namespace dercoord
