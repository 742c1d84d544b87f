// Generalized Procrustes: known rotations, translations and scales are recovered.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <limits>
#include <random>

#include "bodymodel/errors.hpp"
#include "bodymodel/procrustes.hpp"

using namespace bodymodel;

namespace {

Eigen::Matrix3d random_rotation(std::mt19937& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  Eigen::Quaterniond q(g(rng), g(rng), g(rng), g(rng));
  return q.normalized().toRotationMatrix();
}

Points random_shape(int k, std::mt19937& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  Points P(k, 3);
  for (int i = 0; i < k; ++i) P.row(i) << 300 * g(rng), 100 * g(rng), 900 * g(rng);  // mm, body-like
  return P;
}

Points transform(const Points& X, const Eigen::Matrix3d& R, double s, const Eigen::RowVector3d& t) {
  Points Y = s * X * R.transpose();
  Y.rowwise() += t;
  return Y;
}

}  // namespace

TEST(Procrustes, PairwiseRecoversKnownSimilarity) {
  std::mt19937 rng(1);
  const Points X = random_shape(20, rng);
  const Eigen::Matrix3d R0 = random_rotation(rng);
  const Eigen::RowVector3d t0(10, -20, 30);
  const Points Y = transform(X, R0, 1.7, t0);
  Eigen::Matrix3d R;
  Eigen::RowVector3d t;
  double s;
  procrustes_align(X, Y, true, R, t, s);
  EXPECT_LT((R - R0).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_NEAR(s, 1.7, 1e-12);
  EXPECT_LT((t - t0).cwiseAbs().maxCoeff(), 1e-9);
  // Reflection guard: a mirrored target still gets a proper rotation.
  Points M = Y;
  M.col(0) *= -1.0;
  procrustes_align(X, M, true, R, t, s);
  EXPECT_NEAR(R.determinant(), 1.0, 1e-12);
}

// Weights decide which points the fit follows: with the outliers weighted 0 the transform of the
// inliers is recovered exactly; with equal weights it is not.
TEST(Procrustes, WeightedPairwiseIgnoresZeroWeightPoints) {
  std::mt19937 rng(2);
  const Points X = random_shape(30, rng);
  const Eigen::Matrix3d R0 = random_rotation(rng);
  const Eigen::RowVector3d t0(-5, 4, 12);
  Points Y = transform(X, R0, 1.0, t0);
  Eigen::VectorXd w = Eigen::VectorXd::Constant(30, 2.5);
  for (int i = 0; i < 5; ++i) {
    Y.row(i) += Eigen::RowVector3d(40.0, -30.0, 25.0);
    w[i] = 0.0;
  }
  Eigen::Matrix3d R;
  Eigen::RowVector3d t;
  double s;
  procrustes_align(X, Y, false, R, t, s, w);
  EXPECT_LT((R - R0).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((t - t0).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_EQ(s, 1.0);
  procrustes_align(X, Y, false, R, t, s);
  EXPECT_GT((t - t0).cwiseAbs().maxCoeff(), 1.0);
  EXPECT_THROW(procrustes_align(X, Y, false, R, t, s, Eigen::VectorXd::Zero(30)), InvalidInput);
  EXPECT_THROW(procrustes_align(X, Y, false, R, t, s, Eigen::VectorXd::Ones(29)), InvalidInput);
}

TEST(Procrustes, GeneralizedRecoversTransformsAndKeepsUnits) {
  std::mt19937 rng(3);
  const Points X = random_shape(40, rng);
  const double size_x = std::sqrt((X.rowwise() - X.colwise().mean()).squaredNorm());
  for (auto mode : {ProcrustesMode::Rigid, ProcrustesMode::Similarity}) {
    std::vector<Points> shapes;
    std::vector<Eigen::Matrix3d> R0;
    std::vector<double> s0;
    const double scales[] = {1.0, 0.8, 1.25, 1.1, 0.9};
    for (int i = 0; i < 5; ++i) {
      R0.push_back(random_rotation(rng));
      s0.push_back(mode == ProcrustesMode::Similarity ? scales[i] : 1.0);
      shapes.push_back(transform(X, R0.back(), s0.back(), Eigen::RowVector3d(100.0 * i, -50.0, 7.0 * i)));
    }
    ProcrustesOptions opt;
    opt.mode = mode;
    const ProcrustesResult r = generalized_procrustes(shapes, opt);
    EXPECT_TRUE(r.converged);
    ASSERT_EQ(r.aligned.rows(), 5 * 40);
    for (int i = 0; i < 5; ++i) {
      EXPECT_LT((r.shape(i) - r.reference).cwiseAbs().maxCoeff(), 1e-8) << "identical shapes coincide";
      EXPECT_LT((transform(shapes[i], r.rotations[i], r.scales(i), r.translations.row(i)) - r.shape(i))
                    .cwiseAbs().maxCoeff(), 1e-9);
      EXPECT_NEAR(r.rotations[i].determinant(), 1.0, 1e-12);
      // Relative rotations and scales are the planted ones.
      EXPECT_LT((r.rotations[i] * R0[i] - r.rotations[0] * R0[0]).cwiseAbs().maxCoeff(), 1e-10);
      EXPECT_NEAR(r.scales(i) * s0[i], r.scales(0) * s0[0], 1e-12);
    }
    EXPECT_LT(r.reference.colwise().mean().norm(), 1e-9);
    const double ref_size = r.reference.norm();
    if (mode == ProcrustesMode::Similarity) {
      // Reference size = mean centroid size of the inputs (mm stay mm).
      const double mean_size = size_x * (1.0 + 0.8 + 1.25 + 1.1 + 0.9) / 5.0;
      EXPECT_NEAR(ref_size, mean_size, 1e-9 * mean_size);
    } else {
      EXPECT_NEAR(ref_size, size_x, 1e-9 * size_x);
      for (int i = 0; i < 5; ++i) EXPECT_EQ(r.scales(i), 1.0);
    }
  }
}

TEST(Procrustes, NoisyShapesConverge) {
  std::mt19937 rng(5);
  std::normal_distribution<double> g(0.0, 1.0);
  const Points X = random_shape(60, rng);
  std::vector<Points> shapes;
  for (int i = 0; i < 20; ++i) {
    Points noise(60, 3);
    for (int a = 0; a < 60; ++a)
      for (int c = 0; c < 3; ++c) noise(a, c) = 5.0 * g(rng);
    shapes.push_back(transform(X + noise, random_rotation(rng), 1.0 + 0.1 * g(rng), Eigen::RowVector3d(g(rng), 0, 0)));
  }
  ProcrustesOptions opt;
  opt.mode = ProcrustesMode::Similarity;
  opt.tolerance = 1e-9;
  const ProcrustesResult r = generalized_procrustes(shapes, opt);
  EXPECT_TRUE(r.converged) << r.iterations;
  for (int i = 0; i < 20; ++i) EXPECT_LT((r.shape(i) - r.reference).norm() / r.reference.norm(), 0.05);
}

TEST(Procrustes, RejectsBadInput) {
  std::mt19937 rng(2);
  EXPECT_THROW(generalized_procrustes({}), InvalidInput);
  std::vector<Points> shapes = {random_shape(10, rng), random_shape(9, rng)};
  try {
    generalized_procrustes(shapes);
    FAIL();
  } catch (const InvalidInput& e) {
    EXPECT_NE(std::string(e.what()).find("shape 1 has 9 points"), std::string::npos) << e.what();
  }
  shapes[1] = random_shape(10, rng);
  shapes[1](3, 2) = std::numeric_limits<double>::infinity();
  EXPECT_THROW(generalized_procrustes(shapes), InvalidInput);
  Points line(10, 3);
  for (int i = 0; i < 10; ++i) line.row(i) << i, 2 * i, 3 * i;
  shapes[1] = line;
  try {
    generalized_procrustes(shapes);
    FAIL();
  } catch (const InvalidInput& e) {
    EXPECT_NE(std::string(e.what()).find("shape 1 is degenerate"), std::string::npos) << e.what();
  }
}
