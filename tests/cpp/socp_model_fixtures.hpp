#pragma once
// The mixed-device case and the dense derivatives the model's derivative tests share.
#include <vector>

#include "coordination_fixtures.hpp"
#include "dercoord/socp_model.hpp"

namespace dercoord::testing {

/// Eight households on the branched grid with every combination of EV, PV and heat pump.
inline Case mixed_case() {
  std::vector<Household> hh;
  for (Id k = 0; k < 8; ++k) {
    Household h = household(1000 + k, k % 6, 1.0 + 0.3 * k, 0.2);
    if (k % 2 == 0) h.ev = ev(3.68, 0.1 * k);
    if (k % 3 != 2) h.pv = pv(2.0 + 0.2 * k);
    if (k != 5) h.hp = hp(1.5, 3.0, 1.0 - 0.5 * k);
    hh.push_back(h);
  }
  return make_case(small_lv_grid(), hh);
}

/// Dense Jacobian (row-major, n_cons x n_vars) from the sparse triplets.
inline std::vector<double> dense_jacobian(const SocpStructure& s, const std::vector<double>& x) {
  std::vector<double> vals(s.nnz_jacobian());
  socp_jacobian_values(s, x.data(), vals.data());
  std::vector<double> dense(static_cast<std::size_t>(s.n_cons) * s.n_vars, 0.0);
  for (Index k = 0; k < s.nnz_jacobian(); ++k) dense[s.jac_row[k] * s.n_vars + s.jac_col[k]] = vals[k];
  return dense;
}

}  // namespace dercoord::testing
