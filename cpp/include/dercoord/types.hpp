#pragma once
/// Basic aliases shared by the whole engine.
///
/// Units: public structs use engineering units with the unit in the name (p_kw, q_kvar, vm_pu,
/// i_a, r_ohm). Per-unit values (system base 1 MVA, node base = its nominal voltage) exist only
/// inside the power-flow and optimisation code and carry a `_pu` suffix.
#include <complex>
#include <cstdint>
#include <Eigen/Core>

namespace dercoord {

using Index = std::int32_t;     ///< internal dense index of a node, branch or household
using Id = std::int64_t;        ///< user-facing element id (e.g. pandapower bus index)
using Real = double;
using Complex = std::complex<double>;

using VectorXd = Eigen::VectorXd;
using VectorXi = Eigen::Matrix<Index, Eigen::Dynamic, 1>;
using VectorXc = Eigen::VectorXcd;
/// Time-series matrices are steps x elements, row-major to match numpy's C order (zero-copy).
using Matrix3d = Eigen::Matrix3d;
using Matrix3c = Eigen::Matrix3cd;
using Vector3c = Eigen::Vector3cd;
using RowMatrixXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

/// System power base of the per-unit system (MVA). Internal only.
inline constexpr double kBaseMva = 1.0;

}  // namespace dercoord
