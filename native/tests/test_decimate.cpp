// Closed-form cases of the quadric decimation (decimate.hpp).
#include <gtest/gtest.h>

#include <map>
#include <utility>

#include "bodymodel/decimate.hpp"
#include "bodymodel/errors.hpp"
#include "mesh_fixtures.hpp"

using namespace bodymodel;
using bodymodel::testing::grid_mesh;
using bodymodel::testing::icosphere;

namespace {
std::map<std::pair<int, int>, int> edge_counts(const Faces& F) {
  std::map<std::pair<int, int>, int> e;
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int c = 0; c < 3; ++c) {
      int a = F(f, c), b = F(f, (c + 1) % 3);
      if (a > b) std::swap(a, b);
      ++e[{a, b}];
    }
  return e;
}
}  // namespace

TEST(Decimate, SphereStaysAClosedSphere) {
  const auto m = icosphere(1.0, 4);  // 2562 vertices
  DecimateOptions o;
  o.target_vertices = 400;
  const DecimateResult r = decimate(m.V, m.F, o);
  EXPECT_LE(r.V.rows(), 400);
  EXPECT_GE(r.V.rows(), 380);
  const auto e = edge_counts(r.F);
  for (const auto& kv : e) EXPECT_EQ(kv.second, 2) << "edge " << kv.first.first << "-" << kv.first.second;
  EXPECT_EQ(r.V.rows() - static_cast<Eigen::Index>(e.size()) + r.F.rows(), 2);  // Euler characteristic
  for (Eigen::Index i = 0; i < r.V.rows(); ++i) EXPECT_NEAR(r.V.row(i).norm(), 1.0, 0.02);
  ASSERT_EQ(r.vertex_map.size(), m.V.rows());
  for (Eigen::Index i = 0; i < r.vertex_map.size(); ++i) {
    ASSERT_GE(r.vertex_map[i], 0);
    ASSERT_LT(r.vertex_map[i], r.V.rows());
  }
}

TEST(Decimate, FlatGridKeepsItsRimAndPlane) {
  const auto g = grid_mesh(30, 30, -1, 1, -1, 1, [](double, double) { return 0.0; });
  DecimateOptions o;
  o.target_vertices = 150;
  const DecimateResult r = decimate(g.V, g.F, o);
  EXPECT_LE(r.V.rows(), 150);
  EXPECT_LT(r.V.col(2).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_NEAR(r.V.col(0).maxCoeff(), 1.0, 1e-9);
  EXPECT_NEAR(r.V.col(0).minCoeff(), -1.0, 1e-9);
  EXPECT_NEAR(r.V.col(1).maxCoeff(), 1.0, 1e-9);
  EXPECT_NEAR(r.V.col(1).minCoeff(), -1.0, 1e-9);
  // every face keeps the upward winding
  for (Eigen::Index f = 0; f < r.F.rows(); ++f) {
    const Eigen::RowVector3d a = r.V.row(r.F(f, 0)), b = r.V.row(r.F(f, 1)), c = r.V.row(r.F(f, 2));
    EXPECT_GT((b - a).cross(c - a)[2], 0.0);
  }
}

TEST(Decimate, BadInputIsReported) {
  const auto m = icosphere(1.0, 1);
  DecimateOptions o;
  o.target_vertices = 2;
  EXPECT_THROW(decimate(m.V, m.F, o), InvalidInput);
  Faces bad = m.F;
  bad(0, 0) = 1000;
  EXPECT_THROW(decimate(m.V, bad, DecimateOptions()), InvalidInput);
}
