// Closed-form cases of the bi-Laplacian fairing (fairing.hpp).
#include <gtest/gtest.h>

#include "bodymodel/errors.hpp"
#include "bodymodel/fairing.hpp"
#include "mesh_fixtures.hpp"

using namespace bodymodel;
using bodymodel::testing::grid_mesh;

namespace {
// The interior vertices of an (n+1)^2 grid at least `margin` rings from its border.
Eigen::VectorXi inner_vertices(int n, int margin) {
  std::vector<int> v;
  for (int j = margin; j <= n - margin; ++j)
    for (int i = margin; i <= n - margin; ++i) v.push_back(j * (n + 1) + i);
  return Eigen::Map<Eigen::VectorXi>(v.data(), static_cast<Eigen::Index>(v.size()));
}
}  // namespace

TEST(Fairing, APlaneIsRestoredExactly) {
  // A tilted plane whose middle is scrambled: with the unknowns two rings inside the border,
  // the plane (its grid positions too) is the unique solution of the bi-Laplacian rows.
  auto m = grid_mesh(12, 12, 0.0, 1.0, 0.0, 1.0, [](double x, double y) { return 0.3 * x - 0.2 * y; });
  const Points truth = m.V;
  const Eigen::VectorXi u = inner_vertices(12, 2);
  for (Eigen::Index q = 0; q < u.size(); ++q) m.V.row(u[q]) += Eigen::RowVector3d(0.05, -0.03, 0.4) * std::sin(q);
  const Points out = fair_vertices(m.V, m.F, u);
  EXPECT_LT((out - truth).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(Fairing, OnlyTheUnknownsMove) {
  auto m = grid_mesh(10, 10, 0.0, 1.0, 0.0, 1.0, [](double x, double y) { return x * x + y * y; });
  const Eigen::VectorXi u = inner_vertices(10, 4);
  const Points out = fair_vertices(m.V, m.F, u);
  std::vector<bool> moved(static_cast<size_t>(m.V.rows()), false);
  for (Eigen::Index q = 0; q < u.size(); ++q) moved[static_cast<size_t>(u[q])] = true;
  for (Eigen::Index i = 0; i < m.V.rows(); ++i)
    if (!moved[static_cast<size_t>(i)]) EXPECT_EQ((out.row(i) - m.V.row(i)).norm(), 0.0) << i;
  // a paraboloid's bi-Laplacian (uniform weights, regular grid) vanishes too: the patch keeps it
  EXPECT_LT((out - m.V).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(Fairing, NoUnknownsIsTheIdentity) {
  auto m = grid_mesh(3, 3, 0.0, 1.0, 0.0, 1.0, [](double, double) { return 0.0; });
  EXPECT_EQ((fair_vertices(m.V, m.F, Eigen::VectorXi()) - m.V).norm(), 0.0);
}

TEST(Fairing, BadInputIsRefused) {
  auto m = grid_mesh(4, 4, 0.0, 1.0, 0.0, 1.0, [](double, double) { return 0.0; });
  EXPECT_THROW(fair_vertices(m.V, m.F, Eigen::VectorXi::Constant(1, 99)), InvalidInput);
  Eigen::VectorXi twice(2);
  twice << 6, 6;
  EXPECT_THROW(fair_vertices(m.V, m.F, twice), InvalidInput);
  Points nan = m.V;
  nan(0, 0) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(fair_vertices(nan, m.F, Eigen::VectorXi::Constant(1, 6)), InvalidInput);
  // every vertex unknown: nothing fixes the surface, the positions are undetermined
  Eigen::VectorXi all(m.V.rows());
  for (Eigen::Index i = 0; i < all.size(); ++i) all[i] = static_cast<int>(i);
  EXPECT_THROW(fair_vertices(m.V, m.F, all), NumericalError);
}
