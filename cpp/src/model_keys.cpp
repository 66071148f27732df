#include "dercoord/model_keys.hpp"

#include <string>

#include "dercoord/distflow_model.hpp"
#include "dercoord/lindist3flow_model.hpp"
#include "dercoord/errors.hpp"

namespace dercoord {

std::uint64_t socp_element_key(SocpElement kind, std::int64_t owner) noexcept {
  constexpr std::uint64_t kOwnerMask = (std::uint64_t{1} << 56) - 1;
  return (static_cast<std::uint64_t>(kind) << 56) | (static_cast<std::uint64_t>(owner) & kOwnerMask);
}

std::uint64_t household_key_owner(std::size_t position, Id id) {
  if (position >= kMaxKeyedHouseholds) {
    throw InputError("households", "more than " + std::to_string(kMaxKeyedHouseholds) +
                     " households cannot be keyed for warm starts");
  }
  Fingerprint f;
  f.mix(id);
  constexpr std::uint64_t kIdMask = (std::uint64_t{1} << kHouseholdIdBits) - 1;
  return (static_cast<std::uint64_t>(position) << kHouseholdIdBits) | (f.value() & kIdMask);
}

std::uint64_t layout_hash_of(const SocpStructure& s) { return layout_hash_of(s, s.households); }

std::uint64_t layout_hash_of(const QcqpStructure& s, const std::vector<HouseholdVariables>& households) {
  Fingerprint f;
  auto mix = [&f](std::int64_t v) { f.mix(v); };
  mix(s.n_vars);
  mix(s.n_cons);
  for (const HouseholdVariables& hv : households) {
    for (Index k : {hv.p_ev, hv.q_ev, hv.p_pv, hv.q_pv, hv.p_hp_up, hv.p_hp_dn}) mix(k);
  }
  for (const auto* pattern : {&s.jac_row, &s.jac_col, &s.hess_row, &s.hess_col}) {
    for (Index k : *pattern) mix(k);
  }
  return f.value();
}

std::uint64_t grid_hash_of(const Network& net) {
  Fingerprint f;
  f.mix(net.n_nodes());
  for (Index i = 0; i < net.n_nodes(); ++i) f.mix(net.data().nodes[net.order()[i]].id);
  for (const BranchPu& br : net.branches()) {
    f.mix(br.from);
    f.mix(br.to);
    f.mix(static_cast<std::int64_t>(br.kind));
    f.mix(br.kind == BranchKind::Line ? net.data().lines[br.source].id
                                      : net.data().transformers[br.source].id);
  }
  return f.value();
}

std::uint64_t grid_hash_3ph_of(const Network& net) {
  Fingerprint f;
  f.mix(static_cast<std::int64_t>(grid_hash_of(net)));
  f.mix(3);  // phases
  return f.value();
}

namespace {

/// One kind of element: where its index lives in the structure and whether it is a variable
/// (else a row). The tables below list every kind once.
template <class Member>
struct KeyedIndex {
  Member member;
  SocpElement kind;
  bool variable;
};

using HouseholdIndex = KeyedIndex<Index HouseholdVariables::*>;
constexpr HouseholdIndex kHouseholdIndices[] = {
    {&HouseholdVariables::p_ev, SocpElement::Pev, true},
    {&HouseholdVariables::q_ev, SocpElement::Qev, true},
    {&HouseholdVariables::p_pv, SocpElement::Ppv, true},
    {&HouseholdVariables::q_pv, SocpElement::Qpv, true},
    {&HouseholdVariables::p_hp_up, SocpElement::HpUp, true},
    {&HouseholdVariables::p_hp_dn, SocpElement::HpDn, true},
    {&HouseholdVariables::row_ev_disc, SocpElement::EvDisc, false},
    {&HouseholdVariables::row_ev_wedge_hi, SocpElement::EvWedgeHi, false},
    {&HouseholdVariables::row_ev_wedge_lo, SocpElement::EvWedgeLo, false},
    {&HouseholdVariables::row_pv_disc, SocpElement::PvDisc, false},
    {&HouseholdVariables::row_pv_wedge_hi, SocpElement::PvWedgeHi, false},
    {&HouseholdVariables::row_pv_wedge_lo, SocpElement::PvWedgeLo, false},
};

/// Per-branch and per-node index vectors of the structure (owner: the vector's position).
using ElementIndex = KeyedIndex<std::vector<Index> SocpStructure::*>;
constexpr ElementIndex kBranchIndices[] = {
    {&SocpStructure::var_P, SocpElement::P, true},
    {&SocpStructure::var_Q, SocpElement::Q, true},
    {&SocpStructure::var_l, SocpElement::L, true},
    {&SocpStructure::var_s_l, SocpElement::SlackLoading, true},
    {&SocpStructure::row_voltage_drop, SocpElement::VoltageDrop, false},
    {&SocpStructure::row_cone, SocpElement::Cone, false},
};
constexpr ElementIndex kNodeIndices[] = {
    {&SocpStructure::var_v, SocpElement::V, true},
    {&SocpStructure::var_s_lo, SocpElement::SlackVlo, true},
    {&SocpStructure::var_s_hi, SocpElement::SlackVhi, true},
    {&SocpStructure::row_balance_p, SocpElement::BalanceP, false},
    {&SocpStructure::row_balance_q, SocpElement::BalanceQ, false},
    {&SocpStructure::row_v_band, SocpElement::VBand, false},
};

/// Writes keys into var_keys / row_keys; an index of -1 (element absent) gets none.
class KeyWriter {
 public:
  explicit KeyWriter(QcqpStructure& s) : s_(s) {
    s_.var_keys.assign(s_.n_vars, 0);
    s_.row_keys.assign(s_.n_cons, 0);
  }
  void key(Index k, bool variable, SocpElement kind, std::int64_t owner) {
    if (k >= 0) (variable ? s_.var_keys : s_.row_keys)[k] = socp_element_key(kind, owner);
  }
  void keys_of(const std::vector<Index>& indices, bool variable, SocpElement kind) {
    for (std::size_t k = 0; k < indices.size(); ++k) {
      key(indices[k], variable, kind, static_cast<std::int64_t>(k));
    }
  }
  void households(const std::vector<HouseholdVariables>& vars,
                  const std::vector<Household>& households) {
    for (std::size_t h = 0; h < households.size(); ++h) {
      for (const HouseholdIndex& e : kHouseholdIndices) {
        key(vars[h].*e.member, e.variable, e.kind,
            static_cast<std::int64_t>(household_key_owner(h, households[h].id)));
      }
    }
  }

 private:
  QcqpStructure& s_;
};

using Lin3Index = KeyedIndex<std::vector<Index> Lin3Structure::*>;
constexpr Lin3Index kLin3Indices[] = {
    {&Lin3Structure::var_P, SocpElement::P3, true},
    {&Lin3Structure::var_Q, SocpElement::Q3, true},
    {&Lin3Structure::var_w, SocpElement::W3, true},
    {&Lin3Structure::var_s_lo, SocpElement::SlackVlo3, true},
    {&Lin3Structure::var_s_hi, SocpElement::SlackVhi3, true},
    {&Lin3Structure::var_s_l, SocpElement::SlackLoading3, true},
    {&Lin3Structure::var_loss, SocpElement::Loss3, true},
    {&Lin3Structure::row_balance_p, SocpElement::BalanceP3, false},
    {&Lin3Structure::row_balance_q, SocpElement::BalanceQ3, false},
    {&Lin3Structure::row_band, SocpElement::VBand3, false},
    {&Lin3Structure::row_drop, SocpElement::Drop3, false},
    {&Lin3Structure::row_current_from, SocpElement::CurrentFrom3, false},
    {&Lin3Structure::row_current_to, SocpElement::CurrentTo3, false},
    {&Lin3Structure::row_loss, SocpElement::LossRow3, false},
    {&Lin3Structure::var_vuf_re, SocpElement::VufRe, true},
    {&Lin3Structure::var_vuf_im, SocpElement::VufIm, true},
    {&Lin3Structure::var_vuf_d, SocpElement::VufD, true},
    {&Lin3Structure::var_s_vuf, SocpElement::SlackVuf, true},
    {&Lin3Structure::row_vuf_re, SocpElement::VufReRow, false},
    {&Lin3Structure::row_vuf_im, SocpElement::VufImRow, false},
    {&Lin3Structure::row_vuf_d, SocpElement::VufDRow, false},
    {&Lin3Structure::row_vuf, SocpElement::VufRow, false},
};

}  // namespace

void assign_element_keys(Lin3Structure& s, const std::vector<Household>& households) {
  KeyWriter w(s);
  w.households(s.households, households);
  for (const Lin3Index& e : kLin3Indices) w.keys_of(s.*e.member, e.variable, e.kind);
}

void assign_element_keys(SocpStructure& s, const std::vector<Household>& households) {
  KeyWriter w(s);
  w.households(s.households, households);
  for (const ElementIndex& e : kBranchIndices) {
    const bool qol_cone = e.kind == SocpElement::Cone && s.cone_form == ConeForm::QuadraticOverLinear;
    w.keys_of(s.*e.member, e.variable, qol_cone ? SocpElement::ConeQuadOverLin : e.kind);
  }
  for (Index b = 0; b < static_cast<Index>(s.loading_from.size()); ++b) {
    w.key(s.loading_from[b].row, false, SocpElement::LoadingFrom, b);
    w.key(s.loading_to[b].row, false, SocpElement::LoadingTo, b);
  }
  for (const ElementIndex& e : kNodeIndices) w.keys_of(s.*e.member, e.variable, e.kind);
}

}  // namespace dercoord
