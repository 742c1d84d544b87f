// Catmull-Clark operators and the cage fit: closed-form cases (cube limit points and normals),
// affine invariance (rows sum to 1), composition (level 2 == level 1 twice), boundary rules,
// least-squares exactness, bad input.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <string>

#include "bodymodel/errors.hpp"
#include "bodymodel/subdivision.hpp"

using namespace bodymodel;

namespace {

// Cube [-1,1]^3: vertex i has x = bit0, y = bit1, z = bit2; six outward quads.
Cage cube_cage() {
  Cage c;
  c.n_vertices = 8;
  c.face_vertices = {0, 2, 3, 1,   // z = -1
                     4, 5, 7, 6,   // z = +1
                     0, 1, 5, 4,   // y = -1
                     2, 6, 7, 3,   // y = +1
                     0, 4, 6, 2,   // x = -1
                     1, 3, 7, 5};  // x = +1
  c.face_counts = {4, 4, 4, 4, 4, 4};
  return c;
}

Points cube_points(double h = 1.0) {
  Points V(8, 3);
  for (int i = 0; i < 8; ++i) V.row(i) << ((i & 1) ? h : -h), ((i & 2) ? h : -h), ((i & 4) ? h : -h);
  return V;
}

// An open n x n grid of quads in the plane z = 0 (vertices (i, j)), counter-clockwise from +z.
Cage grid_cage(int n, Points* V) {
  Cage c;
  c.n_vertices = (n + 1) * (n + 1);
  V->resize(c.n_vertices, 3);
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) V->row(j * (n + 1) + i) << i, j, 0.0;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      int a = j * (n + 1) + i;
      c.face_vertices.insert(c.face_vertices.end(), {a, a + 1, a + n + 2, a + n + 1});
      c.face_counts.push_back(4);
    }
  return c;
}

// Triangular prism: two triangles and three quads (a mixed cage), outward.
Cage prism_cage(Points* V) {
  Cage c;
  c.n_vertices = 6;
  V->resize(6, 3);
  *V << 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 0, 1, 0, 1, 1;
  c.face_vertices = {0, 2, 1, 3, 4, 5, 0, 1, 4, 3, 1, 2, 5, 4, 2, 0, 3, 5};
  c.face_counts = {3, 3, 4, 4, 4};
  return c;
}

Cage cage_from_quads(const Quads& Q, int n_vertices) {
  Cage c;
  c.n_vertices = n_vertices;
  for (Eigen::Index f = 0; f < Q.rows(); ++f) {
    for (int j = 0; j < 4; ++j) c.face_vertices.push_back(Q(f, j));
    c.face_counts.push_back(4);
  }
  return c;
}

Points perturbed(const Points& V, double sigma, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, sigma);
  Points P = V;
  for (Eigen::Index i = 0; i < P.rows(); ++i)
    for (int k = 0; k < 3; ++k) P(i, k) += g(rng);
  return P;
}

}  // namespace

TEST(Subdivision, CubeCornerAndFaceLimitPointsAreClosedForm) {
  // Limit of a valence-n vertex of a quad mesh: (n^2 p + 4 sum e + sum f) / (n (n + 5)).
  // Cube corner (valence 3): (9 + 4 - 1) / 24 = 1/2 per coordinate. Face centre after one step
  // (valence 4, edge points (3/4, 0, +-3/4)..., corner points +-5/9): x = (16 + 12 + 20/9) / 36 = 68/81.
  for (int level = 1; level <= 3; ++level) {
    SubdivisionSurface sd = SubdivisionSurface::build(cube_cage(), {level});
    const Points P = sd.limit_positions(cube_points());
    for (int i = 0; i < 8; ++i) {
      for (int k = 0; k < 3; ++k) EXPECT_NEAR(P(i, k), 0.5 * (cube_points()(i, k)), 1e-14) << "level " << level;
    }
    // The refined vertex nearest to (1,0,0) on the limit surface is the x = +1 face centre.
    const Points R = sd.refine(cube_points());
    Eigen::Index best = 0;
    (R.rowwise() - Eigen::RowVector3d(1, 0, 0)).rowwise().squaredNorm().minCoeff(&best);
    EXPECT_NEAR(P(best, 0), 68.0 / 81.0, 1e-14);
    EXPECT_NEAR(P(best, 1), 0.0, 1e-14);
    EXPECT_NEAR(P(best, 2), 0.0, 1e-14);
    if (level == 1) {
      EXPECT_NEAR(R(best, 0), 1.0, 1e-14);  // the face point itself
      for (int i = 0; i < 8; ++i) EXPECT_NEAR(R(i, 0), 5.0 / 9.0 * cube_points()(i, 0), 1e-14);
    }
  }
}

TEST(Subdivision, CubeLimitNormalsPointOutwardAlongTheSymmetry) {
  SubdivisionSurface sd = SubdivisionSurface::build(cube_cage(), {2});
  const Points C = cube_points();
  const Points N = sd.limit_normals(C);
  for (int i = 0; i < 8; ++i) {
    Eigen::RowVector3d expect = C.row(i).normalized();
    EXPECT_NEAR((N.row(i) - expect).norm(), 0.0, 1e-12) << "corner " << i;
  }
  // Every limit normal points away from the centre and has unit length.
  const Points P = sd.limit_positions(C);
  for (Eigen::Index i = 0; i < N.rows(); ++i) {
    EXPECT_NEAR(N.row(i).norm(), 1.0, 1e-12);
    EXPECT_GT(N.row(i).dot(P.row(i).normalized()), 0.5);
  }
  // Reversed winding: the normals follow the faces (inward).
  Cage rev = cube_cage();
  for (size_t f = 0; f < rev.face_counts.size(); ++f) std::reverse(rev.face_vertices.begin() + 4 * f, rev.face_vertices.begin() + 4 * f + 4);
  const Points Nr = SubdivisionSurface::build(rev, {2}).limit_normals(C);
  for (int i = 0; i < 8; ++i) EXPECT_NEAR((Nr.row(i) + C.row(i).normalized()).norm(), 0.0, 1e-12);
}

TEST(Subdivision, LimitTangentsAreDerivativesOfTheLimitSurface) {
  // On a sphere-like cage the limit normal must be (nearly) the normal of the refined quads
  // around the vertex at level 3, and Du/Dv rows sum to 0 (a translation does not change them).
  Points V = perturbed(cube_points(), 0.1, 3);
  SubdivisionSurface sd = SubdivisionSurface::build(cube_cage(), {3});
  for (const SparseMatrix* D : {&sd.limit_du_operator(), &sd.limit_dv_operator()}) {
    Eigen::VectorXd rs = (*D) * Eigen::VectorXd::Ones(8);
    EXPECT_LT(rs.cwiseAbs().maxCoeff(), 1e-12);
  }
  const Points N = sd.limit_normals(V);
  const Points P = sd.limit_positions(V);
  Points around = Points::Zero(P.rows(), 3);
  const Quads& Q = sd.refined_quads();
  for (Eigen::Index f = 0; f < Q.rows(); ++f) {
    Eigen::RowVector3d fn = (P.row(Q(f, 2)) - P.row(Q(f, 0))).cross(P.row(Q(f, 3)) - P.row(Q(f, 1)));
    for (int j = 0; j < 4; ++j) around.row(Q(f, j)) += fn.normalized();
  }
  double worst = 0.0;
  for (Eigen::Index i = 0; i < N.rows(); ++i) worst = std::max(worst, std::acos(std::min(1.0, N.row(i).dot(around.row(i).normalized()))));
  EXPECT_LT(worst * 180.0 / M_PI, 5.0);
}

TEST(Subdivision, RowsSumToOneAndCountsMatch) {
  Points Vp;
  const Cage prism = prism_cage(&Vp);
  for (int level = 1; level <= 3; ++level) {
    for (const Cage& c : {cube_cage(), prism}) {
      SubdivisionSurface sd = SubdivisionSurface::build(c, {level});
      const SparseMatrix& S = sd.refine_operator();
      Eigen::VectorXd rs = S * Eigen::VectorXd::Ones(c.n_vertices);
      EXPECT_LT((rs.array() - 1.0).abs().maxCoeff(), 1e-13) << "level " << level;
      Eigen::VectorXd ls = sd.limit_operator() * Eigen::VectorXd::Ones(c.n_vertices);
      EXPECT_LT((ls.array() - 1.0).abs().maxCoeff(), 1e-13);
      long corners = 0;
      for (int n : c.face_counts) corners += n;
      EXPECT_EQ(sd.refined_quads().rows(), corners << (2 * (level - 1)));
      EXPECT_EQ(sd.refined_triangles().rows(), 2 * sd.refined_quads().rows());
      EXPECT_GE(sd.refined_quads().minCoeff(), 0);
      EXPECT_LT(sd.refined_quads().maxCoeff(), sd.n_refined_vertices());
      // Euler characteristic of a closed genus-0 surface: V - E + F = 2 (E = 2 F for quads).
      EXPECT_EQ(sd.n_refined_vertices() - sd.refined_quads().rows(), 2);
      // Vertex children come first: refined vertex i < #C moves towards cage vertex i.
      EXPECT_GT(S.coeff(0, 0), 0.2);
    }
  }
}

TEST(Subdivision, LevelTwoEqualsLevelOneTwice) {
  const Cage c = cube_cage();
  SubdivisionSurface one = SubdivisionSurface::build(c, {1});
  SubdivisionSurface two = SubdivisionSurface::build(c, {2});
  SubdivisionSurface again = SubdivisionSurface::build(cage_from_quads(one.refined_quads(), one.n_refined_vertices()), {1});
  const SparseMatrix S11 = again.refine_operator() * one.refine_operator();
  const SparseMatrix& S2 = two.refine_operator();
  ASSERT_EQ(S11.rows(), S2.rows());
  // The two refiners number edges differently, so the level-2 vertices are a permutation of each
  // other: match rows through a generic embedding, then compare the operators row by row.
  const Points V = perturbed(cube_points(), 0.2, 11);
  const Points A = S2 * V, B = S11 * V;
  const Eigen::MatrixXd D2 = Eigen::MatrixXd(S2), D11 = Eigen::MatrixXd(S11);
  std::vector<int> used(B.rows(), 0);
  for (Eigen::Index i = 0; i < A.rows(); ++i) {
    Eigen::Index j = 0;
    const double d = (B.rowwise() - A.row(i)).rowwise().squaredNorm().minCoeff(&j);
    ASSERT_LT(d, 1e-20) << "level-2 vertex " << i << " has no counterpart";
    EXPECT_EQ(used[j]++, 0);
    EXPECT_LT((D2.row(i) - D11.row(j)).cwiseAbs().maxCoeff(), 1e-14);
  }
  // Vertex children keep their index through both routes.
  for (int i = 0; i < 8; ++i) EXPECT_LT((A.row(i) - B.row(i)).norm(), 1e-14);
}

TEST(Subdivision, BoundaryRules) {
  Points V;
  const Cage g = grid_cage(3, &V);
  SubdivisionSurface smooth = SubdivisionSurface::build(g, {2, BoundaryRule::EdgeOnly});
  SubdivisionSurface corners = SubdivisionSurface::build(g, {2, BoundaryRule::EdgeAndCorner});
  const Points Rs = smooth.refine(V), Rc = corners.refine(V);
  // A planar cage stays planar; the grid's (0,0) corner is pinned only with EdgeAndCorner.
  EXPECT_LT(Rs.col(2).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_LT((Rc.row(0) - V.row(0)).norm(), 1e-15);
  EXPECT_GT((Rs.row(0) - V.row(0)).norm(), 0.1);
  // Smooth boundary rule: a boundary vertex follows the 1/8 6/8 1/8 curve rule along the edge.
  // Corner (0,0) of valence 2 in EdgeOnly: (1/8)(1,0) + (6/8)(0,0) + (1/8)(0,1) after one level.
  SubdivisionSurface one = SubdivisionSurface::build(g, {1, BoundaryRule::EdgeOnly});
  const Points R1 = one.refine(V);
  EXPECT_NEAR(R1(0, 0), 0.125, 1e-15);
  EXPECT_NEAR(R1(0, 1), 0.125, 1e-15);
  // The limit normal of a planar cage is +z everywhere (counter-clockwise faces from +z).
  const Points N = smooth.limit_normals(V);
  for (Eigen::Index i = 0; i < N.rows(); ++i) EXPECT_NEAR(N(i, 2), 1.0, 1e-12);
}

TEST(Subdivision, AffineMapsCommuteWithRefinement) {
  const Cage c = cube_cage();
  SubdivisionSurface sd = SubdivisionSurface::build(c, {2});
  const Points V = perturbed(cube_points(), 0.3, 5);
  Eigen::Matrix3d M;
  M << 1.2, 0.1, -0.3, 0.0, 0.9, 0.2, 0.4, -0.1, 1.1;
  const Eigen::RowVector3d t(10.0, -4.0, 2.5);
  Points W = V * M.transpose();
  W.rowwise() += t;
  Points expect = sd.refine(V) * M.transpose();
  expect.rowwise() += t;
  EXPECT_LT((sd.refine(W) - expect).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(CageFit, ExactWhenTheTargetIsARefinedCage) {
  Points Vg;
  const Cage g = grid_cage(6, &Vg);
  for (const Cage& c : {cube_cage(), g}) {
    const Points V0 = c.n_vertices == 8 ? cube_points(100.0) : Points(Vg * 50.0);
    const Points V = perturbed(V0, 5.0, 7);
    for (int level = 1; level <= 3; ++level) {
      SubdivisionSurface sd = SubdivisionSurface::build(c, {level});
      const Points X = sd.refine(V);
      if (c.n_vertices == 8) {
        // The cube's checkerboard mode (+1/-1 on alternate corners) refines to zero at every
        // level: S has a null space there, so the plain least squares is singular and says so.
        EXPECT_THROW(CageFit(sd.refine_operator(), cage_laplacian(c), 0.0), NumericalError);
      } else {
        CageFit exact(sd.refine_operator(), cage_laplacian(c), 0.0);
        EXPECT_LT((exact.solve(X) - V).cwiseAbs().maxCoeff(), 1e-9) << "level " << level;
      }
      // With smoothing towards a prior equal to the truth, the fit stays exact.
      CageFit smooth(sd.refine_operator(), cage_laplacian(c), 0.5);
      EXPECT_LT((smooth.solve(X, V) - V).cwiseAbs().maxCoeff(), 1e-9);
      // Without a prior the smoothing pulls the cage a little, but it is still a good fit.
      const Points C2 = smooth.solve(X);
      EXPECT_GT((C2 - V).cwiseAbs().maxCoeff(), 1e-6);
      EXPECT_LT((sd.refine(C2) - X).rowwise().norm().maxCoeff(), 20.0);
    }
  }
}

TEST(CageFit, MatchesTheDenseLeastSquaresSolution) {
  const Cage c = cube_cage();
  SubdivisionSurface sd = SubdivisionSurface::build(c, {2});
  const Points X = perturbed(sd.refine(cube_points()), 0.05, 9);  // not exactly representable
  const double mu = 0.3;
  CageFit fit(sd.refine_operator(), cage_laplacian(c), mu);
  const Eigen::MatrixXd S = Eigen::MatrixXd(sd.refine_operator());
  const Eigen::MatrixXd L = Eigen::MatrixXd(cage_laplacian(c));
  Eigen::MatrixXd A(S.rows() + L.rows(), 8);
  A << S, std::sqrt(mu) * L;
  Eigen::MatrixXd b = Eigen::MatrixXd::Zero(A.rows(), 3);
  b.topRows(S.rows()) = X;
  const Eigen::MatrixXd ref = A.colPivHouseholderQr().solve(b);
  EXPECT_LT((Eigen::MatrixXd(fit.solve(X)) - ref).cwiseAbs().maxCoeff(), 1e-10);
}

TEST(CageLaplacian, UniformWeights) {
  const SparseMatrix L = cage_laplacian(cube_cage());
  Eigen::VectorXd rs = L * Eigen::VectorXd::Ones(8);
  EXPECT_LT(rs.cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_DOUBLE_EQ(L.coeff(0, 0), 1.0);
  EXPECT_DOUBLE_EQ(L.coeff(0, 1), -1.0 / 3.0);
  EXPECT_DOUBLE_EQ(L.coeff(0, 7), 0.0);  // the opposite corner is no neighbour
}

TEST(Subdivision, BadInputIsASentence) {
  Cage c = cube_cage();
  EXPECT_THROW(SubdivisionSurface::build(c, {0}), InvalidInput);
  EXPECT_THROW(SubdivisionSurface::build(c, {4}), InvalidInput);
  Cage bad = c;
  bad.face_vertices[5] = 8;
  try {
    SubdivisionSurface::build(bad, {1});
    FAIL() << "expected InvalidInput";
  } catch (const InvalidInput& e) {
    EXPECT_NE(std::string(e.what()).find("cage face 1 refers to vertex 8"), std::string::npos) << e.what();
  }
  bad = c;
  bad.face_counts[0] = 2;
  bad.face_counts[1] = 6;
  EXPECT_THROW(SubdivisionSurface::build(bad, {1}), InvalidInput);
  bad = c;
  bad.face_counts.pop_back();
  EXPECT_THROW(SubdivisionSurface::build(bad, {1}), InvalidInput);
  bad = c;
  bad.face_vertices[1] = 0;  // repeated corner
  EXPECT_THROW(SubdivisionSurface::build(bad, {1}), InvalidInput);
  SubdivisionSurface sd = SubdivisionSurface::build(c, {1});
  EXPECT_THROW(sd.refine(Points::Zero(7, 3)), InvalidInput);
  EXPECT_THROW(CageFit(sd.refine_operator(), cage_laplacian(c), -1.0), InvalidInput);
  CageFit fit(sd.refine_operator(), cage_laplacian(c), 0.1);
  EXPECT_THROW(fit.solve(Points::Zero(5, 3)), InvalidInput);
  EXPECT_THROW(fit.solve(Points::Zero(sd.n_refined_vertices(), 3), Points::Zero(3, 3)), InvalidInput);
  SubdivisionOptions nolimit;
  nolimit.limit = false;
  EXPECT_THROW(SubdivisionSurface::build(c, nolimit).limit_positions(cube_points()), InvalidInput);
}
