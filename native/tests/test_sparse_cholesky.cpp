// The supernodal Cholesky against Eigen's SimplicialLDLT on the systems the fits solve.
#include <gtest/gtest.h>

#include <Eigen/SparseCholesky>
#include <random>

#include "bodymodel/errors.hpp"
#include "bodymodel/sparse_cholesky.hpp"
#include "mesh_fixtures.hpp"

namespace bodymodel {
namespace {

using Sparse = Eigen::SparseMatrix<double>;

// A thin-plate-like system on a mesh: L'L (the 2-ring pattern) + a positive diagonal, both
// triangles stored, plus `isolated` vertices that no face uses (a diagonal entry only).
Sparse mesh_system(const testing::TestMesh& m, double shift, int isolated = 0) {
  const Eigen::Index n = m.V.rows() + isolated;
  std::vector<Eigen::Triplet<double>> t;
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    for (int c = 0; c < 3; ++c) {
      const int i = m.F(f, c), j = m.F(f, (c + 1) % 3);
      t.emplace_back(i, j, -1.0);
      t.emplace_back(j, i, -1.0);
      t.emplace_back(i, i, 1.0);
      t.emplace_back(j, j, 1.0);
    }
  Sparse L(n, n);
  L.setFromTriplets(t.begin(), t.end());
  Sparse A = Sparse(L.transpose()) * L;
  for (Eigen::Index i = 0; i < n; ++i) A.coeffRef(i, i) += shift * (1.0 + 0.01 * static_cast<double>(i % 7));
  A.makeCompressed();
  return A;
}

RowMatrix random_rhs(Eigen::Index n, Eigen::Index k, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g;
  RowMatrix B(n, k);
  for (Eigen::Index i = 0; i < B.size(); ++i) B.data()[i] = g(rng);
  return B;
}

// Same solution as SimplicialLDLT to `agree` (relative), and a residual as small as its (backward
// stable: at most 10x Eigen's, or 1e-12 of |B|).
void expect_solves_like_eigen(const Sparse& A, Eigen::Index k, double agree = 1e-9) {
  SupernodalCholesky chol;
  chol.analyze(A);
  ASSERT_TRUE(chol.factorize(A));
  const RowMatrix B = random_rhs(A.rows(), k, 7);
  const RowMatrix X = chol.solve(B);
  Eigen::SimplicialLDLT<Sparse> ref(A);
  ASSERT_EQ(ref.info(), Eigen::Success);
  const Eigen::MatrixXd Xr = ref.solve(Eigen::MatrixXd(B));
  EXPECT_LT((Eigen::MatrixXd(X) - Xr).norm(), agree * Xr.norm());
  const double residual = (A * Eigen::MatrixXd(X) - Eigen::MatrixXd(B)).norm();
  const double eigen_residual = (A * Xr - Eigen::MatrixXd(B)).norm();
  EXPECT_LE(residual, std::max(10.0 * eigen_residual, 1e-12 * B.norm()));
  EXPECT_GE(chol.factor_entries(), A.rows());  // at least the diagonal
  EXPECT_LE(chol.supernodes(), A.rows());
}

TEST(SupernodalCholesky, SolvesLikeEigenOnAMeshSystem) {
  const auto m = testing::icosphere(1.0, 3);  // 642 vertices: fronts of many sizes, relaxed merges
  expect_solves_like_eigen(mesh_system(m, 1e-3), 3);
}

TEST(SupernodalCholesky, SolvesAnIllConditionedSystem) {
  // The surface fit's finest stages: a tiny diagonal beside the bi-Laplacian (condition ~1e10,
  // so the two factorisations' roundings may differ by ~1e-6 of the solution).
  const auto m = testing::icosphere(1.0, 3);
  expect_solves_like_eigen(mesh_system(m, 1e-8), 3, 1e-4);
}

TEST(SupernodalCholesky, IsolatedVerticesAndOneRightHandSide) {
  expect_solves_like_eigen(mesh_system(testing::icosphere(1.0, 2), 0.5, 5), 1);
  expect_solves_like_eigen(mesh_system(testing::box_mesh(1.0), 0.5), 4);
}

TEST(SupernodalCholesky, DiagonalAndOneByOne) {
  Sparse D(4, 4);
  for (int i = 0; i < 4; ++i) D.insert(i, i) = 1.0 + i;
  D.makeCompressed();
  expect_solves_like_eigen(D, 2);
  Sparse one(1, 1);
  one.insert(0, 0) = 4.0;
  one.makeCompressed();
  SupernodalCholesky chol;
  chol.analyze(one);
  ASSERT_TRUE(chol.factorize(one));
  EXPECT_DOUBLE_EQ(chol.solve(RowMatrix::Constant(1, 1, 2.0))(0, 0), 0.5);
}

TEST(SupernodalCholesky, RefactorisesNewValuesOnThePattern) {
  const auto m = testing::icosphere(1.0, 2);
  const Sparse A = mesh_system(m, 1e-2), B = mesh_system(m, 3.0);
  SupernodalCholesky chol;
  chol.analyze(A);
  ASSERT_TRUE(chol.factorize(A));
  ASSERT_TRUE(chol.factorize(B));  // the same pattern, other values
  const RowMatrix b = random_rhs(B.rows(), 3, 3);
  EXPECT_LT((B * Eigen::MatrixXd(chol.solve(b)) - Eigen::MatrixXd(b)).norm(), 1e-10 * b.norm());
}

TEST(SupernodalCholesky, NotPositiveDefiniteIsReported) {
  const auto m = testing::icosphere(1.0, 2);
  Sparse A = mesh_system(m, 1e-2);
  SupernodalCholesky chol;
  chol.analyze(A);
  A.coeffRef(5, 5) = -1.0;  // same pattern
  EXPECT_FALSE(chol.factorize(A));
  EXPECT_THROW(chol.solve(random_rhs(A.rows(), 3, 1)), NumericalError);
}

TEST(SupernodalCholesky, BadInputIsRefused) {
  SupernodalCholesky chol;
  Sparse rect(3, 4);
  rect.makeCompressed();
  EXPECT_THROW(chol.analyze(rect), InvalidInput);
  Sparse upper(3, 3);  // one triangle only: not a symmetric pattern
  upper.insert(0, 0) = 2.0;
  upper.insert(1, 1) = 2.0;
  upper.insert(2, 2) = 2.0;
  upper.insert(0, 2) = 1.0;
  upper.makeCompressed();
  EXPECT_THROW(chol.analyze(upper), InvalidInput);
  const Sparse A = mesh_system(testing::icosphere(1.0, 1), 1.0), B = mesh_system(testing::icosphere(1.0, 2), 1.0);
  chol.analyze(A);
  EXPECT_THROW(chol.factorize(B), InvalidInput);  // another pattern
  ASSERT_TRUE(chol.factorize(A));
  EXPECT_THROW(chol.solve(random_rhs(A.rows() + 1, 3, 1)), InvalidInput);
}

}  // namespace
}  // namespace bodymodel
