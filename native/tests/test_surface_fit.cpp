// Closed-form cases of the smooth surface fit (surface_fit.hpp).
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <set>

#include <omp.h>

#include "bodymodel/blas_threads.hpp"
#include "bodymodel/errors.hpp"
#include "bodymodel/pca.hpp"
#include "bodymodel/surface_fit.hpp"
#include "mesh_fixtures.hpp"

using namespace bodymodel;
using bodymodel::testing::icosphere;

namespace {

struct Landmarks {
  Eigen::VectorXi face;
  Points bary, target;
};

// Landmarks at every `step`-th template vertex; targets = the same vertices of `target`.
Landmarks vertex_landmarks(const Points& V, const Faces& F, const Points& target, int step) {
  Landmarks lm;
  const Eigen::Index n = (V.rows() + step - 1) / step;
  Points P(n, 3), T(n, 3);
  for (Eigen::Index i = 0; i < n; ++i) {
    P.row(i) = V.row(i * step);
    T.row(i) = target.row(i * step);
  }
  bodymodel::testing::surface_points(V, F, P, lm.face, lm.bary);
  lm.target = T;
  return lm;
}

SurfaceFitResult run(const RayScene& scene, const Points& S, const Faces& F, const Landmarks& lm,
                     const SurfaceFitOptions& o = {}) {
  return fit_surface(scene, S, F, lm.face, lm.bary, lm.target, o);
}

// The faces of (V, F) whose centroid lies below height z: the mesh with a cap cut off.
Faces faces_below(const Points& V, const Faces& F, double z) {
  std::vector<int> keep;
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    if ((V(F(f, 0), 2) + V(F(f, 1), 2) + V(F(f, 2), 2)) / 3.0 < z) keep.push_back(static_cast<int>(f));
  Faces out(static_cast<Eigen::Index>(keep.size()), 3);
  for (size_t i = 0; i < keep.size(); ++i) out.row(static_cast<Eigen::Index>(i)) = F.row(keep[i]);
  return out;
}

// Largest |radius - r| over the rows of V (distance to the sphere of radius r at the origin).
double off_sphere(const Points& V, double r) { return (V.rowwise().norm().array() - r).abs().maxCoeff(); }

}  // namespace

TEST(SurfaceFit, TemplateOnItselfStaysInPlace) {
  const auto m = icosphere(100.0, 3);
  RayScene scene(m.V, m.F);
  const Landmarks lm = vertex_landmarks(m.V, m.F, m.V, 37);
  const SurfaceFitResult r = run(scene, m.V, m.F, lm);
  EXPECT_LT((r.vertices - m.V).rowwise().norm().maxCoeff(), 1e-6 * 200.0);
  EXPECT_GT(r.matched_fraction, 0.99);
  EXPECT_GT(r.reverse_matched_fraction, 0.99);
  EXPECT_EQ(r.steps, 14);  // 7 stages x 2 steps by default
}

TEST(SurfaceFit, AScanSurfaceMadeOnceGivesTheSameFitAndOneOfAnotherScanIsRefused) {
  // The coarse and the detailed level share the scan's surface (scan_surface, made once): the fit
  // must be the one that makes its own, to the last bit; a surface of another scan must not be used.
  const auto t = icosphere(100.0, 3);
  auto s = icosphere(104.0, 4);
  s.V.col(2) *= 1.1;  // an ellipsoid: the fit moves every vertex
  RayScene scene(s.V, s.F);
  const Landmarks lm = vertex_landmarks(t.V, t.F, t.V * 1.04, 41);
  const ScanSurface surface = scan_surface(scene);
  EXPECT_EQ(surface.faces.rows(), s.F.rows());
  EXPECT_EQ(surface.z_order.size(), static_cast<size_t>(s.V.rows()));  // a closed sphere: every vertex
  const SurfaceFitResult own = run(scene, t.V, t.F, lm);
  const SurfaceFitResult given = fit_surface(scene, surface, t.V, t.F, lm.face, lm.bary, lm.target);
  EXPECT_GT((own.vertices - t.V).rowwise().norm().maxCoeff(), 1.0);
  EXPECT_EQ((own.vertices - given.vertices).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ(own.matched_fraction, given.matched_fraction);
  const auto other = icosphere(104.0, 3);
  RayScene other_scene(other.V, other.F);
  EXPECT_THROW(fit_surface(other_scene, surface, t.V, t.F, lm.face, lm.bary, lm.target), InvalidInput);
}

TEST(SurfaceFit, ReachesAScaledSurfaceAndFollowsAnAffineMap) {
  // The template is a sphere of radius 100, the scan one of 108 (an affine map, which the
  // thin-plate energy does not penalise): from the plain template the fit must land on the scan.
  const auto t = icosphere(100.0, 3);
  const auto s = icosphere(108.0, 4);
  RayScene scene(s.V, s.F);
  const Points target = t.V * 1.08;
  const Landmarks lm = vertex_landmarks(t.V, t.F, target, 53);
  const SurfaceFitResult r = run(scene, t.V, t.F, lm);
  // on the (finer, inscribed-polygon) scan surface: within its chord error of the true sphere
  EXPECT_LT(off_sphere(r.vertices, 108.0), 0.6);
  // and where the scaling puts each vertex (no tangential drift): within 1% of the radius
  EXPECT_LT((r.vertices - target).rowwise().norm().maxCoeff(), 1.1);
}

TEST(SurfaceFit, IgnoresScanNoiseThatWouldPitTheSurface) {
  // The scan is the sphere with per-vertex radial noise of 2 (2% of the radius); the fit of a
  // smooth template must follow the sphere, not the noise: its roughness (the spread of its radii)
  // stays well below that of the template's closest points on the scan (what a pure data fit gives).
  const auto t = icosphere(100.0, 3);
  auto s = icosphere(100.0, 4);
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 2.0);
  for (Eigen::Index i = 0; i < s.V.rows(); ++i) s.V.row(i) *= (100.0 + noise(rng)) / 100.0;
  RayScene scene(s.V, s.F);
  const Landmarks lm = vertex_landmarks(t.V, t.F, t.V, 61);
  const SurfaceFitResult r = run(scene, t.V, t.F, lm);
  auto spread_of = [](const Points& V) {
    const Eigen::ArrayXd radii = V.rowwise().norm().array();
    return std::sqrt((radii - radii.mean()).square().mean());
  };
  const ClosestHits c = scene.closest_points(t.V);
  const double data_spread = spread_of(c.points), fit_spread = spread_of(r.vertices);
  EXPECT_GT(data_spread, 1.0);
  EXPECT_LT(fit_spread, 0.6 * data_spread);
  EXPECT_LT(std::abs(r.vertices.rowwise().norm().mean() - 100.0), 1.0);
}

TEST(SurfaceFit, DoesNotMatchIntoAHolesRim) {
  // Remove a cap of the scan: template vertices over the hole get no data (weight 0) and are
  // carried by the smoothness, not dragged onto the rim.
  const auto t = icosphere(100.0, 3);
  const auto full = icosphere(100.0, 4);
  const Faces F = faces_below(full.V, full.F, 70.0);
  RayScene scene(full.V, F);
  const Landmarks lm = vertex_landmarks(t.V, t.F, t.V, 41);
  const SurfaceFitResult r = run(scene, t.V, t.F, lm);
  int over_hole = 0;
  for (Eigen::Index i = 0; i < t.V.rows(); ++i)
    if (t.V(i, 2) > 85.0) {
      ++over_hole;
      EXPECT_EQ(r.weights[i], 0.0) << "vertex " << i;
    }
  EXPECT_GT(over_hole, 5);
  EXPECT_LT(off_sphere(r.vertices, 100.0), 1.5);  // the cap keeps its shape
}

TEST(SurfaceFit, RejectsBadSchedulesAndInputs) {
  const auto m = icosphere(1.0, 2);
  RayScene scene(m.V, m.F);
  const Landmarks lm = vertex_landmarks(m.V, m.F, m.V, 17);
  SurfaceFitOptions o;
  o.smoothing = {};
  EXPECT_THROW(run(scene, m.V, m.F, lm, o), InvalidInput);
  o.smoothing = {0.01, 0.05};
  EXPECT_THROW(run(scene, m.V, m.F, lm, o), InvalidInput);
  o = SurfaceFitOptions();
  o.max_distance = {0.1, 0.1};  // neither one nor one per stage
  EXPECT_THROW(run(scene, m.V, m.F, lm, o), InvalidInput);
  o = SurfaceFitOptions();
  o.normal_scale = {0.01, 0.01};  // neither none, one, nor one per stage
  EXPECT_THROW(run(scene, m.V, m.F, lm, o), InvalidInput);
  o.normal_scale = {0.0};
  EXPECT_THROW(run(scene, m.V, m.F, lm, o), InvalidInput);
  o = SurfaceFitOptions();
  o.normal_weight = -1.0;
  EXPECT_THROW(run(scene, m.V, m.F, lm, o), InvalidInput);
  Points bad = m.V;
  bad(3, 1) = std::nan("");
  EXPECT_THROW(fit_surface(scene, bad, m.F, lm.face, lm.bary, lm.target, SurfaceFitOptions()), InvalidInput);
  Faces badf = m.F;
  badf(0, 0) = static_cast<int>(m.V.rows());
  EXPECT_THROW(fit_surface(scene, m.V, badf, lm.face, lm.bary, lm.target, SurfaceFitOptions()), InvalidInput);
}

TEST(SurfaceFit, ReachesABumpTheSmoothStagesLeaveOut) {
  // The scan is the sphere with a bump (height 12, sigma 25 on a radius of 100), landmarks on the
  // scan every 97th vertex: the smooth stages follow the bump only in part, so the detailed ones
  // find its top a few units off. One match bound for all stages (the default, 0.016 of the
  // diagonal: 5.5) matches it there and the fit climbs it; a bound that shrinks with the smoothing
  // (to 0.004 of the diagonal, 1.4) leaves its top unmatched and the fit below it.
  const auto t = icosphere(100.0, 4);
  auto s = icosphere(100.0, 5);
  const Eigen::RowVector3d top(0.0, 0.0, 1.0);
  auto bump = [&](const Eigen::RowVector3d& u) {
    const double g = 100.0 * std::acos(std::clamp(u.dot(top), -1.0, 1.0));  // arc length from the top
    return 12.0 * std::exp(-0.5 * g * g / (25.0 * 25.0));
  };
  for (Eigen::Index i = 0; i < s.V.rows(); ++i) {
    const Eigen::RowVector3d u = s.V.row(i).normalized();
    s.V.row(i) = u * (100.0 + bump(u));
  }
  RayScene scene(s.V, s.F);
  Points on_scan = t.V;  // the landmarks' targets: where the template's vertices lie on the scan
  for (Eigen::Index i = 0; i < t.V.rows(); ++i) {
    const Eigen::RowVector3d u = t.V.row(i).normalized();
    on_scan.row(i) = u * (100.0 + bump(u));
  }
  const Landmarks lm = vertex_landmarks(t.V, t.F, on_scan, 97);
  Eigen::Index apex = 0;
  t.V.col(2).maxCoeff(&apex);
  const SurfaceFitResult fit = run(scene, t.V, t.F, lm);
  EXPECT_GT(fit.weights[apex], 0.0);
  EXPECT_NEAR(fit.vertices.row(apex).norm(), 112.0, 3.0);
  SurfaceFitOptions shrinking;
  shrinking.max_distance = {0.021, 0.016, 0.0105, 0.008, 0.0063, 0.005, 0.004};
  const SurfaceFitResult shrunk = run(scene, t.V, t.F, lm, shrinking);
  EXPECT_EQ(shrunk.weights[apex], 0.0);
  EXPECT_LT(shrunk.vertices.row(apex).norm(), fit.vertices.row(apex).norm() - 2.0) << shrunk.vertices.row(apex).norm();
}

TEST(SurfaceFit, AVertexNoFaceUsesKeepsItsPlace) {
  // A template with an unreferenced vertex (a face removed, the vertex kept) is still a well-posed
  // fit: the vertex stays where it starts, the rest fits as before.
  const auto m = icosphere(100.0, 3);
  Points V(m.V.rows() + 1, 3);
  V.topRows(m.V.rows()) = m.V;
  V.row(m.V.rows()) << 500.0, 0.0, 0.0;
  RayScene scene(m.V, m.F);
  const Landmarks lm = vertex_landmarks(m.V, m.F, m.V, 37);
  const SurfaceFitResult r = run(scene, V, m.F, lm);
  EXPECT_LT((r.vertices.row(m.V.rows()) - V.row(m.V.rows())).norm(), 1e-6);
  EXPECT_LT((r.vertices.topRows(m.V.rows()) - m.V).rowwise().norm().maxCoeff(), 1e-3);
}

TEST(SurfaceFit, ASmallPieceNoLandmarkIsOnKeepsItsPlace) {
  // A template used as it is, with a scan's islands: a few small triangles apart from the body, no
  // landmark on them, nothing of the scan near them. Held by nothing but the weak pull, their
  // system could not be factorised; they keep their place and the body fits as before.
  const auto t = icosphere(100.0, 3);
  const auto s = icosphere(108.0, 4);
  RayScene scene(s.V, s.F);
  const Eigen::Index n = t.V.rows();
  Points V(n + 4, 3);
  V.topRows(n) = t.V;
  V.bottomRows(4) << 400.0, 0.0, 0.0, 400.5, 0.0, 0.0, 400.0, 0.5, 0.0, 400.0, 0.0, 0.5;
  Faces F(t.F.rows() + 3, 3);
  F.topRows(t.F.rows()) = t.F;
  const int a = static_cast<int>(n);
  F.bottomRows(3) << a, a + 1, a + 2, a, a + 2, a + 3, a, a + 3, a + 1;
  const Landmarks lm = vertex_landmarks(t.V, t.F, t.V * 1.08, 53);
  const SurfaceFitResult r = run(scene, V, F, lm);
  EXPECT_LT((r.vertices.bottomRows(4) - V.bottomRows(4)).rowwise().norm().maxCoeff(), 1e-3);
  EXPECT_LT(off_sphere(r.vertices.topRows(n), 108.0), 0.6);
}

TEST(SurfaceFit, FacesTouchingBoundaryAreTheRimsRing) {
  // A closed sphere has no rim. With a cap removed, exactly the faces that use a vertex of the
  // hole's boundary edges are flagged; an edge shared by three faces is not a boundary edge.
  const auto full = icosphere(1.0, 3);
  for (auto f : faces_touching_boundary(full.F)) EXPECT_EQ(f, 0);
  const Faces F = faces_below(full.V, full.F, 0.6);
  // the rim's vertices, by brute force: an edge used by one face
  std::map<std::pair<int, int>, int> uses;
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int c = 0; c < 3; ++c) {
      const int a = F(f, c), b = F(f, (c + 1) % 3);
      ++uses[{std::min(a, b), std::max(a, b)}];
    }
  std::set<int> rim;
  for (const auto& [e, n] : uses)
    if (n == 1) rim.insert({e.first, e.second});
  ASSERT_GT(rim.size(), 5u);
  const auto flag = faces_touching_boundary(F);
  ASSERT_EQ(flag.size(), static_cast<size_t>(F.rows()));
  int flagged = 0;
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    const bool touches = rim.count(F(f, 0)) || rim.count(F(f, 1)) || rim.count(F(f, 2));
    EXPECT_EQ(flag[static_cast<size_t>(f)] != 0, touches) << "face " << f;
    flagged += touches;
  }
  EXPECT_LT(flagged, F.rows() / 2);
  // three faces on one edge (0, 1): not a rim; the lone edges of the extra faces are
  Faces T(3, 3);
  T << 0, 1, 2, 1, 0, 3, 0, 1, 4;
  const auto t = faces_touching_boundary(T);
  EXPECT_EQ(t.size(), 3u);
  for (auto v : t) EXPECT_EQ(v, 1);  // each uses vertex 2, 3 or 4, which lie on lone edges
}

TEST(SurfaceFit, RunsItsBlasCallsInItsOwnThreadAndThePcaOnEveryCore) {
  // blas_threads.hpp: concurrent fits (register --jobs) must not queue for OpenBLAS's one pool.
  if (blas_threads() == 0) GTEST_SKIP() << "this build's BLAS is not OpenBLAS (no thread pool to set)";
  set_blas_threads(2);  // as a caller before may have left it, whatever the core count
  const auto m = icosphere(100.0, 2);
  RayScene scene(m.V, m.F);
  run(scene, m.V, m.F, vertex_landmarks(m.V, m.F, m.V, 37));
  EXPECT_EQ(blas_threads(), 1);
  RowMatrix X = RowMatrix::Random(20, 30);
  pca_fit(X, 3);
  EXPECT_EQ(blas_threads(), omp_get_max_threads());
}
