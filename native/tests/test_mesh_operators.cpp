// The mesh operators the surface fit's thin-plate term is made of.
#include <gtest/gtest.h>

#include <random>

#include "bodymodel/mesh_operators.hpp"
#include "mesh_fixtures.hpp"

namespace bodymodel {
namespace {

using Sparse = Eigen::SparseMatrix<double>;

TEST(MeshOperators, LumpedAreasAddUpToTheSurfaceArea) {
  const auto plane = testing::grid_mesh(6, 4, 0.0, 3.0, 0.0, 1.0, [](double, double) { return 0.0; });
  const Eigen::VectorXd a = lumped_vertex_areas(plane.V, plane.F);
  EXPECT_NEAR(a.sum(), 3.0, 1e-12);
  const double third = 0.5 * 0.5 * 0.25 / 3.0;   // a third of one triangle of the 0.5 x 0.25 cells
  EXPECT_NEAR(a[0], 2.0 * third, 1e-12);          // the corner on the cells' diagonal: two triangles
  EXPECT_NEAR(a[6], third, 1e-12);                // the corner off it: one
  EXPECT_NEAR(a[8], 6.0 * third, 1e-12);          // an interior vertex: six
  const auto box = testing::box_mesh(1.0);
  EXPECT_NEAR(lumped_vertex_areas(box.V, box.F).sum(), 24.0, 1e-12);
}

TEST(MeshOperators, CotangentLaplacianIsExactForLinearFunctionsInThePlane) {
  const auto m = testing::grid_mesh(6, 4, 0.0, 3.0, 0.0, 1.0, [](double, double) { return 0.0; });
  const Sparse L = cotangent_laplacian(m.V, m.F);
  EXPECT_LT((Sparse(L.transpose()) - L).norm(), 1e-14);
  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(m.V.rows());
  EXPECT_LT((L * ones).cwiseAbs().maxCoeff(), 1e-12);
  const Eigen::VectorXd f = 2.0 * m.V.col(0) - 3.0 * m.V.col(1) + Eigen::VectorXd::Constant(m.V.rows(), 0.5);
  const Eigen::VectorXd Lf = L * f;
  for (int j = 1; j < 4; ++j)
    for (int i = 1; i < 6; ++i) EXPECT_NEAR(Lf[j * 7 + i], 0.0, 1e-12) << "interior vertex " << i << "," << j;
  for (int k = 0; k < L.outerSize(); ++k)
    for (Sparse::InnerIterator it(L, k); it; ++it)
      if (it.row() != it.col()) {
        EXPECT_LE(it.value(), 0.0);
      }
}

TEST(MeshOperators, AnObtuseAngleGivesNoNegativeWeight) {
  Points V(3, 3);
  V << 0, 0, 0, 2, 0, 0, 1, 0.2, 0;  // the angle at vertex 2 is obtuse: cot < 0 for edge 0-1
  Faces F(1, 3);
  F << 0, 1, 2;
  const Sparse L = cotangent_laplacian(V, F);
  EXPECT_EQ(L.coeff(0, 1), 0.0);
  EXPECT_EQ(L.coeff(1, 0), 0.0);
  EXPECT_LT(L.coeff(0, 2), 0.0);
  EXPECT_LT(L.coeff(1, 2), 0.0);
}

TEST(MeshOperators, ThinPlateEnergyIsLtMinvLAndVanishesOnConstants) {
  const auto m = testing::icosphere(1.0, 2);
  const Sparse K = thin_plate_energy(m.V, m.F);
  const Sparse L = cotangent_laplacian(m.V, m.F);
  const Eigen::VectorXd a = lumped_vertex_areas(m.V, m.F);
  const Sparse ref = Sparse(L.transpose()) * a.cwiseInverse().asDiagonal() * L;
  EXPECT_LT((K - ref).norm(), 1e-12 * ref.norm());
  EXPECT_LT((K * Eigen::VectorXd::Ones(m.V.rows())).cwiseAbs().maxCoeff(), 1e-9);
  std::mt19937 rng(3);
  std::normal_distribution<double> g;
  Eigen::VectorXd x(m.V.rows());
  for (Eigen::Index i = 0; i < x.size(); ++i) x[i] = g(rng);
  EXPECT_GT(x.dot(K * x), 0.0);
  // a smooth field (the height z on the sphere) bends far less than noise of the same size
  const Eigen::VectorXd z = m.V.col(2);
  EXPECT_LT(z.dot(K * z) / z.squaredNorm(), 0.01 * x.dot(K * x) / x.squaredNorm());
}

TEST(MeshOperators, AVertexNoFaceUsesKeepsTheOperatorFinite) {
  auto m = testing::grid_mesh(2, 2, 0.0, 1.0, 0.0, 1.0, [](double, double) { return 0.0; });
  m.V.conservativeResize(m.V.rows() + 1, 3);
  m.V.row(m.V.rows() - 1) << 5.0, 5.0, 5.0;
  const Sparse K = thin_plate_energy(m.V, m.F);
  EXPECT_TRUE(Eigen::MatrixXd(K).allFinite());
  EXPECT_EQ(Eigen::MatrixXd(K).row(m.V.rows() - 1).cwiseAbs().maxCoeff(), 0.0);
}

}  // namespace
}  // namespace bodymodel
