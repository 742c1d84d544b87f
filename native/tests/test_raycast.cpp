// RayScene on closed-form meshes: a box (exact distances) and an icosphere (exact distance to the
// polyhedron, and the sphere within the tessellation error); closest points against brute force.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <thread>
#include <vector>

#include "bodymodel/errors.hpp"
#include "bodymodel/raycast.hpp"
#include "mesh_fixtures.hpp"

using namespace bodymodel;
using bodymodel::testing::box_mesh;
using bodymodel::testing::icosphere;

namespace {

double signed_volume(const Points& V, const Faces& F) {
  double s = 0.0;
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    s += V.row(F(f, 0)).dot(V.row(F(f, 1)).cross(V.row(F(f, 2)))) / 6.0;
  return s;
}

// Distance from inside point o along unit d to the box [-h,h]^3 boundary, and the outward normal hit.
double box_exit(const Eigen::RowVector3d& o, const Eigen::RowVector3d& d, double h, Eigen::RowVector3d* n) {
  double best = std::numeric_limits<double>::infinity();
  for (int k = 0; k < 3; ++k) {
    if (d[k] == 0.0) continue;
    const double t = ((d[k] > 0 ? h : -h) - o[k]) / d[k];
    if (t < best) {
      best = t;
      n->setZero();
      (*n)[k] = d[k] > 0 ? 1.0 : -1.0;
    }
  }
  return best;
}

// Brute-force closest point over all faces.
double brute_closest(const Points& V, const Faces& F, const Eigen::RowVector3d& p, Eigen::RowVector3d* q) {
  double best = std::numeric_limits<double>::infinity();
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    const Eigen::RowVector3d c = closest_point_on_triangle(p, V.row(F(f, 0)), V.row(F(f, 1)), V.row(F(f, 2)));
    const double d = (c - p).norm();
    if (d < best) {
      best = d;
      *q = c;
    }
  }
  return best;
}

}  // namespace

TEST(RayScene, FixturesAreOutwardOriented) {
  const auto b = box_mesh(1.0);
  EXPECT_NEAR(signed_volume(b.V, b.F), 8.0, 1e-12);
  const auto s = icosphere(1.0, 2);
  EXPECT_GT(signed_volume(s.V, s.F), 4.0);
}

class BoxRays : public ::testing::TestWithParam<double> {};

TEST_P(BoxRays, ExactDistancesBothDirections) {
  const double h = GetParam();
  const auto box = box_mesh(h);
  RayScene scene(box.V, box.F);
  EXPECT_EQ(scene.n_vertices(), 8);
  EXPECT_EQ(scene.n_faces(), 12);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-0.6, 0.6);
  const int k = 200;
  Points O(k, 3), D(k, 3);
  for (int i = 0; i < k; ++i) {
    O.row(i) << u(rng) * h, u(rng) * h, u(rng) * h;
    D.row(i) << u(rng), u(rng), u(rng);
    D.row(i) *= 3.0;  // directions need not be unit
  }
  const LineHits hits = scene.intersect_lines(O, D);
  for (int i = 0; i < k; ++i) {
    const Eigen::RowVector3d d = D.row(i).normalized(), o = O.row(i);
    Eigen::RowVector3d nf, nb;
    const double tf = box_exit(o, d, h, &nf), tb = box_exit(o, -d, h, &nb);
    const double t = tf <= tb ? tf : -tb;
    const Eigen::RowVector3d n = tf <= tb ? nf : nb;
    ASSERT_TRUE(hits.hit[i]) << "ray " << i;
    EXPECT_NEAR(hits.t[i], t, 1e-12 * h) << "ray " << i;
    EXPECT_LT((hits.points.row(i) - (o + t * d)).norm(), 1e-12 * h);
    EXPECT_LT((hits.normals.row(i) - n).norm(), 1e-12);
    const Eigen::RowVector3d fn = scene.face_normals().row(hits.face[i]);
    EXPECT_LT((fn - n).norm(), 1e-12);
  }
}

INSTANTIATE_TEST_SUITE_P(Scales, BoxRays, ::testing::Values(1.0, 1e-3, 1e3));

TEST(RayScene, BackwardHitIsNegativeAndMaxDistanceBounds) {
  const auto box = box_mesh(1.0);
  RayScene scene(box.V, box.F);
  Points O(4, 3), D(4, 3);
  O << 0.1, 0.2, 0.4,   // face x=+1 at 0.9 ahead, x=-1 at 1.1 behind
      3.0, 0.3, 0.1,    // outside, pointing away: the box is behind at t = -2
      3.0, 0.3, 0.1,    // same line, bounded by 1.5: miss
      3.0, 3.0, 0.1;    // line that never meets the box
  D << 1, 0, 0, 1, 0, 0, 1, 0, 0, 0, 0, 1;
  const LineHits a = scene.intersect_lines(O.topRows(2), D.topRows(2));
  EXPECT_NEAR(a.t[0], 0.9, 1e-12);
  EXPECT_NEAR(a.t[1], -2.0, 1e-12);
  EXPECT_NEAR(a.points(1, 0), 1.0, 1e-12);
  EXPECT_NEAR(a.normals(1, 0), 1.0, 1e-12);
  const LineHits b = scene.intersect_lines(O.bottomRows(2), D.bottomRows(2), 1.5);
  for (int i = 0; i < 2; ++i) {
    EXPECT_FALSE(b.hit[i]);
    EXPECT_EQ(b.face[i], -1);
    EXPECT_TRUE(std::isnan(b.t[i]));
    EXPECT_TRUE(std::isnan(b.points(i, 0)));
  }
  // Bound just above / below the distance.
  EXPECT_TRUE(scene.intersect_lines(O.row(0), D.row(0), 0.9000001).hit[0]);
  const LineHits c = scene.intersect_lines(O.row(0), D.row(0), 0.95);
  EXPECT_NEAR(c.t[0], 0.9, 1e-12);
  EXPECT_FALSE(scene.intersect_lines(O.row(1), D.row(1), 1.99).hit[0]);
}

TEST(RayScene, IcosphereFaceInteriorsExactAndWithinTessellation) {
  const double r = 2.5;
  const auto s = icosphere(r, 3);
  RayScene scene(s.V, s.F);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0.15, 0.7);
  const Eigen::Index m = s.F.rows();
  Points O(m, 3), D(m, 3);
  const Eigen::RowVector3d c0(0.05, -0.1, 0.08);  // off-centre origin inside
  for (Eigen::Index f = 0; f < m; ++f) {
    double a = u(rng), b = u(rng) * (1 - a);
    const Eigen::RowVector3d p = (1 - a - b) * s.V.row(s.F(f, 0)) + a * s.V.row(s.F(f, 1)) + b * s.V.row(s.F(f, 2));
    O.row(f) = c0;
    D.row(f) = (f % 2 ? 1.0 : -1.0) * (p - c0);  // half of them aim backwards
  }
  const LineHits h = scene.intersect_lines(O, D);
  // Tessellation error bound: inradius of the polyhedron >= r cos(max edge angle).
  double min_plane = r;
  for (Eigen::Index f = 0; f < m; ++f) min_plane = std::min(min_plane, scene.face_normals().row(f).dot(s.V.row(s.F(f, 0))));
  for (Eigen::Index f = 0; f < m; ++f) {
    ASSERT_TRUE(h.hit[f]) << "line " << f;
    const Eigen::RowVector3d d = D.row(f).normalized();
    const Eigen::RowVector3d n = scene.face_normals().row(f);
    const double t_face = n.dot(s.V.row(s.F(f, 0)) - c0) / n.dot(d);
    // The nearest of the two directions may be the opposite side; when it is the aimed face,
    // t must be the exact distance to that face's plane.
    if (h.face[f] == f) EXPECT_NEAR(h.t[f], t_face, 1e-12 * r);
    EXPECT_NEAR(std::abs(h.t[f]), (h.points.row(f) - c0).norm(), 1e-12 * r);
    const double rad = h.points.row(f).norm();
    EXPECT_LE(rad, r * (1 + 1e-12));
    EXPECT_GE(rad, min_plane * (1 - 1e-12));
    EXPECT_NEAR(h.normals.row(f).norm(), 1.0, 1e-12);
    EXPECT_GT(h.normals.row(f).dot(h.points.row(f)), 0.0);  // outward winding
  }
  // From the exact centre, both directions are near-symmetric; aim at each face and require that face.
  Points O2 = Points::Zero(m, 3);
  Points D2(m, 3);
  for (Eigen::Index f = 0; f < m; ++f)
    D2.row(f) = (0.2 * s.V.row(s.F(f, 0)) + 0.3 * s.V.row(s.F(f, 1)) + 0.5 * s.V.row(s.F(f, 2)));
  // Move the origin slightly towards the target so forward is strictly nearer.
  for (Eigen::Index f = 0; f < m; ++f) O2.row(f) = 0.2 * D2.row(f);
  const LineHits h2 = scene.intersect_lines(O2, D2);
  for (Eigen::Index f = 0; f < m; ++f) {
    ASSERT_TRUE(h2.hit[f]);
    ASSERT_EQ(h2.face[f], f);
    const Eigen::RowVector3d d = D2.row(f).normalized();
    const Eigen::RowVector3d n = scene.face_normals().row(f);
    EXPECT_NEAR(h2.t[f], n.dot(s.V.row(s.F(f, 0)) - O2.row(f)) / n.dot(d), 1e-12 * r);
    EXPECT_LT((h2.points.row(f) - D2.row(f)).norm(), 1e-12 * r);
  }
}

TEST(RayScene, ClosestPointsMatchBruteForce) {
  for (const double scale : {1.0, 1e-3, 1e3}) {
    const auto s = icosphere(scale, 2);
    const auto b = box_mesh(0.7 * scale);
    for (const auto* mesh : {&s, &b}) {
      RayScene scene(mesh->V, mesh->F);
      std::mt19937 rng(11);
      std::uniform_real_distribution<double> u(-1.6, 1.6);
      const int k = 300;
      Points P(k, 3);
      for (int i = 0; i < k; ++i) P.row(i) << u(rng) * scale, u(rng) * scale, u(rng) * scale;
      const ClosestHits c = scene.closest_points(P, std::numeric_limits<double>::infinity(), 2);
      for (int i = 0; i < k; ++i) {
        Eigen::RowVector3d q;
        const double d = brute_closest(mesh->V, mesh->F, P.row(i), &q);
        ASSERT_TRUE(c.found[i]);
        EXPECT_NEAR(c.distance[i], d, 1e-12 * scale) << "point " << i;
        EXPECT_NEAR((c.points.row(i) - P.row(i)).norm(), d, 1e-12 * scale);
        const Eigen::RowVector3d a = mesh->V.row(mesh->F(c.face[i], 0));
        EXPECT_NEAR(scene.face_normals().row(c.face[i]).dot(c.points.row(i) - a), 0.0, 1e-12 * scale);
        EXPECT_NEAR(c.normals.row(i).norm(), 1.0, 1e-12);
      }
      // Bounded: only points within the bound are found.
      const ClosestHits cb = scene.closest_points(P, 0.2 * scale);
      for (int i = 0; i < k; ++i) {
        Eigen::RowVector3d q;
        const double d = brute_closest(mesh->V, mesh->F, P.row(i), &q);
        if (d < 0.199 * scale) EXPECT_TRUE(cb.found[i]);
        if (d > 0.201 * scale) {
          EXPECT_FALSE(cb.found[i]);
          EXPECT_EQ(cb.face[i], -1);
          EXPECT_TRUE(std::isnan(cb.distance[i]));
        }
      }
    }
  }
}

TEST(RayScene, ClosestPointFilteredByNormal) {
  const auto box = box_mesh(1.0);
  RayScene scene(box.V, box.F);
  // Near the +x face; restricted to faces facing -x it must go to the x=-1 face.
  const Eigen::RowVector3d p(0.9, 0.1, 0.2);
  const ClosestPoint any = scene.closest_point(p, 10.0, Eigen::RowVector3d::Zero(), -2.0);
  ASSERT_TRUE(any.found);
  EXPECT_NEAR(any.distance, 0.1, 1e-12);
  const ClosestPoint minus_x = scene.closest_point(p, 10.0, Eigen::RowVector3d(-1, 0, 0), 0.9);
  ASSERT_TRUE(minus_x.found);
  EXPECT_NEAR(minus_x.distance, 1.9, 1e-12);
  EXPECT_NEAR(minus_x.point[0], -1.0, 1e-12);
  EXPECT_FALSE(scene.closest_point(p, 1.0, Eigen::RowVector3d(-1, 0, 0), 0.9).found);
}

TEST(RayScene, ThreadCountDoesNotChangeResults) {
  const auto s = icosphere(1.0, 3);
  RayScene scene(s.V, s.F);
  std::mt19937 rng(5);
  std::normal_distribution<double> g(0, 1);
  Points O(500, 3), D(500, 3);
  for (int i = 0; i < 500; ++i) {
    O.row(i) << 0.3 * g(rng), 0.3 * g(rng), 0.3 * g(rng);
    D.row(i) << g(rng), g(rng), g(rng);
  }
  const LineHits a = scene.intersect_lines(O, D, 10.0, 1), b = scene.intersect_lines(O, D, 10.0, 2);
  EXPECT_EQ(a.face, b.face);
  EXPECT_EQ(a.hit, b.hit);
  for (int i = 0; i < 500; ++i) {
    if (a.hit[i]) EXPECT_EQ(a.t[i], b.t[i]);
    else EXPECT_TRUE(std::isnan(a.t[i]) && std::isnan(b.t[i]));
  }
}

// A scene takes over the buffers of the last one destroyed on its thread (raycast.cpp, SceneBuffers):
// whatever came before (a larger scene, a smaller one, a degenerate face left behind), its answers
// are those of a scene built on a thread that never built one.
TEST(RayScene, AnswersDoNotDependOnTheScenesBuiltBefore) {
  std::mt19937 rng(11);
  std::normal_distribution<double> g(0, 1);
  Points O(400, 3), D(400, 3), P(400, 3);
  for (int i = 0; i < 400; ++i) {
    O.row(i) << 0.3 * g(rng), 0.3 * g(rng), 0.3 * g(rng);
    D.row(i) << g(rng), g(rng), g(rng);
    P.row(i) << 1.5 * g(rng), 1.5 * g(rng), 1.5 * g(rng);
  }
  struct Answers {
    Points normals, line_points, closest;
    std::vector<int> line_faces, closest_faces;
  };
  const auto answers = [&](const RayScene& scene) {
    const LineHits h = scene.intersect_lines(O, D, 10.0, 1);
    const ClosestHits c = scene.closest_points(P, 10.0, 1);
    return Answers{Points(scene.face_normals()), h.points, c.points,
                   std::vector<int>(h.face.data(), h.face.data() + h.face.size()),
                   std::vector<int>(c.face.data(), c.face.data() + c.face.size())};
  };
  const auto same = [](const Points& a, const Points& b) {  // bit for bit, NaN where NaN
    if (a.rows() != b.rows()) return false;
    for (Eigen::Index i = 0; i < a.size(); ++i) {
      const double x = a.data()[i], y = b.data()[i];
      if (!(x == y || (std::isnan(x) && std::isnan(y)))) return false;
    }
    return true;
  };
  const auto expect_same = [&](const Answers& a, const Answers& b) {
    EXPECT_TRUE(same(a.normals, b.normals));
    EXPECT_TRUE(same(a.line_points, b.line_points));
    EXPECT_TRUE(same(a.closest, b.closest));
    EXPECT_EQ(a.line_faces, b.line_faces);
    EXPECT_EQ(a.closest_faces, b.closest_faces);
  };
  auto sphere = icosphere(1.0, 3);
  sphere.F.row(7) << sphere.F(7, 0), sphere.F(7, 0), sphere.F(7, 1);  // a degenerate face: a zero normal
  const auto big = icosphere(1.2, 4), box = box_mesh(0.9);
  Answers fresh_sphere, fresh_box;
  std::thread([&] {  // a thread that has built no scene before
    fresh_sphere = answers(RayScene(sphere.V, sphere.F));
  }).join();
  std::thread([&] { fresh_box = answers(RayScene(box.V, box.F)); }).join();
  for (const auto* before : {&big, &box}) {  // larger than the sphere, then smaller
    { RayScene previous(before->V, before->F); }
    expect_same(answers(RayScene(sphere.V, sphere.F)), fresh_sphere);
  }
  { RayScene previous(sphere.V, sphere.F); }  // a larger scene, with a zero normal row, before the box
  expect_same(answers(RayScene(box.V, box.F)), fresh_box);
}

TEST(RayScene, MoveKeepsTheScene) {
  const auto box = box_mesh(1.0);
  RayScene a(box.V, box.F);
  RayScene b(std::move(a));
  Points O(1, 3), D(1, 3);
  O << 0, 0, 0;
  D << 0.3, 0.2, 1;
  EXPECT_TRUE(b.intersect_lines(O, D).hit[0]);
}

TEST(RayScene, InvalidInputNamesTheProblem) {
  const auto box = box_mesh(1.0);
  Faces F = box.F;
  F(5, 1) = 8;
  try {
    RayScene s(box.V, F);
    FAIL() << "expected InvalidInput";
  } catch (const InvalidInput& e) {
    EXPECT_NE(std::string(e.what()).find("Face 5"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("vertex 8"), std::string::npos) << e.what();
  }
  F(5, 1) = -1;
  EXPECT_THROW(RayScene(box.V, F), InvalidInput);
  Points V = box.V;
  V(3, 2) = std::numeric_limits<double>::quiet_NaN();
  try {
    RayScene s(V, box.F);
    FAIL() << "expected InvalidInput";
  } catch (const InvalidInput& e) {
    EXPECT_NE(std::string(e.what()).find("Vertex 3"), std::string::npos) << e.what();
  }
  V(3, 2) = 1e300;  // outside float range
  EXPECT_THROW(RayScene(V, box.F), InvalidInput);
  EXPECT_THROW(RayScene(Points(0, 3), box.F), InvalidInput);
  EXPECT_THROW(RayScene(box.V, Faces(0, 3)), InvalidInput);

  RayScene scene(box.V, box.F);
  Points O = Points::Zero(2, 3), D = Points::Zero(2, 3);
  D(0, 0) = 1;
  EXPECT_THROW(scene.intersect_lines(O, D), InvalidInput);                 // direction 1 is zero
  EXPECT_THROW(scene.intersect_lines(O, D.topRows(1)), InvalidInput);      // row mismatch
  EXPECT_THROW(scene.intersect_lines(O.topRows(1), D.topRows(1), -1.0), InvalidInput);
  O(0, 0) = std::numeric_limits<double>::infinity();
  EXPECT_THROW(scene.closest_points(O), InvalidInput);
}

TEST(RayScene, DegenerateFacesAreAllowedAndNeverHit) {
  auto box = box_mesh(1.0);
  Faces F(13, 3);
  F.topRows(12) = box.F;
  F.row(12) << 0, 0, 1;  // zero area
  RayScene scene(box.V, F);
  EXPECT_EQ(scene.face_normals().row(12).norm(), 0.0);
  const ClosestHits c = scene.closest_points(box.V.row(0) * 1.1);
  ASSERT_TRUE(c.found[0]);
  EXPECT_NE(c.face[0], 12);
}

TEST(RayScene, RaysThroughVerticesAndEdgesDoNotSlipThrough) {
  // The scene is built with RTC_SCENE_FLAG_ROBUST (watertight triangle test): rays aimed exactly at
  // shared vertices and edge midpoints of a closed mesh, from an off-origin centre, must all hit.
  const auto ico = icosphere(123.4, 1);
  Points V = ico.V;
  const Eigen::RowVector3d c(200, -150, 900);
  V.rowwise() += c;
  RayScene scene(V, ico.F);
  std::vector<Eigen::RowVector3d> targets;
  for (Eigen::Index i = 0; i < V.rows(); ++i) targets.push_back(V.row(i));
  for (Eigen::Index f = 0; f < ico.F.rows(); ++f)
    for (int k = 0; k < 3; ++k) targets.push_back(0.5 * (V.row(ico.F(f, k)) + V.row(ico.F(f, (k + 1) % 3))));
  Points O(static_cast<Eigen::Index>(targets.size()), 3), D(O.rows(), 3);
  for (Eigen::Index i = 0; i < O.rows(); ++i) {
    O.row(i) = c;
    D.row(i) = targets[static_cast<size_t>(i)] - c;
  }
  const LineHits h = scene.intersect_lines(O, D);
  for (Eigen::Index i = 0; i < O.rows(); ++i) {
    ASSERT_TRUE(h.hit[i]) << "ray " << i;
    EXPECT_LE((h.points.row(i) - c).norm(), 123.4 * (1 + 1e-9));
  }
}

TEST(RayScene, KeepsItsOwnCopyOfTheMesh) {
  // Embree shares the scene's own buffers (float32 vertices, the int32 faces): the caller's arrays
  // may change or go away after construction.
  auto box = std::make_unique<bodymodel::testing::TestMesh>(box_mesh(2.0));
  RayScene scene(box->V, box->F);
  box->V.setZero();
  box->F.setZero();
  box.reset();
  Points O(2, 3), D(2, 3);
  O << 0.5, 0.25, 0, 0, 0, 1.5;
  D << 1, 0, 0, 0, 0, 1;
  const LineHits h = scene.intersect_lines(O, D);
  ASSERT_TRUE(h.hit[0] && h.hit[1]);
  EXPECT_NEAR(h.t[0], 1.5, 1e-12);
  EXPECT_NEAR(h.t[1], 0.5, 1e-12);
  EXPECT_EQ(scene.vertices().rows(), 8);
  EXPECT_DOUBLE_EQ(scene.vertices().cwiseAbs().maxCoeff(), 2.0);
  // the last vertex (whose float triple Embree reads as 16 bytes) is hit like any other
  Points O2(1, 3), D2(1, 3);
  O2 << 0, 0, 0;
  D2 = scene.vertices().row(7);
  const LineHits c = scene.intersect_lines(O2, D2);
  ASSERT_TRUE(c.hit[0]);
  EXPECT_NEAR((c.points.row(0) - scene.vertices().row(7)).norm(), 0.0, 1e-9);
}

TEST(RayScene, CastLineIsTheNearerOfCastBoth) {
  // cast_line traces the backward ray only as far as the forward hit; the answer must be exactly
  // the nearer of cast_both's two (forward on a tie), with t signed.
  const auto ico = icosphere(50.0, 3);
  Points V = ico.V;
  V.rowwise() += Eigen::RowVector3d(300, -20, 1000);  // off the origin: float rounding in play
  // and a second, smaller sphere inside: lines meet four surfaces
  const auto inner = icosphere(20.0, 2);
  Points VV(V.rows() + inner.V.rows(), 3);
  VV << V, inner.V.rowwise() + Eigen::RowVector3d(310, -20, 1000);
  Faces FF(ico.F.rows() + inner.F.rows(), 3);
  FF << ico.F, inner.F.array() + static_cast<int>(V.rows());
  RayScene scene(VV, FF);
  std::mt19937 rng(11);
  std::normal_distribution<double> g(0, 1);
  int hits = 0, backward = 0;
  for (int i = 0; i < 4000; ++i) {
    const Eigen::RowVector3d o = Eigen::RowVector3d(300, -20, 1000) + 30.0 * Eigen::RowVector3d(g(rng), g(rng), g(rng));
    const Eigen::RowVector3d d = Eigen::RowVector3d(g(rng), g(rng), g(rng)).normalized();
    for (const double max_distance : {std::numeric_limits<double>::infinity(), 40.0}) {
      const auto [fwd, bwd] = scene.cast_both(o, d, max_distance);
      const LineHit h = scene.cast_line(o, d, max_distance);
      const LineHit* want = nullptr;
      if (fwd.hit && (!bwd.hit || fwd.t <= bwd.t)) want = &fwd;
      else if (bwd.hit) want = &bwd;
      ASSERT_EQ(h.hit, want != nullptr);
      if (!want) continue;
      ++hits;
      backward += want == &bwd;
      EXPECT_EQ(h.face, want->face);
      EXPECT_EQ(h.t, want == &bwd ? -bwd.t : fwd.t);
      EXPECT_EQ(h.point, want->point);
      EXPECT_EQ(h.normal, want->normal);
    }
  }
  EXPECT_GT(hits, 5000);
  EXPECT_GT(backward, 1000);
}

TEST(RayScene, ClosestPointTiesGoToTheSmallestFaceIndex) {
  // Outside a convex mesh, beyond a vertex, the closest point is that vertex, on every face around
  // it: the face reported must not depend on the BVH's traversal order.
  const auto ico = icosphere(10.0, 2);
  RayScene scene(ico.V, ico.F);
  Points P(ico.V.rows(), 3);
  for (Eigen::Index i = 0; i < ico.V.rows(); ++i) P.row(i) = 1.5 * ico.V.row(i);
  const ClosestHits c = scene.closest_points(P);
  for (Eigen::Index i = 0; i < ico.V.rows(); ++i) {
    ASSERT_TRUE(c.found[i]);
    EXPECT_EQ(c.points.row(i), ico.V.row(i));
    int first = -1;
    for (Eigen::Index f = 0; f < ico.F.rows() && first < 0; ++f)
      if ((ico.F.row(f).array() == static_cast<int>(i)).any()) first = static_cast<int>(f);
    EXPECT_EQ(c.face[i], first) << "vertex " << i;
  }
}

// The surface point (face, barycentric) that closest_points returns names the closest point:
// the barycentric combination of the face's corners is that point, inside the face, for query
// points off the surface, past its edges and at its corners.
TEST(RayScene, ClosestPointsReturnTheirBarycentricCoordinates) {
  const auto s = icosphere(1.0, 2);
  RayScene scene(s.V, s.F);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.6, 1.6);
  Points P(400, 3);
  for (Eigen::Index i = 0; i < P.rows(); ++i) P.row(i) << u(rng), u(rng), u(rng);
  P.topRows(12) = s.V.topRows(12) * 1.3;  // straight out of a vertex: the corner itself is closest
  const ClosestHits h = scene.closest_points(P);
  for (Eigen::Index i = 0; i < P.rows(); ++i) {
    ASSERT_TRUE(h.found[i]);
    const Eigen::RowVector3d b = h.bary.row(i);
    EXPECT_NEAR(b.sum(), 1.0, 1e-12);
    EXPECT_GE(b.minCoeff(), -1e-12);
    const int f = h.face[i];
    const Eigen::RowVector3d q = b[0] * s.V.row(s.F(f, 0)) + b[1] * s.V.row(s.F(f, 1)) + b[2] * s.V.row(s.F(f, 2));
    EXPECT_LT((q - h.points.row(i)).norm(), 1e-12);
    Eigen::RowVector3d ref;
    EXPECT_NEAR(brute_closest(s.V, s.F, P.row(i), &ref), h.distance[i], 1e-12);
  }
  for (Eigen::Index i = 0; i < 12; ++i) EXPECT_NEAR(h.bary.row(i).maxCoeff(), 1.0, 1e-12);
  // nothing within max_distance: NaN coordinates, face -1
  const ClosestHits none = scene.closest_points(Points::Constant(1, 3, 5.0), 0.5);
  EXPECT_FALSE(none.found[0]);
  EXPECT_EQ(none.face[0], -1);
  EXPECT_TRUE(std::isnan(none.bary(0, 0)));
}

// Found by the fuzz test (tests/python/test_native_fuzz.py): a ray or query point that float32
// cannot hold (beyond float range, NaN, a zero direction) made Embree assert and abort the
// process. They miss instead.
TEST(RayScene, RaysAndQueriesFloatCannotHoldMissInsteadOfAborting) {
  const auto box = box_mesh(1.0);
  RayScene scene(box.V, box.F);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const Eigen::RowVector3d far(1e39, 0.0, 0.0), inside(0.1, 0.2, 0.3), x(1.0, 0.0, 0.0);
  EXPECT_FALSE(scene.cast(far, x, std::numeric_limits<double>::infinity()).hit);
  EXPECT_FALSE(scene.cast(inside, Eigen::RowVector3d(nan, 0.0, 0.0), 10.0).hit);
  EXPECT_FALSE(scene.cast(inside, Eigen::RowVector3d::Zero(), 10.0).hit);
  EXPECT_FALSE(scene.cast_line(far, x, std::numeric_limits<double>::infinity()).hit);
  EXPECT_FALSE(scene.closest_point(far, std::numeric_limits<double>::infinity(), Eigen::RowVector3d::Zero(), -2.0).found);
  EXPECT_TRUE(scene.cast(inside, x, 10.0).hit);   // and an ordinary ray still hits
}

// A hint face only bounds the search: with any hint (the right face, a wrong one, one out of range,
// one whose normal fails the filter, one beyond max_distance) the answer is the one without a hint,
// ties included.
TEST(RayScene, ClosestPointHintNeverChangesTheAnswer) {
  const auto ico = icosphere(10.0, 3);
  RayScene scene(ico.V, ico.F);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-13.0, 13.0);
  std::uniform_int_distribution<int> face(0, static_cast<int>(ico.F.rows()) - 1);
  int found = 0;
  for (int t = 0; t < 400; ++t) {
    Eigen::RowVector3d p(u(rng), u(rng), u(rng));
    if (t % 10 == 0) p = 1.5 * ico.V.row(t % ico.V.rows());  // a vertex's tie
    const Eigen::RowVector3d n = p.normalized();
    const double min_cos = t % 2 ? 0.5 : -2.0, max_d = t % 3 ? 4.0 : 1e9;
    const ClosestPoint ref = scene.closest_point(p, max_d, n, min_cos);
    found += ref.found;
    const double weight = t % 4 < 2 ? 0.0 : 9.0;  // the normal term changes the answer, not the rule
    const ClosestPoint ref_w = scene.closest_point(p, max_d, n, min_cos, -1, weight);
    for (int hint : {ref.found ? ref.face : 0, face(rng), face(rng), -1, static_cast<int>(ico.F.rows()) + 7}) {
      const ClosestPoint cw = scene.closest_point(p, max_d, n, min_cos, hint, weight);
      ASSERT_EQ(cw.found, ref_w.found);
      if (cw.found) EXPECT_EQ(cw.face, ref_w.face);
      const ClosestPoint c = scene.closest_point(p, max_d, n, min_cos, hint);
      ASSERT_EQ(c.found, ref.found) << "query " << t << " hint " << hint;
      if (!ref.found) continue;
      EXPECT_EQ(c.face, ref.face) << "query " << t << " hint " << hint;
      EXPECT_EQ(c.point, ref.point);
      EXPECT_EQ(c.distance, ref.distance);
    }
  }
  EXPECT_GT(found, 100);
  EXPECT_LT(found, 400);
}

// With a normal weight the match is the point minimising d^2 + weight (1 - n_f . n): a face 1 unit
// away that faces the query's way wins over one 0.8 away turned 60 degrees from it, and loses again
// when the weight is too small to pay for the 0.2; the distance reported is the true one.
TEST(RayScene, ClosestPointNormalWeightPrefersAFaceThatFacesTheSameWay) {
  // a flat triangle in z = 0 (normal +z) and one in a plane 0.8 from the query point, its normal
  // turned 60 degrees about x
  const double c60 = 0.5, s60 = std::sqrt(3.0) / 2.0;
  const Eigen::RowVector3d q(0.0, 0.0, 1.0), n_t(0.0, -s60, c60);  // the tilted plane's normal
  const Eigen::RowVector3d foot = q - 0.8 * n_t;                    // q's foot on it
  const Eigen::RowVector3d u(1.0, 0.0, 0.0), v = n_t.cross(u);      // in-plane axes
  Points V(6, 3);
  V << -5, -5, 0, 5, -5, 0, 0, 5, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0;
  V.row(3) = foot - 0.5 * u - 0.5 * v;
  V.row(4) = foot + 0.5 * u - 0.5 * v;
  V.row(5) = foot + 0.5 * v;
  Faces F(2, 3);
  F << 0, 1, 2, 3, 4, 5;
  RayScene scene(V, F);
  ASSERT_NEAR(scene.face_normals().row(1).dot(n_t), 1.0, 1e-12);
  const Eigen::RowVector3d up(0.0, 0.0, 1.0);
  const ClosestPoint plain = scene.closest_point(q, 10.0, up, -2.0);
  ASSERT_TRUE(plain.found);
  EXPECT_EQ(plain.face, 1);
  EXPECT_NEAR(plain.distance, 0.8, 1e-12);
  // 1 - cos 60 = 0.5: the tilted face scores 0.64 + 0.5 w, the flat one 1.0
  const ClosestPoint heavy = scene.closest_point(q, 10.0, up, -2.0, -1, 1.0);
  EXPECT_EQ(heavy.face, 0);
  EXPECT_NEAR(heavy.distance, 1.0, 1e-12);
  EXPECT_NEAR((heavy.point - Eigen::RowVector3d(0, 0, 0)).norm(), 0.0, 1e-12);
  const ClosestPoint light = scene.closest_point(q, 10.0, up, -2.0, -1, 0.5);  // 0.89 < 1.0
  EXPECT_EQ(light.face, 1);
  // the distance bound is on the true distance: the flat face (1.0) is out of reach at 0.9
  const ClosestPoint bounded = scene.closest_point(q, 0.9, up, -2.0, -1, 1.0);
  ASSERT_TRUE(bounded.found);
  EXPECT_EQ(bounded.face, 1);
  // a point on the tilted face, asked with the flat face's normal, is its own match
  const ClosestPoint on = scene.closest_point(foot, 10.0, up, -2.0, -1, 100.0);
  ASSERT_TRUE(on.found);
  EXPECT_EQ(on.face, 1);
  EXPECT_LT(on.distance, 1e-12);
}
