// Closed-form cases of the optimal-step non-rigid ICP (nonrigid_icp.hpp).
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <iostream>
#include <limits>

#include "bodymodel/errors.hpp"
#include "bodymodel/nonrigid_icp.hpp"
#include "bodymodel/raycast.hpp"
#include "mesh_fixtures.hpp"

using namespace bodymodel;
using bodymodel::testing::grid_mesh;
using bodymodel::testing::icosphere;

namespace {

Eigen::Matrix3d test_linear() {
  Eigen::Matrix3d R = Eigen::AngleAxisd(0.15, Eigen::Vector3d(0.3, 1.0, 0.2).normalized()).toRotationMatrix();
  Eigen::Matrix3d Sc = Eigen::Vector3d(1.25, 0.9, 1.1).asDiagonal();
  return R * Sc;
}

Points affine_map(const Points& V, const Eigen::Matrix3d& M, const Eigen::RowVector3d& t) {
  return (V * M.transpose()).rowwise() + t;
}

struct Landmarks {
  Eigen::VectorXi face;
  Points bary, target;
};

// Landmarks at the given template vertices, their targets at the same vertices of `target_mesh`.
Landmarks vertex_landmarks(const Points& V, const Faces& F, const Points& target, int count) {
  Landmarks lm;
  Points P = V.topRows(count);
  bodymodel::testing::surface_points(V, F, P, lm.face, lm.bary);
  lm.target = target.topRows(count);
  return lm;
}

NonrigidIcpResult run(const RayScene& scene, const Points& S, const Faces& F, const Landmarks& lm,
                      const NonrigidIcpOptions& o) {
  const Points none(0, 3);
  return nonrigid_icp(scene, S, none, F, lm.face, lm.bary, lm.target, Eigen::VectorXd(), none, Eigen::VectorXd(), o);
}

// Residual of the best affine fit of B to A (max over rows).
double affine_residual(const Points& A, const Points& B) {
  Eigen::MatrixXd H(A.rows(), 4);
  H.leftCols(3) = A;
  H.col(3).setOnes();
  const Eigen::MatrixXd X = H.colPivHouseholderQr().solve(Eigen::MatrixXd(B));
  return (H * X - Eigen::MatrixXd(B)).rowwise().norm().maxCoeff();
}

}  // namespace

TEST(NonrigidIcp, RecoversAnExactAffineDeformation) {
  const auto m = icosphere(1.0, 3);  // 642 vertices
  const Points T = affine_map(m.V, test_linear(), Eigen::RowVector3d(0.2, -0.1, 0.3));
  RayScene scene(T, m.F);
  const Landmarks lm = vertex_landmarks(m.V, m.F, T, 12);
  NonrigidIcpOptions o;
  o.iterations_per_stage = 10;
  o.max_distance = 1.0;
  const NonrigidIcpResult r = run(scene, m.V, m.F, lm, o);
  const double err = (r.vertices - T).rowwise().norm().maxCoeff();
  EXPECT_LT(err, 2e-3) << "max vertex error";
  EXPECT_GT(r.matched_fraction, 0.99);
}

TEST(NonrigidIcp, RecoversASmoothDeformationOntoTheSurface) {
  const auto m = icosphere(1.0, 3);
  Points T = m.V;
  for (Eigen::Index i = 0; i < T.rows(); ++i) {  // smooth, non-affine: bulge with height
    const double z = m.V(i, 2);
    T(i, 0) *= 1.0 + 0.25 * z * z;
    T(i, 1) *= 1.0 + 0.25 * z * z;
  }
  RayScene scene(T, m.F);
  const Landmarks lm = vertex_landmarks(m.V, m.F, T, 42);  // the vertices of the level-1 sphere
  NonrigidIcpOptions o;
  o.stiffness = {20.0, 5.0, 2.0, 1.0, 0.5, 0.2};
  o.iterations_per_stage = 6;
  o.max_distance = 1.0;
  const NonrigidIcpResult r = run(scene, m.V, m.F, lm, o);
  // on the surface
  const ClosestHits c = scene.closest_points(r.vertices);
  EXPECT_LT(c.distance.maxCoeff(), 5e-3);
  // and near the right place along it: a sphere lets points slide freely, so only the landmarks and the
  // stiffness keep the correspondence: it must still be far closer than where it started
  const Eigen::VectorXd e = (r.vertices - T).rowwise().norm();
  const double e0 = (m.V - T).rowwise().norm().mean();
  EXPECT_LT(e.mean(), 0.5 * e0);
  EXPECT_LT(e.maxCoeff(), 0.07);
}

TEST(NonrigidIcp, LandmarksAloneMoveTheShapeByTheirAffineMap) {
  const auto m = icosphere(1.0, 2);
  const Eigen::RowVector3d t(5.0, -3.0, 2.0);
  const Points T = affine_map(m.V, test_linear(), t);
  // the scan is far away from the start shape and the distance bound is tiny: no data at all
  RayScene scene(affine_map(m.V, Eigen::Matrix3d::Identity(), Eigen::RowVector3d(100, 0, 0)), m.F);
  const Landmarks lm = vertex_landmarks(m.V, m.F, T, 12);
  NonrigidIcpOptions o;
  o.max_distance = 1e-6;
  o.landmark_decay = 0.0;
  const NonrigidIcpResult r = run(scene, m.V, m.F, lm, o);
  EXPECT_EQ(r.matched_fraction, 0.0);
  EXPECT_LT((r.vertices - T).rowwise().norm().maxCoeff(), 1e-3);  // the weak pull to the start shape
}

TEST(NonrigidIcp, HighStiffnessGivesAGlobalAffineMap) {
  const auto m = icosphere(1.0, 3);
  Points T = m.V;
  for (Eigen::Index i = 0; i < T.rows(); ++i) T(i, 0) *= 1.0 + 0.3 * m.V(i, 2) * m.V(i, 2);  // non-affine target
  RayScene scene(T, m.F);
  const Landmarks lm = vertex_landmarks(m.V, m.F, T, 12);
  NonrigidIcpOptions o;
  o.stiffness = {1e5};
  o.max_distance = 1.0;
  const NonrigidIcpResult stiff = run(scene, m.V, m.F, lm, o);
  EXPECT_LT(affine_residual(m.V, stiff.vertices), 1e-3);
  o.stiffness = {1e5, 10.0, 2.0, 0.5};
  o.iterations_per_stage = 5;
  const NonrigidIcpResult soft = run(scene, m.V, m.F, lm, o);
  EXPECT_GT(affine_residual(m.V, soft.vertices), 0.02);  // soft stiffness leaves the affine family
  const ClosestHits cs = scene.closest_points(stiff.vertices), cf = scene.closest_points(soft.vertices);
  EXPECT_LT(cf.distance.mean(), 0.2 * cs.distance.mean());  // ... and fits the surface much better
}

TEST(NonrigidIcp, NoMatchesIntoAHole) {
  // scan: flat grid with a round hole; template: the same grid, lifted a little
  const auto scan = grid_mesh(30, 30, -1, 1, -1, 1, [](double, double) { return 0.0; },
                              [](double x, double y) { return x * x + y * y > 0.3 * 0.3; });
  const auto tmpl = grid_mesh(20, 20, -1, 1, -1, 1, [](double, double) { return 0.02; });
  RayScene scene(scan.V, scan.F);
  Landmarks lm;
  lm.face.resize(0);
  lm.bary.resize(0, 3);
  lm.target.resize(0, 3);
  NonrigidIcpOptions o;
  o.max_distance = 0.1;
  const NonrigidIcpResult r = run(scene, tmpl.V, tmpl.F, lm, o);
  for (Eigen::Index i = 0; i < tmpl.V.rows(); ++i) {
    const double rad = tmpl.V.row(i).head<2>().norm();
    if (rad < 0.25) EXPECT_EQ(r.weights[i], 0.0) << "vertex " << i << " over the hole got a match";
    if (rad > 0.45 && tmpl.V.row(i).head<2>().cwiseAbs().maxCoeff() < 0.9) EXPECT_GT(r.weights[i], 0.0);
  }
  // the vertices over the hole follow their neighbours down onto the plane, without sliding
  EXPECT_LT(r.vertices.col(2).cwiseAbs().maxCoeff(), 2e-3);
  EXPECT_LT((r.vertices.leftCols(2) - tmpl.V.leftCols(2)).cwiseAbs().maxCoeff(), 2e-3);
}

TEST(NonrigidIcp, BadInputIsReported) {
  const auto m = icosphere(1.0, 1);
  RayScene scene(m.V, m.F);
  const Landmarks lm = vertex_landmarks(m.V, m.F, m.V, 6);
  NonrigidIcpOptions o;
  o.stiffness.clear();
  EXPECT_THROW(run(scene, m.V, m.F, lm, o), InvalidInput);
  o = NonrigidIcpOptions();
  Faces bad = m.F;
  bad(3, 1) = 999;
  EXPECT_THROW(run(scene, m.V, bad, lm, o), InvalidInput);
  Points nan = m.V;
  nan(2, 0) = std::nan("");
  EXPECT_THROW(run(scene, nan, m.F, lm, o), InvalidInput);
}
