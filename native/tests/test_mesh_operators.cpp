// The mesh operators the surface fit's thin-plate term is made of.
#include <gtest/gtest.h>

#include <algorithm>
#include <numeric>
#include <random>

#include "bodymodel/errors.hpp"
#include "bodymodel/mesh_operators.hpp"
#include "bodymodel/surface_fit.hpp"  // faces_touching_boundary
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

TEST(MeshOperators, CoincidentVerticesMergedGiveTheSurfacesOwnConnectivity) {
  const auto box = testing::box_mesh(1.0);
  EXPECT_EQ(coincident_vertices_merged(box.V, box.F), box.F);  // nothing repeats: F as it is
  // the same box as a triangle soup (every face its own three vertices, as an unwelded file has it)
  Points V(3 * box.F.rows(), 3);
  Faces F(box.F.rows(), 3);
  for (Eigen::Index f = 0; f < box.F.rows(); ++f)
    for (int c = 0; c < 3; ++c) {
      V.row(3 * f + c) = box.V.row(box.F(f, c));
      F(f, c) = static_cast<int>(3 * f + c);
    }
  for (std::uint8_t r : faces_touching_boundary(F)) EXPECT_EQ(r, 1);  // unwelded: all rim
  const Faces M = coincident_vertices_merged(V, F);
  for (std::uint8_t r : faces_touching_boundary(M)) EXPECT_EQ(r, 0);  // merged: a closed box again
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int c = 0; c < 3; ++c) {
      EXPECT_EQ(V.row(M(f, c)), V.row(F(f, c)));  // the same corners, at the same places
      EXPECT_LE(M(f, c), F(f, c));                // each the first vertex at its position
    }
  EXPECT_NEAR(lumped_vertex_areas(V, M).sum(), lumped_vertex_areas(box.V, box.F).sum(), 1e-12);
}

// Two unit squares side by side, the left sampled on a 20 x 20 grid, the right on an 80 x 80 one
// (16 times as dense), each point standing for its grid cell's area.
struct TwoDensities {
  Points V;
  Eigen::VectorXd area;
};
TwoDensities two_densities() {
  TwoDensities m;
  const int a = 20, b = 80;
  m.V.resize(a * a + b * b, 3);
  m.area.resize(a * a + b * b);
  int r = 0;
  for (int half = 0; half < 2; ++half) {
    const int n = half == 0 ? a : b;
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i, ++r) {
        m.V.row(r) << half + (i + 0.5) / n, (j + 0.5) / n, 0.0;
        m.area[r] = 1.0 / (n * n);
      }
  }
  return m;
}

TEST(MeshOperators, EvenAreaSamplesCoverTheSurfaceEvenlyWhateverItsDensity) {
  const TwoDensities m = two_densities();
  const std::vector<AreaSample> s = even_area_samples(m.V, m.area, 200);
  ASSERT_EQ(s.size(), 200u);  // no vertex is wider than a step here
  int left = 0;
  double sum = 0.0;
  for (const AreaSample& q : s) {
    left += m.V(q.vertex, 0) < 1.0;
    sum += q.area;
    EXPECT_NEAR(q.area, 0.01, 1e-12);
  }
  EXPECT_NEAR(sum, 2.0, 1e-9);
  // as many on the sparse half as on the dense one (a sample of every k-th vertex: 12 of 200)
  EXPECT_NEAR(left, 100, 2);
  // spread out: every point of the sparse half within 0.15 of a sample (the samples' spacing 0.1)
  for (int r = 0; r < 400; ++r) {
    double best = 1e9;
    for (const AreaSample& q : s) best = std::min(best, (m.V.row(r) - m.V.row(q.vertex)).norm());
    EXPECT_LT(best, 0.15) << "point " << r;
  }
}

TEST(MeshOperators, EvenAreaSamplesDoNotDependOnTheVertexOrder) {
  const TwoDensities m = two_densities();
  std::vector<int> perm(static_cast<size_t>(m.V.rows()));
  std::iota(perm.begin(), perm.end(), 0);
  std::shuffle(perm.begin(), perm.end(), std::mt19937(7));
  Points W(m.V.rows(), 3);
  Eigen::VectorXd wa(m.V.rows());
  for (Eigen::Index r = 0; r < m.V.rows(); ++r) {
    W.row(r) = m.V.row(perm[static_cast<size_t>(r)]);
    wa[r] = m.area[perm[static_cast<size_t>(r)]];
  }
  const std::vector<AreaSample> a = even_area_samples(m.V, m.area, 150), b = even_area_samples(W, wa, 150);
  ASSERT_EQ(a.size(), b.size());
  for (size_t q = 0; q < a.size(); ++q) {
    EXPECT_EQ(m.V.row(a[q].vertex), W.row(b[q].vertex)) << "sample " << q;
    EXPECT_EQ(a[q].area, b[q].area);
  }
}

TEST(MeshOperators, EvenAreaSamplesSkipEmptyVerticesAndMergeWideOnes) {
  Points V(5, 3);
  V << 0, 0, 0, 1, 0, 0, 2, 0, 0, 3, 0, 0, 4, 0, 0;
  Eigen::VectorXd area(5);
  area << 1.0, 0.0, std::numeric_limits<double>::quiet_NaN(), 6.0, -1.0;
  const std::vector<AreaSample> s = even_area_samples(V, area, 7);  // steps of 1
  ASSERT_EQ(s.size(), 2u);
  double sum = 0.0;
  for (const AreaSample& q : s) {
    EXPECT_TRUE(q.vertex == 0 || q.vertex == 3) << q.vertex;
    EXPECT_NEAR(q.area, area[q.vertex], 1e-12);  // the wide one carries its six steps
    sum += q.area;
  }
  EXPECT_NEAR(sum, 7.0, 1e-12);
  EXPECT_TRUE(even_area_samples(V, area, 0).empty());
  EXPECT_TRUE(even_area_samples(V, Eigen::VectorXd::Zero(5), 3).empty());
}

TEST(MeshOperators, EvenAreaSamplesAlongTheCurveAreTheSamplesInTwoHalves) {
  const TwoDensities m = two_densities();
  const std::vector<int> order = z_ordered_vertices(m.V, m.area);
  EXPECT_EQ(order.size(), static_cast<size_t>(m.V.rows()));  // every vertex has area here
  for (Eigen::Index count : {1, 37, 150, 400}) {
    const std::vector<AreaSample> a = even_area_samples(m.V, m.area, count),
                                  b = even_area_samples_along(order, m.area, count);
    ASSERT_EQ(a.size(), b.size()) << count;
    for (size_t q = 0; q < a.size(); ++q) {
      EXPECT_EQ(a[q].vertex, b[q].vertex);
      EXPECT_EQ(a[q].area, b[q].area);
    }
  }
  Points V(3, 3);
  V << 0, 0, 0, 1, 0, 0, 2, 0, 0;
  Eigen::VectorXd area(3);
  area << 1.0, 0.0, 2.0;
  EXPECT_EQ(z_ordered_vertices(V, area), (std::vector<int>{0, 2}));  // no area: never on the curve
  EXPECT_THROW(even_area_samples_along({0, 3}, area, 2), InvalidInput);  // a vertex the areas do not have
}

}  // namespace
}  // namespace bodymodel
