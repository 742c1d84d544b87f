// The supernodal Cholesky against Eigen's SimplicialLDLT on the systems the fits solve.
#include <gtest/gtest.h>

#include <Eigen/SparseCholesky>
#include <random>
#include <thread>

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

// The same mesh with its vertices relabelled (reversed): the same size and number of entries, another pattern.
testing::TestMesh relabelled(testing::TestMesh m) {
  const int n = static_cast<int>(m.V.rows());
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    for (int c = 0; c < 3; ++c) m.F(f, c) = n - 1 - m.F(f, c);
  m.V = m.V.colwise().reverse().eval();
  return m;
}

RowMatrix solved(SupernodalCholesky& chol, const Sparse& A) {
  EXPECT_TRUE(chol.factorize(A));
  return chol.solve(random_rhs(A.rows(), 3, 5));
}

TEST(SupernodalCholesky, SharedAnalysisIsReusedForTheSamePatternOnly) {
  // isolated vertices make these patterns this test's own (no other test analyses them)
  const auto m = testing::icosphere(1.0, 2);
  const Sparse A = mesh_system(m, 0.3, 11), A2 = mesh_system(m, 2.0, 11), B = mesh_system(relabelled(m), 0.3, 11);
  ASSERT_EQ(A.rows(), B.rows());
  ASSERT_EQ(A.nonZeros(), B.nonZeros());
  SupernodalCholesky fresh, first, second, other;
  fresh.analyze(A);
  EXPECT_FALSE(first.analyze_shared(A));
  EXPECT_TRUE(second.analyze_shared(A2));  // the same pattern, other values
  EXPECT_FALSE(other.analyze_shared(B));   // another pattern of the same size: analysed anew
  const RowMatrix x = solved(fresh, A2);
  EXPECT_EQ(Eigen::MatrixXd(solved(second, A2) - x).cwiseAbs().maxCoeff(), 0.0);  // the same analysis, bit for bit
  EXPECT_EQ(Eigen::MatrixXd(solved(first, A2) - x).cwiseAbs().maxCoeff(), 0.0);
  const RowMatrix b = random_rhs(B.rows(), 3, 5);
  EXPECT_LT((B * Eigen::MatrixXd(solved(other, B)) - Eigen::MatrixXd(b)).norm(), 1e-10 * b.norm());
  // the cache keeps the last kAnalysesKept patterns: after as many new ones, A is analysed anew
  for (int extra = 0; extra < SupernodalCholesky::kAnalysesKept; ++extra) {
    SupernodalCholesky c;
    EXPECT_FALSE(c.analyze_shared(mesh_system(m, 1.0, 12 + extra)));
  }
  SupernodalCholesky again;
  EXPECT_FALSE(again.analyze_shared(A));
  EXPECT_TRUE(again.analyze_shared(A));
}

TEST(SupernodalCholesky, SharedAnalysisFromTwoThreadsAtOnce) {
  const auto m = testing::icosphere(1.0, 3);
  const Sparse A = mesh_system(m, 1e-3, 3);
  SupernodalCholesky reference;
  reference.analyze(A);
  const RowMatrix x = solved(reference, A);
  std::vector<RowMatrix> results(4);
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&, t] {
      for (int r = 0; r < 5; ++r) {
        SupernodalCholesky chol;
        chol.analyze_shared(A);
        if (!chol.factorize(A)) return;
        results[static_cast<size_t>(t)] = chol.solve(random_rhs(A.rows(), 3, 5));
      }
    });
  for (auto& th : threads) th.join();
  for (const auto& r : results) {
    ASSERT_EQ(r.rows(), A.rows());
    EXPECT_EQ(Eigen::MatrixXd(r - x).cwiseAbs().maxCoeff(), 0.0);
  }
}

}  // namespace
}  // namespace bodymodel
