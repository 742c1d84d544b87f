// 3D thin-plate spline (paper eq. 1-9), geometry-central style: fit once, apply many times.
//
//   f(p) = [1 p] A + sum_i w_i U(|p - c_i|)          p: 1 by 3, A: 4 by 3, w_i: 1 by 3
//   [[K + sigma lambda I, P], [P^T, 0]] [W; A] = [D; 0],   sigma = +1 (R2LogR2), -1 (R)   K_ij = U(|c_i - c_j|), P rows (1, c_i)
//
// Kernels: R2LogR2  U(r) = r^2 log(r^2), U(0) = 0 (the paper's; the 2D TPS kernel, default)
//          R        U(r) = r              (the 3D biharmonic kernel, Bookstein / VTK)
// Stability: control points are centred and isotropically scaled (and the targets likewise)
// before the system is built; apply() uses the same normalisation. The saddle system is split
// with a column-pivoted QR of P (null-space method) and the residual of the full system is checked.
// `smoothing` (lambda >= 0) is in the data's units: the fit equals the one of K + lambda I built
// from the raw coordinates (K in mm^2 log mm^2 for R2LogR2, in mm for R), whatever the internal
// normalisation. lambda = 0 interpolates the control points exactly; any affine map is reproduced.
// Sign: U = r is conditionally negative definite, so for the R kernel the regulariser is applied as
// K - lambda I (equivalently +lambda I on the kernel -r); for R2LogR2 it is K + lambda I. For both,
// lambda > 0 smooths and lambda -> infinity gives the least-squares affine fit.
#pragma once
#include <string>
#include <Eigen/Core>

#include "bodymodel/types.hpp"

namespace bodymodel {

enum class TpsKernel { R2LogR2, R };

struct TpsOptions {
  TpsKernel kernel = TpsKernel::R2LogR2;  // the paper's kernel
  double smoothing = 0.0;                 // lambda >= 0; 0 = exact interpolation
};

// "r2logr2" (the paper's) or "r" (3D biharmonic); anything else throws InvalidInput.
TpsKernel parse_tps_kernel(const std::string& name);

class ThinPlateSpline {
 public:
  // src, dst: #n by 3, n >= 5, finite, pairwise distinct, not coplanar.
  // Throws InvalidInput (bad data) or NumericalError (solve failed its residual check).
  static ThinPlateSpline fit(PointsRef src, PointsRef dst, const TpsOptions& options = {});

  // points: #m by 3 -> #m by 3 warped. OpenMP parallel. Throws InvalidInput on non-finite input.
  Points apply(PointsRef points) const;

  const TpsOptions& options() const { return options_; }
  const Points& control_points() const { return src_; }  // #n by 3, data units
  // In data units, so that f(p) = [1 p] affine() + sum_i weights().row(i) U(|p - c_i|).
  const Points& weights() const { return weights_; }             // #n by 3
  const Eigen::Matrix<double, 4, 3>& affine() const { return affine_; }  // 4 by 3
  int size() const { return static_cast<int>(src_.rows()); }

 private:
  ThinPlateSpline() = default;
  double kernel(double r2) const;  // U as a function of r^2, normalised coordinates

  TpsOptions options_;
  Points src_;                 // control points, data units
  Points src_n_;               // control points, normalised
  Eigen::RowVector3d src_mean_ = Eigen::RowVector3d::Zero();
  double src_scale_ = 1.0;     // p_n = (p - src_mean) / src_scale
  Eigen::RowVector3d dst_mean_ = Eigen::RowVector3d::Zero();
  double dst_scale_ = 1.0;     // f(p) = dst_mean + dst_scale * f_n(p_n)
  Points w_n_;                 // #n by 3, normalised
  Eigen::Matrix<double, 4, 3> a_n_ = Eigen::Matrix<double, 4, 3>::Zero();
  Points weights_;
  Eigen::Matrix<double, 4, 3> affine_ = Eigen::Matrix<double, 4, 3>::Zero();
};

}  // namespace bodymodel
