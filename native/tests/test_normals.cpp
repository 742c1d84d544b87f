// Vertex normals: closed-form meshes (tetrahedron, cube, sphere), degenerate faces, bad indices.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <vector>
#include <algorithm>
#include <string>

#include "bodymodel/errors.hpp"
#include "bodymodel/normals.hpp"

using namespace bodymodel;

namespace {

// Unit cube [0,1]^3, 8 vertices, 12 outward triangles.
void cube(Points& V, Faces& F) {
  V.resize(8, 3);
  for (int i = 0; i < 8; ++i) V.row(i) << (i & 1), (i >> 1) & 1, (i >> 2) & 1;
  F.resize(12, 3);
  F << 0, 2, 1, 1, 2, 3,  // z = 0, normal -z
      4, 5, 6, 5, 7, 6,   // z = 1, +z
      0, 1, 4, 1, 5, 4,   // y = 0, -y
      2, 6, 3, 3, 6, 7,   // y = 1, +y
      0, 4, 2, 2, 4, 6,   // x = 0, -x
      1, 3, 5, 3, 7, 5;   // x = 1, +x
}

// Octahedron subdivided `levels` times and projected onto the unit sphere.
void sphere(int levels, Points& V, Faces& F) {
  std::vector<Eigen::RowVector3d> v = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  std::vector<Eigen::Vector3i> f = {{0, 2, 4}, {2, 1, 4}, {1, 3, 4}, {3, 0, 4},
                                    {2, 0, 5}, {1, 2, 5}, {3, 1, 5}, {0, 3, 5}};
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back((v[a] + v[b]).normalized());
      return mid[key] = static_cast<int>(v.size()) - 1;
    };
    std::vector<Eigen::Vector3i> nf;
    for (auto& t : f) {
      const int a = midpoint(t[0], t[1]), b = midpoint(t[1], t[2]), c = midpoint(t[2], t[0]);
      nf.push_back({t[0], a, c});
      nf.push_back({t[1], b, a});
      nf.push_back({t[2], c, b});
      nf.push_back({a, b, c});
    }
    f = nf;
  }
  V.resize(static_cast<int>(v.size()), 3);
  for (size_t i = 0; i < v.size(); ++i) V.row(static_cast<int>(i)) = v[i];
  F.resize(static_cast<int>(f.size()), 3);
  for (size_t i = 0; i < f.size(); ++i) F.row(static_cast<int>(i)) = f[i].transpose();
}

}  // namespace

TEST(Normals, TetrahedronCornersPointAwayFromTheCentre) {
  // Regular tetrahedron: every vertex normal is the direction from the centre to the vertex.
  Points V(4, 3);
  V << 1, 1, 1, 1, -1, -1, -1, 1, -1, -1, -1, 1;
  Faces F(4, 3);
  F << 0, 1, 2, 0, 3, 1, 0, 2, 3, 1, 3, 2;
  for (auto w : {NormalWeighting::Mean, NormalWeighting::Angle}) {
    for (double scale : {1.0, 1e-8, 1e8}) {
      const Points N = vertex_normals(V * scale, F, w);
      for (int i = 0; i < 4; ++i) EXPECT_LT((N.row(i) - V.row(i).normalized()).norm(), 1e-14) << i;
    }
  }
}

TEST(Normals, CubeCorners) {
  Points V;
  Faces F;
  cube(V, F);
  const Eigen::RowVector3d centre(0.5, 0.5, 0.5);
  // Angle weighting: each corner sees 3 faces with total angle pi/2 each -> exact diagonal.
  const Points Na = vertex_normals(V, F, NormalWeighting::Angle);
  for (int i = 0; i < 8; ++i) EXPECT_LT((Na.row(i) - (V.row(i) - centre).normalized()).norm(), 1e-14) << i;
  // Mean of unit face normals: a corner touched by 2 triangles of one face and 1 of the others
  // (or 1,1,1 / 2,2,2) has a closed form; check it against the count of adjacent triangles.
  const Points Nm = vertex_normals(V, F, NormalWeighting::Mean);
  // Closed form: corner 0 touches one triangle of each face -> (-1,-1,-1)/sqrt(3); corner 1 touches
  // two triangles of z=0 and y=0 and one of x=1 -> (1,-2,-2)/3.
  EXPECT_LT((Nm.row(0) - Eigen::RowVector3d(-1, -1, -1) / std::sqrt(3.0)).norm(), 1e-15);
  EXPECT_LT((Nm.row(1) - Eigen::RowVector3d(1, -2, -2) / 3.0).norm(), 1e-15);
  for (int i = 0; i < 8; ++i) {
    Eigen::RowVector3d expected = Eigen::RowVector3d::Zero();
    for (int f = 0; f < F.rows(); ++f) {
      if (F(f, 0) != i && F(f, 1) != i && F(f, 2) != i) continue;
      const Eigen::Vector3d a = V.row(F(f, 0)), b = V.row(F(f, 1)), c = V.row(F(f, 2));
      expected += (b - a).cross(c - a).normalized().transpose();
    }
    EXPECT_LT((Nm.row(i) - expected.normalized()).norm(), 1e-14);
    EXPECT_GT(Nm.row(i).dot((V.row(i) - centre).normalized()), 0.9);  // outward
    EXPECT_NEAR(Nm.row(i).norm(), 1.0, 1e-14);
  }
}

TEST(Normals, SphereNormalsAreRadial) {
  Points V;
  Faces F;
  sphere(4, V, F);
  for (auto w : {NormalWeighting::Mean, NormalWeighting::Angle}) {
    const Points N = vertex_normals(V, F, w);
    double worst = 0.0;
    for (int i = 0; i < V.rows(); ++i) worst = std::max(worst, (N.row(i) - V.row(i)).norm());
    EXPECT_LT(worst, 0.02);  // polyhedral approximation of the sphere, level 4
  }
  // The six octahedron vertices are symmetric: exact.
  const Points N = vertex_normals(V, F, NormalWeighting::Mean);
  for (int i = 0; i < 6; ++i) EXPECT_LT((N.row(i) - V.row(i)).norm(), 1e-12);
}

TEST(Normals, ThreadCountDoesNotChangeABit) {
  // The face normals are computed in parallel but summed in face order: any thread count gives the
  // serial loop's normals exactly. A jittered sphere, so that every sum has rounding to differ in.
  Points V;
  Faces F;
  sphere(5, V, F);
  std::uint64_t state = 12345;
  for (Eigen::Index i = 0; i < V.rows(); ++i)
    for (int k = 0; k < 3; ++k) {
      state = state * 6364136223846793005ULL + 1442695040888963407ULL;
      V(i, k) *= 1.0 + 0.05 * (static_cast<double>(state >> 11) / 9007199254740992.0 - 0.5);
    }
  F.row(3) << 7, 7, 9;  // and a degenerate face
  for (auto w : {NormalWeighting::Mean, NormalWeighting::Angle}) {
    const Points serial = vertex_normals(V, F, w, 1);
    // 2 threads, as the sanitized run's OMP_NUM_THREADS: a team larger than the pool makes libomp
    // keep thread records it never frees, which LeakSanitizer reports
    for (int threads : {2}) {
      const Points parallel = vertex_normals(V, F, w, threads);
      ASSERT_EQ(parallel.rows(), serial.rows());
      EXPECT_TRUE((parallel.array() == serial.array()).all()) << threads << " threads";
    }
  }
}

TEST(Normals, DegenerateFacesIgnoredAndIsolatedVerticesZero) {
  Points V(6, 3);
  V << 0, 0, 0, 1, 0, 0, 0, 1, 0, 2, 0, 0, 5, 5, 5, 0.5, 0, 0;
  Faces F(4, 3);
  F << 0, 1, 2,   // +z
      0, 1, 3,    // collinear: zero area
      1, 1, 2,    // repeated index
      0, 5, 1;    // collinear
  const Points N = vertex_normals(V, F);
  EXPECT_LT((N.row(0) - Eigen::RowVector3d(0, 0, 1)).norm(), 1e-15);
  EXPECT_LT((N.row(1) - Eigen::RowVector3d(0, 0, 1)).norm(), 1e-15);
  EXPECT_EQ(N.row(3), Eigen::RowVector3d::Zero());  // only a degenerate face
  EXPECT_EQ(N.row(4), Eigen::RowVector3d::Zero());  // isolated
  EXPECT_EQ(N.row(5), Eigen::RowVector3d::Zero());
  EXPECT_EQ(vertex_normals(V, Faces(0, 3)).cwiseAbs().sum(), 0.0);
}

TEST(Normals, RejectsBadInput) {
  Points V(3, 3);
  V << 0, 0, 0, 1, 0, 0, 0, 1, 0;
  Faces F(2, 3);
  F << 0, 1, 2, 0, 3, 1;
  try {
    vertex_normals(V, F);
    FAIL() << "expected InvalidInput";
  } catch (const InvalidInput& e) {
    EXPECT_NE(std::string(e.what()).find("face 1 refers to vertex 3"), std::string::npos) << e.what();
  }
  F(1, 1) = -1;
  EXPECT_THROW(vertex_normals(V, F), InvalidInput);
  F(1, 1) = 2;
  V(2, 0) = std::numeric_limits<double>::quiet_NaN();
  try {
    vertex_normals(V, F);
    FAIL() << "expected InvalidInput";
  } catch (const InvalidInput& e) {
    EXPECT_NE(std::string(e.what()).find("vertex 2"), std::string::npos) << e.what();
  }
}

namespace {
Faces turned(const Faces& F, const std::vector<int>& which) {
  Faces out = F;
  for (int f : which) std::swap(out(f, 1), out(f, 2));
  return out;
}
// every face of a wound like the same face of b (the same corners, in the same cyclic order)
bool same_winding(const Faces& a, const Faces& b) {
  for (Eigen::Index f = 0; f < a.rows(); ++f) {
    bool same = false;
    for (int r = 0; r < 3; ++r)
      same = same || (a(f, 0) == b(f, r) && a(f, 1) == b(f, (r + 1) % 3) && a(f, 2) == b(f, (r + 2) % 3));
    if (!same) return false;
  }
  return true;
}
}  // namespace

TEST(OrientOutward, AnOutwardSurfaceComesBackAsItIs) {
  Points V;
  Faces F;
  cube(V, F);
  const OrientedFaces r = orient_outward(V, F);
  EXPECT_EQ(r.faces, F);
  EXPECT_EQ(r.faces_turned, 0);
  EXPECT_EQ(r.pieces, 1);
}

TEST(OrientOutward, InsideOutAndMixedWindingsComeOutOutward) {
  Points V;
  Faces F;
  cube(V, F);
  const std::vector<int> all = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11}, some = {0, 3, 4, 7, 8, 11};
  for (const auto* which : {&all, &some}) {
    const OrientedFaces r = orient_outward(V, turned(F, *which));
    EXPECT_TRUE(same_winding(r.faces, F)) << which->size() << " faces turned";
    EXPECT_EQ(r.faces_turned, static_cast<Eigen::Index>(which->size()));
  }
  EXPECT_EQ(orient_outward(V, turned(F, all)).pieces_turned_out, 1);
}

TEST(OrientOutward, AnUnweldedSurfaceOrientsAndAFlatSheetKeepsItsWinding) {
  Points V;
  Faces F;
  cube(V, F);
  // the cube inside out as a triangle soup (every face its own corners)
  Points S(36, 3);
  Faces T(12, 3);
  for (int f = 0; f < 12; ++f)
    for (int c = 0; c < 3; ++c) {
      S.row(3 * f + c) = V.row(F(f, c));
      T(f, c) = 3 * f + c;
    }
  const Faces Tin = turned(T, {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11});
  const OrientedFaces r = orient_outward(S, Tin);
  EXPECT_TRUE(same_winding(r.faces, T));
  // a floor: two triangles in a plane, either winding kept (no inside to tell)
  Points P(4, 3);
  P << 0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0;
  Faces Q(2, 3);
  Q << 0, 1, 2, 0, 2, 3;
  EXPECT_EQ(orient_outward(P, Q).faces, Q);
  EXPECT_EQ(orient_outward(P, turned(Q, {0, 1})).faces, turned(Q, {0, 1}));
  // two pieces: an outward cube and an inside-out one beside it; only the second turns
  Points W(16, 3);
  W << V, V.rowwise() + Eigen::RowVector3d(3, 0, 0);
  Faces G(24, 3);
  G << F, turned(F, {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11}).array() + 8;
  const OrientedFaces two = orient_outward(W, G);
  EXPECT_EQ(two.pieces, 2);
  EXPECT_EQ(two.pieces_turned_out, 1);
  Faces want(24, 3);
  want << F, F.array() + 8;
  EXPECT_TRUE(same_winding(two.faces, want));
}

TEST(OrientOutward, ABadFaceIndexIsNamed) {
  Points V;
  Faces F;
  cube(V, F);
  F(5, 1) = 99;
  try {
    orient_outward(V, F);
    FAIL() << "no error for an out-of-range vertex index";
  } catch (const InvalidInput& e) {
    EXPECT_NE(std::string(e.what()).find("face 5"), std::string::npos) << e.what();
  }
}

