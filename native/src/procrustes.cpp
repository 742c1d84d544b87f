#include "bodymodel/procrustes.hpp"

#include <Eigen/Dense>
#include <Eigen/SVD>
#include <cmath>
#include <sstream>

#include "bodymodel/errors.hpp"

namespace bodymodel {
namespace {

// Rotation (det +1) and optional scale from the 3x3 cross-covariance Sigma = sum y_c x_c^T of
// centred points, and var = sum |x_c|^2 (Umeyama 1991 with the reflection guard).
void rotation_from_covariance(const Eigen::Matrix3d& Sigma, double var, bool with_scale, Eigen::Matrix3d& R,
                              double& s) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(Sigma, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Vector3d d(1.0, 1.0, 1.0);
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0.0) d(2) = -1.0;  // no reflection
  R = svd.matrixU() * d.asDiagonal() * svd.matrixV().transpose();
  s = 1.0;
  if (with_scale) s = var > 0.0 ? svd.singularValues().dot(d) / var : 1.0;
}

}  // namespace

void procrustes_align(PointsRef source, PointsRef target, bool with_scale, Eigen::Matrix3d& R,
                      Eigen::RowVector3d& t, double& s, const Eigen::VectorXd& weights) {
  if (source.rows() != target.rows() || source.rows() < 1)
    throw InvalidInput("Procrustes alignment needs the same number of corresponding points in both shapes, got " +
                       std::to_string(source.rows()) + " and " + std::to_string(target.rows()) + ".");
  if (!source.allFinite() || !target.allFinite())
    throw InvalidInput("Procrustes alignment needs finite points; a coordinate is NaN or infinite.");
  Eigen::VectorXd w = weights.size() ? weights : Eigen::VectorXd::Ones(source.rows());
  if (w.size() != source.rows())
    throw InvalidInput("Procrustes alignment needs one weight per point, got " + std::to_string(w.size()) +
                       " weights for " + std::to_string(source.rows()) + " points.");
  if (!w.allFinite() || w.minCoeff() < 0.0 || !(w.sum() > 0.0))
    throw InvalidInput("Procrustes weights must be finite and >= 0, with at least one positive.");
  w /= w.sum();
  const Eigen::RowVector3d ms = w.transpose() * source, mt = w.transpose() * target;
  const Points Xs = source.rowwise() - ms, Xt = target.rowwise() - mt;
  const Points WXs = Xs.array().colwise() * w.array();
  rotation_from_covariance(Xt.transpose() * WXs, (WXs.array() * Xs.array()).sum(), with_scale, R, s);
  t = mt - s * ms * R.transpose();
}

ProcrustesResult generalized_procrustes(PointsRef X, Eigen::Index N, const ProcrustesOptions& options) {
  if (N < 1) throw InvalidInput("Procrustes alignment needs at least one shape.");
  if (X.rows() % N != 0)
    throw InvalidInput("Procrustes alignment needs the same number of points in every shape (" +
                       std::to_string(X.rows()) + " stacked points are not a multiple of " + std::to_string(N) +
                       " shapes).");
  const Eigen::Index k = X.rows() / N;
  if (k < 3) throw InvalidInput("Procrustes alignment needs at least 3 points per shape, got " + std::to_string(k) + ".");
  if (options.max_iterations < 1)
    throw InvalidInput("Procrustes max_iterations must be >= 1, got " + std::to_string(options.max_iterations) + ".");
  if (!std::isfinite(options.tolerance) || options.tolerance < 0.0)
    throw InvalidInput("Procrustes tolerance must be a finite number >= 0.");
  auto S = [&](Eigen::Index i) { return X.middleRows(i * k, k); };

  // Per shape, once: centroid, centred sum of squares, degeneracy check.
  Points centroid(N, 3);
  Eigen::VectorXd ss(N);
  Eigen::VectorXi bad = Eigen::VectorXi::Zero(N);  // 1 non-finite, 2 degenerate
#pragma omp parallel for schedule(static)
  for (Eigen::Index i = 0; i < N; ++i) {
    const auto Si = S(i);
    if (!Si.allFinite()) {
      bad(i) = 1;
      continue;
    }
    centroid.row(i) = Si.colwise().mean();
    const Points Xc = Si.rowwise() - centroid.row(i);
    const Eigen::Matrix3d C = Xc.transpose() * Xc;
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(C, Eigen::EigenvaluesOnly);
    ss(i) = C.trace();
    if (!(ss(i) > 0.0) || es.eigenvalues()(1) <= 1e-12 * es.eigenvalues()(2)) bad(i) = 2;
  }
  for (Eigen::Index i = 0; i < N; ++i) {
    if (bad(i) == 1)
      throw InvalidInput("shape " + std::to_string(i) + " has a non-finite coordinate (NaN or infinity).");
    if (bad(i) == 2)
      throw InvalidInput("shape " + std::to_string(i) +
                         " is degenerate (all its points coincide or lie on one line); its rotation "
                         "cannot be determined.");
  }
  const double mean_size = ss.cwiseSqrt().mean();
  const bool with_scale = options.mode == ProcrustesMode::Similarity;

  ProcrustesResult res;
  res.rotations.assign(static_cast<size_t>(N), Eigen::Matrix3d::Identity());
  res.translations.resize(N, 3);
  res.scales = Eigen::VectorXd::Ones(N);
  Points ref = S(0).rowwise() - centroid.row(0);
  if (with_scale) ref *= mean_size / ref.norm();

  // Transforms onto the (centred) reference: Sigma = ref^T (X_i - m_i) = ref^T X_i.
  auto fit_all = [&](const Points& target) {
    const Eigen::RowVector3d tsum = target.colwise().sum();  // ~0; removes its round-off exactly
#pragma omp parallel for schedule(static)
    for (Eigen::Index i = 0; i < N; ++i) {
      const Eigen::Matrix3d Sigma = target.transpose() * S(i) - tsum.transpose() * centroid.row(i);
      Eigen::Matrix3d R;
      double s;
      rotation_from_covariance(Sigma, ss(i), with_scale, R, s);
      res.rotations[static_cast<size_t>(i)] = R;
      res.scales(i) = s;
      res.translations.row(i) = -s * centroid.row(i) * R.transpose();
    }
  };

  for (int it = 0; it < options.max_iterations; ++it) {
    fit_all(ref);
    // New reference: mean of s_i (X_i - m_i) R_i^T (already centred).
    Points next = Points::Zero(k, 3);
#pragma omp parallel
    {
      Points local = Points::Zero(k, 3);
#pragma omp for schedule(static)
      for (Eigen::Index i = 0; i < N; ++i) {
        const Eigen::Matrix3d M = res.scales(i) * res.rotations[static_cast<size_t>(i)].transpose();
        local.noalias() += S(i) * M;
        local.rowwise() += res.translations.row(i);
      }
#pragma omp critical
      next += local;
    }
    next /= static_cast<double>(N);
    next.rowwise() -= next.colwise().mean();  // round-off only
    if (with_scale) {
      const double cs = next.norm();
      if (!(cs > 0.0)) throw NumericalError("Procrustes alignment collapsed the mean shape to a point.");
      next *= mean_size / cs;
    }
    const double change = (next - ref).norm() / std::max(ref.norm(), 1e-300);
    ref = std::move(next);
    res.iterations = it + 1;
    if (change <= options.tolerance) {
      res.converged = true;
      break;
    }
  }
  fit_all(ref);  // the returned transforms take each shape onto the returned reference
  res.aligned.resize(N * k, 3);
#pragma omp parallel for schedule(static)
  for (Eigen::Index i = 0; i < N; ++i) {
    const Eigen::Matrix3d M = res.scales(i) * res.rotations[static_cast<size_t>(i)].transpose();
    auto A = res.aligned.middleRows(i * k, k);
    A.noalias() = S(i) * M;
    A.rowwise() += res.translations.row(i);
  }
  res.reference = std::move(ref);
  return res;
}

ProcrustesResult generalized_procrustes(const std::vector<Points>& shapes, const ProcrustesOptions& options) {
  if (shapes.empty()) throw InvalidInput("Procrustes alignment needs at least one shape.");
  const Eigen::Index k = shapes[0].rows();
  for (size_t i = 0; i < shapes.size(); ++i)
    if (shapes[i].rows() != k) {
      std::ostringstream msg;
      msg << "shape " << i << " has " << shapes[i].rows() << " points but shape 0 has " << k
          << "; Procrustes alignment needs the same corresponding points in every shape.";
      throw InvalidInput(msg.str());
    }
  Points stacked(static_cast<Eigen::Index>(shapes.size()) * k, 3);
  for (size_t i = 0; i < shapes.size(); ++i) stacked.middleRows(static_cast<Eigen::Index>(i) * k, k) = shapes[i];
  return generalized_procrustes(stacked, static_cast<Eigen::Index>(shapes.size()), options);
}

}  // namespace bodymodel
