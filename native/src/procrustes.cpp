#include "bodymodel/procrustes.hpp"

#include <Eigen/Dense>
#include <Eigen/SVD>
#include <cmath>
#include <sstream>

#include "bodymodel/errors.hpp"

namespace bodymodel {
namespace {

double centroid_size(PointsRef P) {
  const Eigen::RowVector3d c = P.colwise().mean();
  return std::sqrt((P.rowwise() - c).squaredNorm());
}

}  // namespace

void procrustes_align(PointsRef source, PointsRef target, bool with_scale, Eigen::Matrix3d& R,
                      Eigen::RowVector3d& t, double& s) {
  const Eigen::RowVector3d ms = source.colwise().mean(), mt = target.colwise().mean();
  const Points Xs = source.rowwise() - ms, Xt = target.rowwise() - mt;
  const Eigen::Matrix3d Sigma = Xt.transpose() * Xs;  // sum y x^T
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(Sigma, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Vector3d d(1.0, 1.0, 1.0);
  if ((svd.matrixU().determinant() * svd.matrixV().determinant()) < 0.0) d(2) = -1.0;  // no reflection
  R = svd.matrixU() * d.asDiagonal() * svd.matrixV().transpose();
  s = 1.0;
  if (with_scale) {
    const double var = Xs.squaredNorm();
    s = var > 0.0 ? svd.singularValues().dot(d) / var : 1.0;
  }
  t = mt - s * ms * R.transpose();
}

ProcrustesResult generalized_procrustes(const std::vector<Points>& shapes, const ProcrustesOptions& options) {
  const size_t N = shapes.size();
  if (N < 1) throw InvalidInput("Procrustes alignment needs at least one shape.");
  const Eigen::Index k = shapes[0].rows();
  if (k < 3) throw InvalidInput("Procrustes alignment needs at least 3 points per shape, got " + std::to_string(k) + ".");
  if (options.max_iterations < 1)
    throw InvalidInput("Procrustes max_iterations must be >= 1, got " + std::to_string(options.max_iterations) + ".");
  if (!std::isfinite(options.tolerance) || options.tolerance < 0.0)
    throw InvalidInput("Procrustes tolerance must be a finite number >= 0.");
  double mean_size = 0.0;
  for (size_t i = 0; i < N; ++i) {
    if (shapes[i].rows() != k) {
      std::ostringstream msg;
      msg << "shape " << i << " has " << shapes[i].rows() << " points but shape 0 has " << k
          << "; Procrustes alignment needs the same corresponding points in every shape.";
      throw InvalidInput(msg.str());
    }
    if (!shapes[i].allFinite())
      throw InvalidInput("shape " + std::to_string(i) + " has a non-finite coordinate (NaN or infinity).");
    const double cs = centroid_size(shapes[i]);
    // Collinear (or a single point): the rotation about the line is undetermined.
    const Points Xc = shapes[i].rowwise() - shapes[i].colwise().mean();
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(Xc.transpose() * Xc, Eigen::EigenvaluesOnly);
    if (!(cs > 0.0) || es.eigenvalues()(1) <= 1e-12 * es.eigenvalues()(2)) {
      throw InvalidInput("shape " + std::to_string(i) +
                         " is degenerate (all its points coincide or lie on one line); its rotation "
                         "cannot be determined.");
    }
    mean_size += cs;
  }
  mean_size /= static_cast<double>(N);
  const bool with_scale = options.mode == ProcrustesMode::Similarity;

  ProcrustesResult res;
  Points ref = shapes[0].rowwise() - shapes[0].colwise().mean();
  if (with_scale) ref *= mean_size / centroid_size(ref);
  res.aligned.resize(N);
  res.rotations.resize(N);
  res.translations.resize(static_cast<Eigen::Index>(N), 3);
  res.scales.resize(static_cast<Eigen::Index>(N));

  auto align_all = [&](const Points& target) {
#pragma omp parallel for schedule(dynamic)
    for (long i = 0; i < static_cast<long>(N); ++i) {
      Eigen::Matrix3d R;
      Eigen::RowVector3d t;
      double s;
      procrustes_align(shapes[i], target, with_scale, R, t, s);
      res.rotations[i] = R;
      res.translations.row(i) = t;
      res.scales(i) = s;
      Points a = (s * shapes[i]) * R.transpose();
      a.rowwise() += t;
      res.aligned[i] = std::move(a);
    }
  };

  for (int it = 0; it < options.max_iterations; ++it) {
    align_all(ref);
    Points next = Points::Zero(k, 3);
    for (size_t i = 0; i < N; ++i) next += res.aligned[i];
    next /= static_cast<double>(N);
    next.rowwise() -= next.colwise().mean();
    if (with_scale) {
      const double cs = centroid_size(next);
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
  align_all(ref);  // the returned transforms take each shape onto the returned reference
  res.reference = ref;
  return res;
}

}  // namespace bodymodel
