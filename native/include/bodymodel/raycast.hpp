// Ray casting and closest-point queries on a triangle mesh (Embree 3 BVH, built once, queried many times).
//
//   RayScene scene(V, F);                 // V #V by 3 double, F #F by 3 int (0-based)
//   LineHits h = scene.intersect_lines(O, D, max_distance);   // both directions of each line
//   ClosestHits c = scene.closest_points(P, max_distance);    // exact point-triangle distance
//
// Embree works in float32: the BVH holds a float copy of V, but every reported quantity (hit point,
// t, normal, closest point, distance) is recomputed in double from the original mesh. The BVH is
// built for speed (Embree's Morton builder, see raycast.cpp); no answer depends on how it is built
// (a closest point shared by several faces names the smallest face index).
// The class owns its RTCDevice/RTCScene (RAII, move-only); queries are const and thread-safe.
// Memory: a scene's per-face buffers pass, when it is destroyed, to the next scene built on the
// same thread (one set per thread, at most 256 MB; see SceneBuffers in raycast.cpp): a scan after
// scan does not fault ~16 MB of fresh pages in again under an allocator that returns them.
#pragma once
#include <array>
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include "bodymodel/types.hpp"

namespace bodymodel {

// Result of intersect_lines for k lines.
struct LineHits {
  std::vector<std::uint8_t> hit;  // #k, 1 where either direction hit within max_distance
  Eigen::VectorXd t;              // #k signed distance along the unit direction (NaN on a miss)
  Points points;                  // #k by 3 hit point (NaN on a miss)
  Eigen::VectorXi face;           // #k hit triangle (-1 on a miss)
  Points normals;                 // #k by 3 unit geometric normal of the hit triangle (winding order; NaN on a miss)
};

// Result of closest_points for k query points.
struct ClosestHits {
  std::vector<std::uint8_t> found;  // #k, 1 where a surface point lies within max_distance
  Points points;                    // #k by 3 closest surface point (NaN where not found)
  Eigen::VectorXi face;             // #k triangle containing it (-1 where not found)
  Eigen::VectorXd distance;         // #k Euclidean distance (NaN where not found)
  Points normals;                   // #k by 3 unit geometric normal of that triangle (NaN where not found)
  Points bary;                      // #k by 3 barycentric coordinates of the point in that triangle
                                    // (rows sum to 1; NaN where not found): the surface point (face, bary)
};

// One closest-point result (used by correspondence's filtered fallback).
struct ClosestPoint {
  bool found = false;
  int face = -1;
  double distance = std::numeric_limits<double>::quiet_NaN();
  Eigen::RowVector3d point;
  Eigen::RowVector3d bary;  // barycentric coordinates of point in face (sum to 1)
};

// One line-intersection result (used by correspondence).
struct LineHit {
  bool hit = false;
  int face = -1;
  double t = std::numeric_limits<double>::quiet_NaN();  // signed, along the unit direction
  Eigen::RowVector3d point;
  Eigen::RowVector3d normal;  // unit geometric normal of the hit face (= face_normals().row(face))
};

class RayScene {
 public:
  // V #V by 3 finite, F #F by 3 indices into V; both non-empty. Throws InvalidInput naming the
  // offending vertex/face, NumericalError when Embree fails. Degenerate (zero-area) faces are allowed
  // (Embree never hits them; their normal is zero and closest-point queries skip them).
  RayScene(const PointsRef& V, const FacesRef& F);
  ~RayScene();
  RayScene(RayScene&&) noexcept;
  RayScene& operator=(RayScene&&) noexcept;
  RayScene(const RayScene&) = delete;
  RayScene& operator=(const RayScene&) = delete;

  // For each line (O.row(i), D.row(i)): cast forward and backward from the origin (tnear 0,
  // tfar max_distance, measured along the normalised direction) and keep the nearer hit by |t|.
  // Directions need not be unit but must be finite and non-zero. threads <= 0: all OpenMP threads.
  LineHits intersect_lines(const PointsRef& O, const PointsRef& D,
                           double max_distance = std::numeric_limits<double>::infinity(),
                           int threads = 0) const;

  // Exact closest surface point within max_distance for each query point (rtcPointQuery + an exact
  // double-precision point-triangle distance in the callback).
  ClosestHits closest_points(const PointsRef& P,
                             double max_distance = std::numeric_limits<double>::infinity(),
                             int threads = 0) const;

  // --- single queries (thread-safe; used inside parallel loops elsewhere) ---
  // First hit along the unit direction d (t in [0, max_distance]); d must be unit length.
  LineHit cast(const Eigen::RowVector3d& o, const Eigen::RowVector3d& d, double max_distance) const;
  // {cast(o, d, max_distance), cast(o, -d, max_distance)}, the same answers, faster: the second ray
  // is traced while the first hit's face data is fetched.
  std::array<LineHit, 2> cast_both(const Eigen::RowVector3d& o, const Eigen::RowVector3d& d,
                                   double max_distance) const;
  // The nearer hit of the whole line: cast(o, d, max_distance) or cast(o, -d, max_distance),
  // whichever is nearer (the forward one on a tie), with t signed (negative = behind o along d) —
  // the answer intersect_lines gives per line and the paper's correspondence uses. The same answer
  // as cast_both and that choice, cheaper: the backward ray only looks as far as the forward hit.
  LineHit cast_line(const Eigen::RowVector3d& o, const Eigen::RowVector3d& d, double max_distance) const;
  // Closest point within max_distance restricted to faces whose unit normal n_f satisfies
  // n_f . normal >= min_cos (pass min_cos = -2 for no restriction). normal must be unit (or ignored
  // when min_cos <= -1). hint_face (optional, < 0 = none): a face likely near the answer, e.g. the
  // one found for this point at the last step of an iteration; it only speeds the search up.
  // normal_weight (>= 0, squared length units; 0 = the plain closest point): the point minimising
  // d^2 + normal_weight * (1 - n_f . normal) over the faces that pass, n_f the face's unit normal
  // (the distance reported is still d; normal must then be unit). A point on a face (within the
  // scene's float slack) scores 0 there: a mesh queried at its own points matches them.
  ClosestPoint closest_point(const Eigen::RowVector3d& p, double max_distance,
                             const Eigen::RowVector3d& normal, double min_cos, int hint_face = -1,
                             double normal_weight = 0.0) const;

  int n_vertices() const;
  int n_faces() const;
  const Points& vertices() const;      // the double-precision copy
  const Faces& faces() const;
  using FaceNormals = Eigen::Map<const Points>;
  FaceNormals face_normals() const;    // #F by 3 unit (zero rows for degenerate faces), a view
  double bbox_diagonal() const;

 private:
  // The double-precision half of a cast from an Embree RTCRayHit (void: keeps Embree out of the header).
  LineHit finish(const void* hit, const Eigen::RowVector3d& o, const Eigen::RowVector3d& d,
                 double max_distance) const;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Exact closest point on triangle (a,b,c) to p (Ericson, Real-Time Collision Detection 5.1.5),
// with its barycentric coordinates (u, v, w): point = u a + v b + w c, u + v + w = 1, all >= 0.
struct TrianglePoint {
  Eigen::RowVector3d point;
  Eigen::RowVector3d bary;
};
TrianglePoint closest_on_triangle(const Eigen::RowVector3d& p, const Eigen::RowVector3d& a,
                                  const Eigen::RowVector3d& b, const Eigen::RowVector3d& c);
inline Eigen::RowVector3d closest_point_on_triangle(const Eigen::RowVector3d& p, const Eigen::RowVector3d& a,
                                                    const Eigen::RowVector3d& b, const Eigen::RowVector3d& c) {
  return closest_on_triangle(p, a, b, c).point;
}

}  // namespace bodymodel
