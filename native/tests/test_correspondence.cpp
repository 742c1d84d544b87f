// correspond() on closed-form cases: sphere in a bigger sphere (radial hits), parallel plates
// (robust rejection of a wrong-facing hit), a plane with a hole (fallback and harmonic fill).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "bodymodel/correspondence.hpp"
#include "bodymodel/errors.hpp"
#include "mesh_fixtures.hpp"

using namespace bodymodel;
using bodymodel::testing::flipped;
using bodymodel::testing::grid_mesh;
using bodymodel::testing::icosphere;
using bodymodel::testing::TestMesh;

namespace {
constexpr std::uint8_t HIT = 0, FALLBACK = 1, FILLED = 2, KEPT = 3;

int count(const Correspondence& c, std::uint8_t s) { return static_cast<int>((c.status.array() == s).count()); }

void expect_valid(const Correspondence& c) {
  for (Eigen::Index i = 0; i < c.status.size(); ++i) {
    EXPECT_GE(c.confidence[i], 0.0);
    EXPECT_LE(c.confidence[i], 1.0);
    if (c.status[i] == FILLED || c.status[i] == KEPT) {
      EXPECT_EQ(c.confidence[i], 0.0);
      EXPECT_TRUE(std::isnan(c.distance[i]));
    } else {
      EXPECT_FALSE(std::isnan(c.distance[i]));
    }
  }
}

// Merge two meshes into one (vertex indices of b shifted).
TestMesh merge(const TestMesh& a, const TestMesh& b) {
  TestMesh m;
  m.V.resize(a.V.rows() + b.V.rows(), 3);
  m.V << a.V, b.V;
  m.F.resize(a.F.rows() + b.F.rows(), 3);
  m.F << a.F, (b.F.array() + static_cast<int>(a.V.rows())).matrix();
  return m;
}
}  // namespace

TEST(Correspondence, SphereInsideBiggerSphereHitsRadially) {
  const auto tmpl = icosphere(1.0, 3);
  const auto scan = icosphere(1.25, 4);
  RayScene scene(scan.V, scan.F);
  for (const auto mode : {CorrespondenceMode::Paper, CorrespondenceMode::Robust}) {
    CorrespondenceOptions o;
    o.mode = mode;
    o.max_distance = 0.5;
    const Correspondence c = correspond(scene, tmpl.V, tmpl.F, o);
    expect_valid(c);
    ASSERT_EQ(count(c, HIT), tmpl.V.rows());  // hole-less: every vertex hits
    double inr = 1.25;
    for (Eigen::Index f = 0; f < scan.F.rows(); ++f)
      inr = std::min(inr, scene.face_normals().row(f).dot(scan.V.row(scan.F(f, 0))));
    for (Eigen::Index i = 0; i < tmpl.V.rows(); ++i) {
      const Eigen::RowVector3d p = c.positions.row(i), n = c.normals.row(i), w = tmpl.V.row(i);
      EXPECT_NEAR(n.norm(), 1.0, 1e-12);
      EXPECT_GT(n.dot(w.normalized()), 0.999);  // mean-of-face normals is near radial
      // On the line through w along n, at signed distance distance[i], and on the scan polyhedron.
      EXPECT_LT((p - (w + c.distance[i] * n)).norm(), 1e-12);
      EXPECT_LE(p.norm(), 1.25 * (1 + 1e-12));
      EXPECT_GE(p.norm(), inr * (1 - 1e-12));
      EXPECT_GE(c.distance[i], inr - 1.0 - 1e-12);
      EXPECT_LE(c.distance[i], 0.25 + 1e-12);
      EXPECT_GT(c.confidence[i], 0.5);
    }
  }
}

TEST(Correspondence, SphereIsExactForExactlyRadialNormals) {
  // The 12 icosahedron vertices have exactly radial mean normals (5-fold symmetry), so their hits
  // on a concentric icosahedron of radius 1.5 are its vertices, at distance exactly 0.5.
  const auto tmpl = icosphere(1.0, 0);
  const auto scan = icosphere(1.5, 0);
  RayScene scene(scan.V, scan.F);
  CorrespondenceOptions o;
  o.max_distance = 1.0;
  const Correspondence c = correspond(scene, tmpl.V, tmpl.F, o);
  // Rays aimed exactly at vertices may slip through in float32; whatever hits must be exact.
  for (Eigen::Index i = 0; i < 12; ++i) {
    if (c.status[i] != HIT) continue;
    EXPECT_NEAR(c.distance[i], 0.5, 1e-9);
    EXPECT_LT((c.positions.row(i) - scan.V.row(i)).norm(), 1e-9);
  }
  EXPECT_GE(count(c, HIT) + count(c, FALLBACK), 12);
}

TEST(Correspondence, RobustRejectsWrongFacingHitPaperTakesIt) {
  // Template plane z = 0 (normals +z). Scan: plate A at z = +0.05 facing -z (the back of a nearby
  // part, e.g. the inside of an arm) and plate B at z = -0.1 facing +z (the true surface).
  auto flat = [](double z) { return [z](double, double) { return z; }; };
  const auto tmpl = grid_mesh(8, 8, 0, 1, 0, 1, flat(0.0));
  auto a = grid_mesh(6, 6, -0.5, 1.5, -0.5, 1.5, flat(0.05));
  a.F = flipped(a.F);
  const auto b = grid_mesh(7, 7, -0.5, 1.5, -0.5, 1.5, flat(-0.1));
  const auto scan = merge(a, b);
  RayScene scene(scan.V, scan.F);

  CorrespondenceOptions paper;
  paper.mode = CorrespondenceMode::Paper;
  const Correspondence cp = correspond(scene, tmpl.V, tmpl.F, paper);
  CorrespondenceOptions robust;
  robust.max_distance = 0.2;
  const Correspondence cr = correspond(scene, tmpl.V, tmpl.F, robust);
  expect_valid(cp);
  expect_valid(cr);
  for (Eigen::Index i = 0; i < tmpl.V.rows(); ++i) {
    EXPECT_EQ(cp.status[i], HIT);
    EXPECT_NEAR(cp.positions(i, 2), 0.05, 1e-12);  // paper: nearest, the wrong side
    EXPECT_NEAR(cp.distance[i], 0.05, 1e-12);
    EXPECT_EQ(cr.status[i], HIT);
    EXPECT_NEAR(cr.positions(i, 2), -0.1, 1e-12);  // robust: the compatible one behind
    EXPECT_NEAR(cr.distance[i], -0.1, 1e-12);
    EXPECT_NEAR(cr.positions(i, 0), tmpl.V(i, 0), 1e-12);
  }
  // Only the wrong-facing plate: no hit, no compatible closest point, nothing to fill from -> KEPT.
  RayScene only_a(a.V, a.F);
  const Correspondence ck = correspond(only_a, tmpl.V, tmpl.F, robust);
  expect_valid(ck);
  EXPECT_EQ(count(ck, KEPT), tmpl.V.rows());
  EXPECT_EQ((ck.positions - tmpl.V).norm(), 0.0);
  // Beyond max_distance the true plate is not taken either.
  robust.max_distance = 0.08;
  const Correspondence cb = correspond(scene, tmpl.V, tmpl.F, robust);
  EXPECT_EQ(count(cb, HIT) + count(cb, FALLBACK), 0);
}

TEST(Correspondence, FallbackToClosestCompatiblePointPastTheEdge) {
  auto flat = [](double z) { return [z](double, double) { return z; }; };
  // Template x in [-0.2, 1]; the scan (z = 0.05, facing +z) only covers x in [0, 1.2].
  const auto tmpl = grid_mesh(12, 4, -0.2, 1.0, 0, 1, flat(0.0));
  const auto scan = grid_mesh(10, 10, 0.0, 1.2, -0.5, 1.5, flat(0.05));
  RayScene scene(scan.V, scan.F);
  CorrespondenceOptions o;
  o.max_distance = 0.3;
  o.fill = false;
  // The cone test (default 30 deg) rejects these mostly-tangential offsets: without it they fall back.
  const Correspondence cone = correspond(scene, tmpl.V, tmpl.F, o);
  for (Eigen::Index i = 0; i < tmpl.V.rows(); ++i) {
    const double x = tmpl.V(i, 0);
    if (x < -0.0287) EXPECT_EQ(cone.status[i], KEPT) << "x " << x;  // atan(|x| / 0.05) > 30 deg
  }
  o.fallback_cone_deg = -1.0;
  const Correspondence c = correspond(scene, tmpl.V, tmpl.F, o);
  expect_valid(c);
  double hit_conf = 1.0;
  for (Eigen::Index i = 0; i < tmpl.V.rows(); ++i) {
    const double x = tmpl.V(i, 0);
    if (x < -1e-9) {
      ASSERT_EQ(c.status[i], FALLBACK) << "vertex " << i << " x " << x;
      EXPECT_NEAR(c.positions(i, 0), 0.0, 1e-12);
      EXPECT_NEAR(c.positions(i, 1), tmpl.V(i, 1), 1e-12);
      EXPECT_NEAR(c.positions(i, 2), 0.05, 1e-12);
      EXPECT_NEAR(c.distance[i], std::hypot(x, 0.05), 1e-12);
      EXPECT_LT(c.confidence[i], 0.5 + 1e-12);
    } else if (x > 1e-9) {
      ASSERT_EQ(c.status[i], HIT);
      hit_conf = std::min(hit_conf, c.confidence[i]);
    }
  }
  EXPECT_GT(hit_conf, 0.9);
  // Without fallback the same vertices are KEPT.
  o.fallback_closest = false;
  const Correspondence k = correspond(scene, tmpl.V, tmpl.F, o);
  for (Eigen::Index i = 0; i < tmpl.V.rows(); ++i)
    if (tmpl.V(i, 0) < -1e-9) EXPECT_EQ(k.status[i], KEPT);
}

TEST(Correspondence, HoleIsFilledSmoothly) {
  // Scan: tilted plane z = 0.1 + 0.05 x - 0.03 y with a round hole; the template plane z = 0.
  // The displacement (0, 0, h(x,y)) is linear, and a linear field is harmonic for the uniform
  // Laplacian of a regular grid, so the fill must reproduce the plane exactly.
  auto h = [](double x, double y) { return 0.1 + 0.05 * x - 0.03 * y; };
  auto outside_hole = [](double x, double y) { return std::hypot(x - 0.5, y - 0.5) > 0.22; };
  const auto scan = grid_mesh(40, 40, -0.2, 1.2, -0.2, 1.2, h, outside_hole);
  const auto tmpl = grid_mesh(20, 20, 0, 1, 0, 1, [](double, double) { return 0.0; });
  RayScene scene(scan.V, scan.F);
  CorrespondenceOptions o;
  o.max_distance = 0.25;
  o.fallback_closest = false;
  const Correspondence c = correspond(scene, tmpl.V, tmpl.F, o);
  expect_valid(c);
  int filled = 0;
  for (Eigen::Index i = 0; i < tmpl.V.rows(); ++i) {
    const double x = tmpl.V(i, 0), y = tmpl.V(i, 1);
    const double r = std::hypot(x - 0.5, y - 0.5);
    if (r < 0.18) {
      ASSERT_EQ(c.status[i], FILLED) << "vertex " << i;
      ++filled;
    }
    if (r > 0.26) {
      ASSERT_EQ(c.status[i], HIT) << "vertex " << i;
    }
    EXPECT_NEAR(c.positions(i, 2), h(x, y), 1e-9) << "vertex " << i << " status " << int(c.status[i]);
    EXPECT_NEAR(c.positions(i, 0), x, 1e-9);
  }
  EXPECT_GT(filled, 10);
  // With the fallback on, the rim vertices may snap to the hole's edge; the interior is still filled.
  o.fallback_closest = true;
  o.max_distance = 0.15;  // the hole centre is farther than this from the rim
  const Correspondence cf = correspond(scene, tmpl.V, tmpl.F, o);
  expect_valid(cf);
  EXPECT_GT(count(cf, FALLBACK), 0);
  EXPECT_GT(count(cf, FILLED), 0);
  for (Eigen::Index i = 0; i < tmpl.V.rows(); ++i)
    EXPECT_NEAR(cf.positions(i, 2), h(tmpl.V(i, 0), tmpl.V(i, 1)), 0.02);
  // Without fill, the hole stays KEPT at the warped positions.
  o.fill = false;
  o.fallback_closest = false;
  o.max_distance = 0.25;
  const Correspondence cn = correspond(scene, tmpl.V, tmpl.F, o);
  EXPECT_EQ(count(cn, FILLED), 0);
  EXPECT_EQ(count(cn, KEPT), filled + (count(c, FILLED) - filled));
}

TEST(Correspondence, ComponentWithoutMatchesIsKept) {
  auto flat = [](double z) { return [z](double, double) { return z; }; };
  const auto near = grid_mesh(4, 4, 0, 1, 0, 1, flat(0.0));
  const auto far = grid_mesh(2, 2, 5, 6, 5, 6, flat(0.0));
  const auto tmpl = merge(near, far);
  const auto scan = grid_mesh(6, 6, -0.5, 1.5, -0.5, 1.5, flat(0.05));
  RayScene scene(scan.V, scan.F);
  CorrespondenceOptions o;
  o.max_distance = 0.2;
  const Correspondence c = correspond(scene, tmpl.V, tmpl.F, o);
  expect_valid(c);
  for (Eigen::Index i = 0; i < tmpl.V.rows(); ++i) {
    if (i < near.V.rows()) EXPECT_EQ(c.status[i], HIT);
    else {
      EXPECT_EQ(c.status[i], KEPT);
      EXPECT_EQ((c.positions.row(i) - tmpl.V.row(i)).norm(), 0.0);
    }
  }
}

TEST(Correspondence, AutoMaxDistanceAndThreads) {
  const auto tmpl = icosphere(1.0, 2);
  const auto scan = icosphere(1.02, 3);
  RayScene scene(scan.V, scan.F);
  CorrespondenceOptions o;  // auto: 0.01 x diag ~= 0.033 (the icosphere's box is ~[-0.95,0.95]^3)
  const Correspondence c1 = correspond(scene, tmpl.V, tmpl.F, o);
  const double diag = (tmpl.V.colwise().maxCoeff() - tmpl.V.colwise().minCoeff()).norm();
  EXPECT_NEAR(c1.max_distance, kAutoDistanceFraction * diag, 1e-15);
  EXPECT_EQ(kAutoDistanceFraction, 0.01);
  EXPECT_EQ(count(c1, HIT), tmpl.V.rows());
  o.threads = 1;
  const Correspondence c2 = correspond(scene, tmpl.V, tmpl.F, o);
  EXPECT_EQ((c1.positions - c2.positions).norm(), 0.0);
  // A smaller scan sphere farther than the auto bound: nothing matched, everything KEPT.
  const auto small = icosphere(0.8, 3);
  RayScene s2(small.V, small.F);
  const Correspondence c3 = correspond(s2, tmpl.V, tmpl.F, CorrespondenceOptions{});
  EXPECT_EQ(count(c3, KEPT), tmpl.V.rows());
}

TEST(Correspondence, AngleWeightingAndInvalidInput) {
  const auto tmpl = icosphere(1.0, 2);
  const auto scan = icosphere(1.1, 3);
  RayScene scene(scan.V, scan.F);
  CorrespondenceOptions o;
  o.normal_weighting = NormalWeighting::Angle;
  o.max_distance = 0.3;
  EXPECT_EQ(count(correspond(scene, tmpl.V, tmpl.F, o), HIT), tmpl.V.rows());

  Faces F = tmpl.F;
  F(3, 2) = static_cast<int>(tmpl.V.rows());
  EXPECT_THROW(correspond(scene, tmpl.V, F, o), InvalidInput);
  Points W = tmpl.V;
  W(2, 1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(correspond(scene, W, tmpl.F, o), InvalidInput);
  EXPECT_THROW(correspond(scene, Points(0, 3), tmpl.F, o), InvalidInput);
  o.max_distance = -1;
  EXPECT_THROW(correspond(scene, tmpl.V, tmpl.F, o), InvalidInput);
  o.max_distance = 0.1;
  o.max_normal_angle_deg = 200;
  EXPECT_THROW(correspond(scene, tmpl.V, tmpl.F, o), InvalidInput);
  EXPECT_THROW(parse_correspondence_mode("closest"), InvalidInput);
  EXPECT_THROW(parse_normal_weighting("area"), InvalidInput);
  EXPECT_EQ(parse_correspondence_mode("paper"), CorrespondenceMode::Paper);
}
