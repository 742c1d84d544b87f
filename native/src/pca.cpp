#include "bodymodel/pca.hpp"

#include <Eigen/Dense>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "bodymodel/blas_threads.hpp"
#include "bodymodel/errors.hpp"

namespace bodymodel {
namespace {

void check_finite_rows(const Eigen::Ref<const RowMatrix>& X, const char* what) {
  if (X.allFinite()) return;
  for (Eigen::Index i = 0; i < X.rows(); ++i)
    if (!X.row(i).allFinite()) {
      std::ostringstream msg;
      msg << what << " " << i << " has a non-finite value (NaN or infinity); remove or fix it.";
      throw InvalidInput(msg.str());
    }
}

constexpr Eigen::Index kBlock = 2048;  // columns per block: N x 2048 doubles stay in cache-friendly tiles

// Gram = Xc Xc^T (lower triangle) of the centred data Xc = X - 1 mean, built from column blocks
// that are centred on the fly (no N by D copy), spread over threads; also returns |Xc|_F^2.
Eigen::MatrixXd centred_gram(const Eigen::Ref<const RowMatrix>& X, const Eigen::RowVectorXd& mean, double& sumsq) {
  const Eigen::Index N = X.rows(), D = X.cols();
  Eigen::MatrixXd G = Eigen::MatrixXd::Zero(N, N);
  const Eigen::Index nblocks = (D + kBlock - 1) / kBlock;
  double total = 0.0;
#pragma omp parallel reduction(+ : total)
  {
    Eigen::MatrixXd Gl = Eigen::MatrixXd::Zero(N, N);
    Eigen::MatrixXd Xb;
    bool used = false;
#pragma omp for schedule(dynamic)
    for (Eigen::Index b = 0; b < nblocks; ++b) {
      const Eigen::Index c0 = b * kBlock, nc = std::min(kBlock, D - c0);
      Xb = X.middleCols(c0, nc).rowwise() - mean.segment(c0, nc);  // column-major for the SYRK
      total += Xb.squaredNorm();
      Gl.selfadjointView<Eigen::Lower>().rankUpdate(Xb);
      used = true;
    }
    if (used) {
#pragma omp critical
      G.triangularView<Eigen::Lower>() += Gl;
    }
  }
  sumsq = total;
  return G;
}

// C = diag(scale) U^T Xc, blockwise with on-the-fly centring.
RowMatrix centred_left_product(const Eigen::MatrixXd& U, const Eigen::VectorXd& scale,
                               const Eigen::Ref<const RowMatrix>& X, const Eigen::RowVectorXd& mean) {
  const Eigen::Index D = X.cols();
  RowMatrix C(U.cols(), D);
  const Eigen::MatrixXd Us = U * scale.asDiagonal();
  const Eigen::Index nblocks = (D + kBlock - 1) / kBlock;
#pragma omp parallel for schedule(dynamic)
  for (Eigen::Index b = 0; b < nblocks; ++b) {
    const Eigen::Index c0 = b * kBlock, nc = std::min(kBlock, D - c0);
    const Eigen::MatrixXd Xb = X.middleCols(c0, nc).rowwise() - mean.segment(c0, nc);
    C.middleCols(c0, nc).noalias() = Us.transpose() * Xb;
  }
  return C;
}

// Xc C^T (N by t), blockwise with on-the-fly centring, reduced over threads.
Eigen::MatrixXd centred_right_product(const Eigen::Ref<const RowMatrix>& X, const Eigen::RowVectorXd& mean,
                                      const RowMatrix& C) {
  const Eigen::Index N = X.rows(), D = X.cols(), t = C.rows();
  Eigen::MatrixXd P = Eigen::MatrixXd::Zero(N, t);
  const Eigen::Index nblocks = (D + kBlock - 1) / kBlock;
#pragma omp parallel
  {
    Eigen::MatrixXd Pl = Eigen::MatrixXd::Zero(N, t);
    bool used = false;
#pragma omp for schedule(dynamic)
    for (Eigen::Index b = 0; b < nblocks; ++b) {
      const Eigen::Index c0 = b * kBlock, nc = std::min(kBlock, D - c0);
      const Eigen::MatrixXd Xb = X.middleCols(c0, nc).rowwise() - mean.segment(c0, nc);
      Pl.noalias() += Xb * C.middleCols(c0, nc).transpose();
      used = true;
    }
    if (used) {
#pragma omp critical
      P += Pl;
    }
  }
  return P;
}

// The Gram route squares the condition number: components of small variance come out slightly
// non-orthogonal (~eps * var_max / var_k). One Rayleigh-Ritz step fixes that: orthonormalise the
// rows (Cholesky QR), then rotate within their span by the SVD of Xc C^T, which also gives
// variances as exact Rayleigh quotients. Costs ~ (N + t) t D flops; skipped when the rows are
// already orthonormal to 1e-12 (the usual case for moderately decaying spectra).
void rayleigh_ritz(const Eigen::Ref<const RowMatrix>& X, const Eigen::RowVectorXd& mean, RowMatrix& C,
                   Eigen::VectorXd& var) {
  const Eigen::Index t = C.rows(), N = X.rows();
  if (t == 0) return;
  const Eigen::MatrixXd M = C * C.transpose();
  const double defect = (M - Eigen::MatrixXd::Identity(t, t)).cwiseAbs().maxCoeff();
  if (defect <= 1e-12) return;  // already orthonormal to round-off: the variances are as accurate
  Eigen::LLT<Eigen::MatrixXd> llt(M);
  if (llt.info() != Eigen::Success) return;  // keep the unrefined (still usable) result
  const Eigen::MatrixXd Linv = llt.matrixL().solve(Eigen::MatrixXd::Identity(t, t));
  RowMatrix Q = Linv * C;
  const Eigen::MatrixXd P = centred_right_product(X, mean, Q);
  Eigen::BDCSVD<Eigen::MatrixXd> svd(P, Eigen::ComputeThinV);
  if (svd.info() != Eigen::Success) return;
  C.noalias() = svd.matrixV().transpose() * Q;
  var = svd.singularValues().array().square() / static_cast<double>(N);
}

}  // namespace

PcaModel pca_fit(const Eigen::Ref<const RowMatrix>& X, int n_components, PcaMethod method) {
  const Eigen::Index N = X.rows(), D = X.cols();
  if (N < 2) throw InvalidInput("PCA needs at least 2 samples, got " + std::to_string(N) + ".");
  if (D < 1) throw InvalidInput("PCA needs samples with at least one value each.");
  if (n_components < 1)
    throw InvalidInput("PCA needs n_components >= 1, got " + std::to_string(n_components) + ".");
  check_finite_rows(X, "sample");
  set_blas_threads(0);  // its products are large: every core (a fit before it may have set one)

  PcaModel model;
  model.mean = X.colwise().mean();
  const Eigen::Index tmax = std::min<Eigen::Index>(n_components, N - 1);

  Eigen::VectorXd var;     // decreasing
  RowMatrix comps;         // tmax by D
  if (method == PcaMethod::Gram) {
    double sumsq = 0.0;
    const Eigen::MatrixXd G = centred_gram(X, model.mean, sumsq);
    model.total_variance = sumsq / static_cast<double>(N);
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(G);  // reads the lower triangle
    if (es.info() != Eigen::Success) throw NumericalError("the PCA eigen-decomposition of the Gram matrix failed.");
    const Eigen::VectorXd mu = es.eigenvalues().reverse();
    const Eigen::MatrixXd U = es.eigenvectors().rowwise().reverse().leftCols(tmax);
    var = mu.head(tmax).cwiseMax(0.0);
    Eigen::VectorXd inv(tmax);
    for (Eigen::Index k = 0; k < tmax; ++k) inv(k) = var(k) > 0.0 ? 1.0 / std::sqrt(var(k)) : 0.0;
    comps = centred_left_product(U, inv, X, model.mean);
    var /= static_cast<double>(N);
  } else {
    const Eigen::MatrixXd Xc = X.rowwise() - model.mean;
    model.total_variance = Xc.squaredNorm() / static_cast<double>(N);
    Eigen::BDCSVD<Eigen::MatrixXd> svd(Xc, Eigen::ComputeThinV);
    if (svd.info() != Eigen::Success) throw NumericalError("the PCA singular value decomposition failed.");
    const Eigen::Index r = std::min<Eigen::Index>(tmax, svd.singularValues().size());
    var = svd.singularValues().head(r).array().square() / static_cast<double>(N);
    comps = svd.matrixV().leftCols(r).transpose();
  }

  // Numerical rank: drop components with ~0 variance.
  const double vmax = var.size() ? var(0) : 0.0;
  // Relative to the largest variance (numerical rank), and absolute: the variance that rounding
  // of the data alone (|x| eps per value, D values) can produce.
  const double eps = std::numeric_limits<double>::epsilon();
  const double xmax = X.cwiseAbs().maxCoeff();
  const double tol = std::max(static_cast<double>(std::max(N, D)) * eps * vmax,
                              static_cast<double>(D) * (10.0 * eps * xmax) * (10.0 * eps * xmax));
  Eigen::Index t = 0;
  while (t < var.size() && var(t) > tol && var(t) > 0.0) ++t;
  model.variances = var.head(t);
  model.components = comps.topRows(t);
  if (method == PcaMethod::Gram) rayleigh_ritz(X, model.mean, model.components, model.variances);
  for (Eigen::Index k = 0; k < t; ++k) {
    Eigen::Index imax;
    model.components.row(k).cwiseAbs().maxCoeff(&imax);
    if (model.components(k, imax) < 0.0) model.components.row(k) *= -1.0;
  }
  return model;
}

RowMatrix pca_project(const Eigen::Ref<const Eigen::RowVectorXd>& mean, const Eigen::Ref<const RowMatrix>& components,
                      const Eigen::Ref<const RowMatrix>& X) {
  const Eigen::Index D = mean.size();
  if (components.cols() != D || X.cols() != D) {
    std::ostringstream msg;
    msg << "PCA projection needs mean, components and samples of the same dimension, got mean " << D
        << ", components " << components.cols() << ", samples " << X.cols() << ".";
    throw InvalidInput(msg.str());
  }
  check_finite_rows(X, "sample");
  return (X.rowwise() - mean) * components.transpose();
}

RowMatrix pca_reconstruct(const Eigen::Ref<const Eigen::RowVectorXd>& mean,
                          const Eigen::Ref<const RowMatrix>& components, const Eigen::Ref<const RowMatrix>& B) {
  if (components.cols() != mean.size() || B.cols() != components.rows()) {
    std::ostringstream msg;
    msg << "PCA reconstruction needs coefficients with one value per component: mean has " << mean.size()
        << " values, components are " << components.rows() << " by " << components.cols()
        << ", coefficients have " << B.cols() << " columns.";
    throw InvalidInput(msg.str());
  }
  check_finite_rows(B, "coefficient row");
  RowMatrix out = B * components;
  out.rowwise() += mean;
  return out;
}

}  // namespace bodymodel
