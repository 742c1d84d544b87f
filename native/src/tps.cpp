// 3D thin-plate spline: see tps.hpp for the equations and the conventions.
#include "bodymodel/tps.hpp"

#include <Eigen/Dense>
#include <cmath>
#include <sstream>
#include <string>

#include "bodymodel/errors.hpp"

namespace bodymodel {
namespace {

void check_finite(PointsRef P, const char* what) {
  for (Eigen::Index i = 0; i < P.rows(); ++i) {
    if (!P.row(i).allFinite()) {
      std::ostringstream msg;
      msg << what << " " << i << " has a non-finite coordinate (NaN or infinity); "
          << "remove or fix it before fitting or applying the thin-plate spline.";
      throw InvalidInput(msg.str());
    }
  }
}

// Centre + isotropic scale: returns (mean, scale) with scale = RMS distance to the mean.
void normaliser(PointsRef P, Eigen::RowVector3d& mean, double& scale) {
  mean = P.colwise().mean();
  const double ms = (P.rowwise() - mean).squaredNorm() / static_cast<double>(P.rows());
  scale = ms > 0.0 ? std::sqrt(ms) : 1.0;
  if (!std::isfinite(scale) || scale <= 0.0) scale = 1.0;
}

// U(r^2) of each kernel, inlined into the apply loop (the member kernel() is an exported,
// interposable symbol: called through the PLT per point and control point, it cost a third of apply).
struct R2LogR2Kernel {  // r^2 log(r^2), U(0) = 0
  double operator()(double r2) const { return r2 > 0.0 ? r2 * std::log(r2) : 0.0; }
};
struct RKernel {
  double operator()(double r2) const { return std::sqrt(r2); }
};

}  // namespace

double ThinPlateSpline::kernel(double r2) const {
  return options_.kernel == TpsKernel::R ? RKernel()(r2) : R2LogR2Kernel()(r2);
}

TpsKernel parse_tps_kernel(const std::string& name) {
  if (name == "r2logr2") return TpsKernel::R2LogR2;
  if (name == "r") return TpsKernel::R;
  throw InvalidInput("unknown TPS kernel '" + name + "'; use 'r2logr2' (the paper's) or 'r' (3D biharmonic).");
}

ThinPlateSpline ThinPlateSpline::fit(PointsRef src, PointsRef dst, const TpsOptions& options) {
  const Eigen::Index n = src.rows();
  if (dst.rows() != n) {
    std::ostringstream msg;
    msg << "the thin-plate spline needs as many target points as control points, got " << n
        << " control points and " << dst.rows() << " target points.";
    throw InvalidInput(msg.str());
  }
  if (n < 5) {
    std::ostringstream msg;
    msg << "a 3D thin-plate spline needs at least 5 control points (4 for the affine part plus one), got "
        << n << ".";
    throw InvalidInput(msg.str());
  }
  if (!std::isfinite(options.smoothing) || options.smoothing < 0.0) {
    std::ostringstream msg;
    msg << "the thin-plate spline smoothing (lambda) must be a finite number >= 0, got "
        << options.smoothing << ".";
    throw InvalidInput(msg.str());
  }
  check_finite(src, "control point");
  check_finite(dst, "target point");

  ThinPlateSpline tps;
  tps.options_ = options;
  tps.src_ = src;
  normaliser(src, tps.src_mean_, tps.src_scale_);
  normaliser(dst, tps.dst_mean_, tps.dst_scale_);
  tps.src_n_ = (src.rowwise() - tps.src_mean_) / tps.src_scale_;
  const Points dst_n = (dst.rowwise() - tps.dst_mean_) / tps.dst_scale_;
  const Points& C = tps.src_n_;

  // Duplicates (normalised units: RMS radius 1).
  const double dup_tol2 = 1e-20;
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = i + 1; j < n; ++j)
      if ((C.row(i) - C.row(j)).squaredNorm() <= dup_tol2) {
        std::ostringstream msg;
        msg << "control points " << i << " and " << j
            << " are identical; a thin-plate spline needs distinct control points (remove one).";
        throw InvalidInput(msg.str());
      }

  // Coplanar / collinear: eigenvalues of the covariance of the centred, normalised points.
  {
    const Eigen::Matrix3d cov = (C.transpose() * C) / static_cast<double>(n);
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov, Eigen::EigenvaluesOnly);
    const Eigen::Vector3d ev = es.eigenvalues().cwiseMax(0.0);  // ascending
    const double tol = 1e-12 * ev(2);  // relative: thickness below 1e-6 of the extent (std ratio)
    if (ev(1) <= tol) {
      throw InvalidInput("the " + std::to_string(n) +
                         " control points are collinear (they all lie on one line); a 3D thin-plate "
                         "spline needs control points that span 3D space.");
    }
    if (ev(0) <= tol) {
      throw InvalidInput("the " + std::to_string(n) +
                         " control points are coplanar (they all lie in one plane); a 3D thin-plate "
                         "spline needs at least one control point off that plane.");
    }
  }

  // Kernel matrix in normalised units; lambda converted so that the fit equals the raw one.
  const double s = tps.src_scale_;
  // U = r is conditionally NEGATIVE definite (the 3D biharmonic Green's function is -r), so its
  // regulariser enters as K - lambda I; r^2 log r^2 is conditionally positive definite: K + lambda I.
  // Either way lambda -> infinity tends to the least-squares affine fit.
  const double lambda_n = options.kernel == TpsKernel::R ? -options.smoothing / s
                                                         : options.smoothing / (s * s);
  Eigen::MatrixXd K(n, n);
  for (Eigen::Index i = 0; i < n; ++i) {
    K(i, i) = lambda_n;
    for (Eigen::Index j = i + 1; j < n; ++j) {
      const double u = tps.kernel((C.row(i) - C.row(j)).squaredNorm());
      K(i, j) = u;
      K(j, i) = u;
    }
  }
  Eigen::MatrixXd P(n, 4);
  P.col(0).setOnes();
  P.rightCols(3) = C;

  // Null-space method: P = Q [R; 0], W = Q2 g, (Q2^T K Q2) g = Q2^T D, P A = D - K W.
  Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qrP(P);
  if (qrP.rank() < 4)
    throw InvalidInput("the control points do not span 3D space (they are coplanar or collinear).");
  const Eigen::MatrixXd Q = qrP.householderQ();
  const Eigen::MatrixXd Q2 = Q.rightCols(n - 4);
  const Eigen::MatrixXd Dn = dst_n;
  const Eigen::MatrixXd M = Q2.transpose() * K * Q2;
  Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qrM(M);
  if (qrM.rank() < M.rows())
    throw NumericalError("the thin-plate spline system is singular (the kernel matrix restricted to "
                         "the non-affine part has rank " + std::to_string(qrM.rank()) + " of " +
                         std::to_string(M.rows()) + "); try smoothing > 0 or other control points.");
  const Eigen::MatrixXd g = qrM.solve(Q2.transpose() * Dn);
  const Eigen::MatrixXd W = Q2 * g;
  const Eigen::MatrixXd A = qrP.solve(Dn - K * W);

  // Residual of the full saddle system.
  {
    const Eigen::MatrixXd r1 = K * W + P * A - Dn;
    const Eigen::MatrixXd r2 = P.transpose() * W;
    const double res = std::sqrt(r1.squaredNorm() + r2.squaredNorm());
    const double scale = (K.norm() + P.norm()) * (W.norm() + A.norm()) + Dn.norm();
    if (!std::isfinite(res) || res > 1e-9 * scale) {
      std::ostringstream msg;
      msg << "the thin-plate spline solve is inaccurate (relative residual " << res / scale
          << "); the control points are nearly degenerate: spread them out or use smoothing > 0.";
      throw NumericalError(msg.str());
    }
  }
  tps.w_n_ = W;
  tps.a_n_ = A;

  // Coefficients in data units (see tps.hpp): f(p) = [1 p] affine + sum_i weights_i U(|p - c_i|).
  const double sd = tps.dst_scale_;
  Eigen::RowVector3d constant = Eigen::RowVector3d::Zero();
  if (options.kernel == TpsKernel::R) {
    tps.weights_ = W * (sd / s);
  } else {
    tps.weights_ = W * (sd / (s * s));
    const Eigen::VectorXd c2 = C.rowwise().squaredNorm();
    constant = -sd * std::log(s * s) * (c2.transpose() * W);
  }
  const Eigen::Matrix3d AL = A.bottomRows(3);
  tps.affine_.row(0) = tps.dst_mean_ + sd * (A.row(0) - (tps.src_mean_ / s) * AL) + constant;
  tps.affine_.bottomRows(3) = (sd / s) * AL;
  return tps;
}

namespace {
template <class Kernel>
void apply_kernel(PointsRef points, const Points& C, const Points& W, const Eigen::RowVector3d& a0,
                  const Eigen::Matrix3d& AL, const Eigen::RowVector3d& src_mean, double src_scale,
                  const Eigen::RowVector3d& dst_mean, double dst_scale, Points& out) {
  const Kernel U;
  const Eigen::Index m = points.rows(), n = C.rows();
#pragma omp parallel for schedule(static)
  for (Eigen::Index i = 0; i < m; ++i) {
    const Eigen::RowVector3d p = (points.row(i) - src_mean) / src_scale;
    Eigen::RowVector3d acc = a0 + p * AL;
    for (Eigen::Index j = 0; j < n; ++j) acc += W.row(j) * U((p - C.row(j)).squaredNorm());
    out.row(i) = dst_mean + dst_scale * acc;
  }
}
}  // namespace

Points ThinPlateSpline::apply(PointsRef points) const {
  check_finite(points, "point");
  Points out(points.rows(), 3);
  const Eigen::RowVector3d a0 = a_n_.row(0);
  const Eigen::Matrix3d AL = a_n_.bottomRows(3);
  if (options_.kernel == TpsKernel::R)
    apply_kernel<RKernel>(points, src_n_, w_n_, a0, AL, src_mean_, src_scale_, dst_mean_, dst_scale_, out);
  else
    apply_kernel<R2LogR2Kernel>(points, src_n_, w_n_, a0, AL, src_mean_, src_scale_, dst_mean_,
                                dst_scale_, out);
  return out;
}

}  // namespace bodymodel
