// PCA: a planted low-rank basis with known variances is recovered; Gram and SVD agree.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <limits>
#include <random>

#include "bodymodel/errors.hpp"
#include "bodymodel/pca.hpp"

using namespace bodymodel;

namespace {

Eigen::MatrixXd gaussian(int r, int c, std::mt19937& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  Eigen::MatrixXd M(r, c);
  for (int i = 0; i < r; ++i)
    for (int j = 0; j < c; ++j) M(i, j) = g(rng);
  return M;
}

// X = mean + C B with B (r,D) orthonormal rows and centred, mutually orthogonal coefficient columns
// whose 1/N variances are exactly sigma^2.
struct Planted {
  RowMatrix X, B;
  Eigen::RowVectorXd mean;
  Eigen::VectorXd var;
};

Planted planted(int N, int D, const Eigen::VectorXd& sigma, std::mt19937& rng) {
  const int r = static_cast<int>(sigma.size());
  Planted p;
  p.B = Eigen::HouseholderQR<Eigen::MatrixXd>(gaussian(D, r, rng)).householderQ() * Eigen::MatrixXd::Identity(D, r);
  p.B.transposeInPlace();
  Eigen::MatrixXd G(N, r + 1);
  G.col(0).setOnes();
  G.rightCols(r) = gaussian(N, r, rng);
  const Eigen::MatrixXd Q = Eigen::HouseholderQR<Eigen::MatrixXd>(G).householderQ() * Eigen::MatrixXd::Identity(N, r + 1);
  const Eigen::MatrixXd C = Q.rightCols(r) * (std::sqrt(double(N)) * sigma).asDiagonal();  // orthogonal to 1
  p.mean = 100.0 * gaussian(1, D, rng);
  p.X = C * p.B;
  p.X.rowwise() += p.mean;
  p.var = sigma.array().square();
  return p;
}

}  // namespace

TEST(Pca, RecoversPlantedBasisAndVariances) {
  std::mt19937 rng(4);
  Eigen::VectorXd sigma(4);
  sigma << 10.0, 5.0, 2.0, 0.5;
  const Planted p = planted(40, 900, sigma, rng);
  for (auto method : {PcaMethod::Gram, PcaMethod::Svd}) {
    const PcaModel m = pca_fit(p.X, 10, method);
    ASSERT_EQ(m.components.rows(), 4) << "zero-variance directions are dropped";
    EXPECT_LT((m.mean - p.mean).cwiseAbs().maxCoeff(), 1e-10);
    EXPECT_LT((m.variances - p.var).cwiseAbs().maxCoeff(), 1e-10 * p.var(0));
    EXPECT_NEAR(m.total_variance, p.var.sum(), 1e-10 * p.var.sum());
    // Orthonormal rows, each parallel to the planted one (cosine of the subspace angle ~1).
    const Eigen::MatrixXd G = m.components * m.components.transpose();
    EXPECT_LT((G - Eigen::MatrixXd::Identity(4, 4)).cwiseAbs().maxCoeff(), 1e-12);
    for (int k = 0; k < 4; ++k) EXPECT_NEAR(std::abs(m.components.row(k).dot(p.B.row(k))), 1.0, 1e-12);
    // Projection and reconstruction are exact for data in the span.
    const RowMatrix b = pca_project(m.mean, m.components, p.X);
    EXPECT_LT((pca_reconstruct(m.mean, m.components, b) - p.X).cwiseAbs().maxCoeff(), 1e-9);
    for (int k = 0; k < 4; ++k) EXPECT_NEAR(b.col(k).squaredNorm() / 40.0, p.var(k), 1e-9 * p.var(0));
  }
}

TEST(Pca, GramAndSvdAgreeOnGenericData) {
  std::mt19937 rng(8);
  const Eigen::VectorXd w = gaussian(500, 1, rng).col(0).cwiseAbs();
  const RowMatrix X = gaussian(30, 500, rng) * w.asDiagonal();
  const PcaModel a = pca_fit(X, 12, PcaMethod::Gram);
  const PcaModel b = pca_fit(X, 12, PcaMethod::Svd);
  ASSERT_EQ(a.components.rows(), 12);
  ASSERT_EQ(b.components.rows(), 12);
  EXPECT_LT((a.variances - b.variances).cwiseAbs().maxCoeff(), 1e-10 * a.variances(0));
  EXPECT_LT((a.components - b.components).cwiseAbs().maxCoeff(), 1e-8);  // same sign convention
  EXPECT_NEAR(a.total_variance, b.total_variance, 1e-12 * a.total_variance);
  for (int k = 1; k < 12; ++k) EXPECT_GE(a.variances(k - 1), a.variances(k));
}

TEST(Pca, AtMostNMinusOneComponents) {
  std::mt19937 rng(2);
  const RowMatrix X = gaussian(6, 200, rng);
  for (auto method : {PcaMethod::Gram, PcaMethod::Svd}) {
    const PcaModel m = pca_fit(X, 50, method);
    EXPECT_EQ(m.components.rows(), 5);
    EXPECT_NEAR(m.variances.sum(), m.total_variance, 1e-10 * m.total_variance);  // all variance kept
  }
  const PcaModel one = pca_fit(X.topRows(2), 3);
  EXPECT_EQ(one.components.rows(), 1);
  // Identical samples: no variance, no components.
  RowMatrix same(5, 10);
  same.rowwise() = X.row(0);
  EXPECT_EQ(pca_fit(same, 3).components.rows(), 0);
}

TEST(Pca, RejectsBadInput) {
  std::mt19937 rng(2);
  RowMatrix X = gaussian(6, 20, rng);
  EXPECT_THROW(pca_fit(X.topRows(1), 2), InvalidInput);
  EXPECT_THROW(pca_fit(X, 0), InvalidInput);
  X(4, 7) = std::numeric_limits<double>::quiet_NaN();
  try {
    pca_fit(X, 2);
    FAIL();
  } catch (const InvalidInput& e) {
    EXPECT_NE(std::string(e.what()).find("sample 4"), std::string::npos) << e.what();
  }
  const PcaModel m = pca_fit(gaussian(6, 20, rng), 3);
  EXPECT_THROW(pca_project(m.mean, m.components, gaussian(2, 19, rng)), InvalidInput);
  EXPECT_THROW(pca_reconstruct(m.mean, m.components, gaussian(2, 4, rng)), InvalidInput);
}

TEST(Pca, GramStaysOrthonormalOnAWideSpectrum) {
  // Variances spanning 12 decades, data far from the origin: the Gram route squares the condition
  // number; its Rayleigh-Ritz step must still give orthonormal components and accurate variances.
  std::mt19937 rng(6);
  Eigen::VectorXd sigma(30);
  for (int k = 0; k < 30; ++k) sigma(k) = std::pow(10.0, 3.0 - 6.0 * k / 29.0);
  Planted p = planted(50, 2000, sigma, rng);
  p.X.array() += 1000.0;
  for (auto method : {PcaMethod::Gram, PcaMethod::Svd}) {
    const PcaModel m = pca_fit(p.X, 40, method);
    ASSERT_EQ(m.components.rows(), 30);
    const Eigen::MatrixXd G = m.components * m.components.transpose();
    EXPECT_LT((G - Eigen::MatrixXd::Identity(30, 30)).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LT((m.variances.array() / p.var.array() - 1.0).abs().maxCoeff(), 1e-8);
  }
}
