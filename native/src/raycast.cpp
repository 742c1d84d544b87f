// Embree 3 scene (RAII) with double-precision answers. See raycast.hpp.
#include "bodymodel/raycast.hpp"

#include <Eigen/Geometry>
#include <embree3/rtcore.h>
#include <omp.h>

#include <atomic>
#include <cmath>
#include <cstring>
#include <mutex>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "bodymodel/errors.hpp"

namespace bodymodel {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

const char* embree_error_name(RTCError e) {
  switch (e) {
    case RTC_ERROR_NONE: return "no error";
    case RTC_ERROR_UNKNOWN: return "unknown error";
    case RTC_ERROR_INVALID_ARGUMENT: return "invalid argument";
    case RTC_ERROR_INVALID_OPERATION: return "invalid operation";
    case RTC_ERROR_OUT_OF_MEMORY: return "out of memory";
    case RTC_ERROR_UNSUPPORTED_CPU: return "unsupported CPU";
    case RTC_ERROR_CANCELLED: return "cancelled";
  }
  return "unrecognised error";
}

// What Embree's error callback records. The callback never throws: it only copies the message
// (inside a try/catch) and the error is turned into an exception by check() after the call.
struct ErrorRecord {
  std::mutex mutex;
  std::string message;
  std::atomic<int> code{RTC_ERROR_NONE};
};

void error_callback(void* user, RTCError code, const char* str) noexcept {
  auto* rec = static_cast<ErrorRecord*>(user);
  if (!rec) return;
  try {
    std::lock_guard<std::mutex> lock(rec->mutex);
    if (rec->code.load() == RTC_ERROR_NONE) {
      rec->message = str ? str : "";
      rec->code.store(static_cast<int>(code));
    }
  } catch (...) {
    rec->code.store(static_cast<int>(code));
  }
}

int thread_count(int threads) { return threads > 0 ? threads : omp_get_max_threads(); }

// Nearly-unit direction check shared by the line queries.
bool unit_direction(const Eigen::RowVector3d& d, Eigen::RowVector3d& out) {
  const double n = d.norm();
  if (!std::isfinite(n) || n <= 0.0) return false;
  out = d / n;
  return true;
}

}  // namespace

TrianglePoint closest_on_triangle(const Eigen::RowVector3d& p, const Eigen::RowVector3d& a,
                                  const Eigen::RowVector3d& b, const Eigen::RowVector3d& c) {
  using R = Eigen::RowVector3d;
  const R ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0.0 && d2 <= 0.0) return {a, R(1, 0, 0)};
  const R bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0.0 && d4 <= d3) return {b, R(0, 1, 0)};
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) {
    const double t = d1 / (d1 - d3);
    return {a + t * ab, R(1 - t, t, 0)};
  }
  const R cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0.0 && d5 <= d6) return {c, R(0, 0, 1)};
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) {
    const double t = d2 / (d2 - d6);
    return {a + t * ac, R(1 - t, 0, t)};
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0) {
    const double t = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return {b + t * (c - b), R(0, 1 - t, t)};
  }
  const double denom = va + vb + vc;
  if (!(std::abs(denom) > 0.0)) return {a, R(1, 0, 0)};  // degenerate triangle (callers skip these)
  const double v = vb / denom, w = vc / denom;
  return {a + v * ab + w * ac, R(1 - v - w, v, w)};
}

// What cast() needs of a hit face, side by side: the face is a random access per ray, and
// reading N, F and V separately cost three cache misses (a fifth of the correspondence time).
struct FacePlane {
  Eigen::RowVector3d n;   // = N.row(f)
  Eigen::RowVector3d v0;  // = V.row(F(f, 0))
};

// The scene's per-vertex and per-face buffers (16 MB for a 200k-triangle scan). A scene hands them
// on to the next one built on the same thread (SceneBuffers::kept): an allocator that returns freed
// pages to the system (Blender's jemalloc) otherwise makes every scan fault its buffers in afresh
// (~4 000 page faults, 10-20 ms of the paper-mode ray stage in Blender, measured). Every element is
// written before it is read, so what a scene answers does not depend on what came before it.
struct SceneBuffers {
  std::vector<float> Vf;          // Embree's vertex buffer (shared): float32 V, plus one float of padding
  std::vector<double> N;          // #F x 3 unit face normals, row-major (zero for degenerate faces)
  std::vector<FacePlane> planes;  // #F, see FacePlane

  size_t bytes() const {
    return Vf.capacity() * sizeof(float) + N.capacity() * sizeof(double) + planes.capacity() * sizeof(FacePlane);
  }
  // The buffers kept on this thread for its next scene: the largest set released here, up to
  // kMaxKeptBytes (a scan of ~3M triangles; a larger one's buffers are freed as usual).
  static constexpr size_t kMaxKeptBytes = size_t(256) << 20;
  static SceneBuffers& kept() {
    thread_local SceneBuffers buffers;
    return buffers;
  }
};

struct RayScene::Impl {
  Points V;
  Faces F;               // also Embree's index buffer (shared, not copied)
  SceneBuffers buf;
  double pad = 0.0;      // float32 slack for BVH bounds, in mesh units
  double diag = 0.0;
  ErrorRecord errors;
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;

  Impl() : buf(std::exchange(SceneBuffers::kept(), SceneBuffers{})) {}

  ~Impl() {
    if (scene) rtcReleaseScene(scene);  // Embree no longer reads buf.Vf after this
    if (device) rtcReleaseDevice(device);
    SceneBuffers& kept = SceneBuffers::kept();
    const size_t b = buf.bytes();
    if (b <= SceneBuffers::kMaxKeptBytes && b > kept.bytes()) kept = std::move(buf);
  }

  // Throws NumericalError if Embree reported anything since the last check.
  void check(const char* what) {
    RTCError e = device ? rtcGetDeviceError(device) : RTC_ERROR_NONE;
    const int recorded = errors.code.exchange(RTC_ERROR_NONE);
    if (e == RTC_ERROR_NONE && recorded != RTC_ERROR_NONE) e = static_cast<RTCError>(recorded);
    if (e == RTC_ERROR_NONE) return;
    std::string msg;
    {
      std::lock_guard<std::mutex> lock(errors.mutex);
      msg.swap(errors.message);
    }
    std::ostringstream os;
    os << "Embree failed while " << what << " (" << embree_error_name(e) << (msg.empty() ? "" : ": ")
       << msg << ").";
    throw NumericalError(os.str());
  }
};

RayScene::RayScene(const PointsRef& V, const FacesRef& F) : impl_(std::make_unique<Impl>()) {
  Impl& s = *impl_;
  const Eigen::Index nv = V.rows(), nf = F.rows();
  if (nv == 0) throw InvalidInput("The mesh has no vertices; a ray scene needs a non-empty triangle mesh.");
  if (nf == 0) throw InvalidInput("The mesh has no faces; a ray scene needs at least one triangle.");
  if (nv > std::numeric_limits<int>::max() / 2 || nf > std::numeric_limits<int>::max() / 2)
    throw InvalidInput("The mesh is too large for 32-bit indices.");
  constexpr double kFloatMax = 1e37;
  // One pass over V: the checks and Embree's float32 copy (with the padding it reads past the end).
  std::vector<float>& Vf = s.buf.Vf;
  Vf.resize(static_cast<size_t>(3 * nv + 1));
  Vf.back() = 0.0f;
  double amax = 0.0;
  for (Eigen::Index i = 0; i < nv; ++i) {
    for (int k = 0; k < 3; ++k) {
      const double x = V(i, k);
      if (!std::isfinite(x) || std::abs(x) > kFloatMax) {
        std::ostringstream os;
        os << "Vertex " << i << " has a non-finite or out-of-float-range coordinate (" << x
           << "); remove or fix it before building the ray scene.";
        throw InvalidInput(os.str());
      }
      amax = std::max(amax, std::abs(x));
      Vf[static_cast<size_t>(3 * i + k)] = static_cast<float>(x);
    }
  }
  for (Eigen::Index f = 0; f < nf; ++f) {
    for (int k = 0; k < 3; ++k) {
      const int v = F(f, k);
      if (v < 0 || v >= nv) {
        std::ostringstream os;
        os << "Face " << f << " refers to vertex " << v << " but the mesh has " << nv
           << " vertices (indices are 0-based).";
        throw InvalidInput(os.str());
      }
    }
  }
  s.V = V;
  s.F = F;
  s.diag = (s.V.colwise().maxCoeff() - s.V.colwise().minCoeff()).norm();
  s.pad = 1e-6 * std::max(amax, s.diag) + 1e-30;

  s.device = rtcNewDevice(nullptr);
  if (!s.device) {
    throw NumericalError(std::string("Embree could not create a device (") +
                         embree_error_name(rtcGetDeviceError(nullptr)) + ").");
  }
  rtcSetDeviceErrorFunction(s.device, error_callback, &s.errors);
  s.check("creating the device");
  s.scene = rtcNewScene(s.device);
  s.check("creating the scene");
  // Robust mode: watertight triangle test, so fewer rays slip through shared edges.
  rtcSetSceneFlags(s.scene, RTC_SCENE_FLAG_ROBUST);
  // Build quality LOW (Embree's Morton builder, two-level): on a 200k-triangle scan it builds in
  // ~40 % of the time of the SAH builders (MEDIUM and HIGH cost the same here), ~90 ms less per
  // scan on this project's 2-core machine, while rays take ~10 % and closest-point queries ~5 %
  // longer: the scene is built once per scan, so LOW is the cheaper whole unless a scan is queried
  // with millions of points. The answers do not depend on the BVH (the nearest hit or point is
  // found whatever the tree; checked bit for bit on a paper-mode correspondence).
  rtcSetSceneBuildQuality(s.scene, RTC_BUILD_QUALITY_LOW);
  RTCGeometry geom = rtcNewGeometry(s.device, RTC_GEOMETRY_TYPE_TRIANGLE);
  s.check("creating the triangle geometry");
  rtcSetGeometryBuildQuality(geom, RTC_BUILD_QUALITY_LOW);
  // Shared buffers (no copy): float32 vertices with the padding Embree needs, and F itself (row-major
  // int32 triples, validated non-negative, i.e. the UINT3 layout).
  static_assert(sizeof(int) == sizeof(unsigned), "F doubles as Embree's UINT3 index buffer");
  rtcSetSharedGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, Vf.data(), 0,
                             3 * sizeof(float), static_cast<size_t>(nv));
  rtcSetSharedGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, s.F.data(), 0,
                             3 * sizeof(int), static_cast<size_t>(nf));
  if (s.errors.code.load() != RTC_ERROR_NONE) {  // recorded by error_callback
    rtcReleaseGeometry(geom);
    s.check("sharing the mesh buffers");
  }
  rtcCommitGeometry(geom);
  rtcAttachGeometry(s.scene, geom);
  rtcReleaseGeometry(geom);
  s.check("committing the geometry");
  rtcCommitScene(s.scene);
  s.check("building the BVH");
  // The face normals and planes (what the queries read; the BVH does not) after the build, on every
  // core: an OpenMP team before it would still be spin-waiting (libgomp's default) while Embree's
  // TBB workers build, and take the core one of them needs (measured: the scene ~45 instead of ~30 ms).
  s.buf.N.resize(static_cast<size_t>(3 * nf));
  s.buf.planes.resize(static_cast<size_t>(nf));
  double* N = s.buf.N.data();
  FacePlane* planes = s.buf.planes.data();
#pragma omp parallel for schedule(static)
  for (Eigen::Index f = 0; f < nf; ++f) {
    const Eigen::RowVector3d a = s.V.row(s.F(f, 0)), b = s.V.row(s.F(f, 1)), c = s.V.row(s.F(f, 2));
    const Eigen::RowVector3d n = (b - a).cross(c - a);
    const double len = n.norm();
    const Eigen::RowVector3d un =
        (len > 0.0 && std::isfinite(len)) ? Eigen::RowVector3d(n / len) : Eigen::RowVector3d::Zero();
    Eigen::Map<Eigen::RowVector3d>(N + 3 * f) = un;
    planes[f] = FacePlane{un, a};
  }
}

RayScene::~RayScene() = default;
RayScene::RayScene(RayScene&&) noexcept = default;
RayScene& RayScene::operator=(RayScene&&) noexcept = default;

int RayScene::n_vertices() const { return static_cast<int>(impl_->V.rows()); }
int RayScene::n_faces() const { return static_cast<int>(impl_->F.rows()); }
const Points& RayScene::vertices() const { return impl_->V; }
const Faces& RayScene::faces() const { return impl_->F; }
RayScene::FaceNormals RayScene::face_normals() const {
  return FaceNormals(impl_->buf.N.data(), impl_->F.rows(), 3);
}
double RayScene::bbox_diagonal() const { return impl_->diag; }

namespace {
// The Embree half of a cast: the first float32 hit along the unit direction d.
void trace(RTCScene scene, double pad, const Eigen::RowVector3d& o, const Eigen::RowVector3d& d,
           double max_distance, RTCRayHit& rh) {
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  std::memset(&rh, 0, sizeof(rh));
  rh.ray.org_x = static_cast<float>(o[0]);
  rh.ray.org_y = static_cast<float>(o[1]);
  rh.ray.org_z = static_cast<float>(o[2]);
  rh.ray.dir_x = static_cast<float>(d[0]);
  rh.ray.dir_y = static_cast<float>(d[1]);
  rh.ray.dir_z = static_cast<float>(d[2]);
  rh.ray.tnear = 0.0f;
  // float(max_distance) may round down; widen by the float slack and re-check in double below.
  rh.ray.tfar = std::isfinite(max_distance) ? static_cast<float>(max_distance + pad)
                                            : std::numeric_limits<float>::infinity();
  rh.ray.mask = 0xFFFFFFFFu;  // Debian's Embree is built with ray masks: 0 would miss everything
  rh.ray.flags = 0;
  rh.ray.time = 0.0f;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.primID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  // A ray Embree cannot take (a coordinate beyond float range, a NaN or zero direction) trips an
  // assertion inside Embree that aborts the process (and Blender with it): it misses instead.
  const float comps[6] = {rh.ray.org_x, rh.ray.org_y, rh.ray.org_z, rh.ray.dir_x, rh.ray.dir_y, rh.ray.dir_z};
  for (float c : comps)
    if (!std::isfinite(c)) return;
  if (rh.ray.dir_x == 0.0f && rh.ray.dir_y == 0.0f && rh.ray.dir_z == 0.0f) return;
  rtcIntersect1(scene, &ctx, &rh);
}

// The face an Embree hit names, or -1.
int hit_face(const RTCRayHit& rh, Eigen::Index n_faces) {
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return -1;
  const int f = static_cast<int>(rh.hit.primID);
  return (f < 0 || f >= n_faces) ? -1 : f;
}
}  // namespace

// The double half of a cast: t recomputed against the plane of the double-precision triangle.
LineHit RayScene::finish(const void* hit, const Eigen::RowVector3d& o, const Eigen::RowVector3d& d,
                         double max_distance) const {
  const Impl& s = *impl_;
  const RTCRayHit& rh = *static_cast<const RTCRayHit*>(hit);
  LineHit out;
  const int f = hit_face(rh, s.F.rows());
  if (f < 0) return out;
  double t = rh.ray.tfar;
  const FacePlane& plane = s.buf.planes[static_cast<size_t>(f)];
  const Eigen::RowVector3d& n = plane.n;
  const double denom = n.dot(d);
  if (std::abs(denom) > 1e-9) {
    const double te = n.dot(plane.v0 - o) / denom;
    if (std::isfinite(te) && std::abs(te - t) <= 1e-3 * std::abs(t) + 10.0 * s.pad) t = te;
  }
  if (t < 0.0) t = 0.0;  // a hit at the origin seen as slightly behind it in double
  if (t > max_distance) return out;
  out.hit = true;
  out.face = f;
  out.t = t;
  out.point = o + t * d;
  out.normal = n;
  return out;
}

LineHit RayScene::cast(const Eigen::RowVector3d& o, const Eigen::RowVector3d& d, double max_distance) const {
  RTCRayHit rh;
  trace(impl_->scene, impl_->pad, o, d, max_distance, rh);
  return finish(&rh, o, d, max_distance);
}

std::array<LineHit, 2> RayScene::cast_both(const Eigen::RowVector3d& o, const Eigen::RowVector3d& d,
                                           double max_distance) const {
  const Impl& s = *impl_;
  const Eigen::RowVector3d back = -d;
  RTCRayHit fwd, bwd;
  // The hit face's plane is a random access (a cache miss): fetch it while the other ray runs.
  trace(s.scene, s.pad, o, d, max_distance, fwd);
  const int ff = hit_face(fwd, s.F.rows());
  if (ff >= 0) __builtin_prefetch(&s.buf.planes[static_cast<size_t>(ff)]);
  trace(s.scene, s.pad, o, back, max_distance, bwd);
  const int fb = hit_face(bwd, s.F.rows());
  if (fb >= 0) __builtin_prefetch(&s.buf.planes[static_cast<size_t>(fb)]);
  return {finish(&fwd, o, d, max_distance), finish(&bwd, o, back, max_distance)};
}

LineHit RayScene::cast_line(const Eigen::RowVector3d& o, const Eigen::RowVector3d& d, double max_distance) const {
  const Impl& s = *impl_;
  RTCRayHit fwd, bwd;
  trace(s.scene, s.pad, o, d, max_distance, fwd);
  const int ff = hit_face(fwd, s.F.rows());
  // finish() moves Embree's float t by at most this (it keeps a double t within 1e-3 |t| + 10 pad)
  const auto slack = [&](float t) { return 1e-3 * static_cast<double>(t) + 10.0 * s.pad; };
  double reach = max_distance;
  if (ff >= 0) {
    __builtin_prefetch(&s.buf.planes[static_cast<size_t>(ff)]);
    // A backward hit can only win if its double t is <= the forward one's: within this bound.
    reach = std::min(max_distance, static_cast<double>(fwd.ray.tfar) + 4.0 * slack(fwd.ray.tfar));
  }
  const Eigen::RowVector3d back = -d;
  trace(s.scene, s.pad, o, back, reach, bwd);
  const int fb = hit_face(bwd, s.F.rows());
  if (ff >= 0 && fb >= 0) {
    // Both hit. Where the float t's are further apart than finish() can move them, the nearer is
    // known without the other's double t (and if finish() drops the nearer as beyond
    // max_distance, the farther is beyond it too): one face plane read instead of two.
    const double tf = fwd.ray.tfar, tb = bwd.ray.tfar;
    if (tb + slack(bwd.ray.tfar) < tf - slack(fwd.ray.tfar)) {
      LineHit b = finish(&bwd, o, back, max_distance);
      b.t = -b.t;
      return b;
    }
    if (tf + slack(fwd.ray.tfar) < tb - slack(bwd.ray.tfar)) return finish(&fwd, o, d, max_distance);
  }
  if (fb >= 0) __builtin_prefetch(&s.buf.planes[static_cast<size_t>(fb)]);
  LineHit f = finish(&fwd, o, d, max_distance);
  LineHit b = finish(&bwd, o, back, max_distance);
  if (f.hit && (!b.hit || f.t <= b.t)) return f;
  if (b.hit) {
    b.t = -b.t;
    return b;
  }
  return f;  // no hit
}

namespace {
struct PointQueryData {
  const Points* V;
  const Faces* F;
  const double* N;  // #F x 3 unit face normals, row-major
  Eigen::RowVector3d p;
  Eigen::RowVector3d normal;
  double min_cos;
  double pad;
  double best_d2;   // the best score: squared distance + normal_weight (1 - cos)
  int best_face;
  Eigen::RowVector3d best_point;
  Eigen::RowVector3d best_bary;
  double normal_weight = 0.0;
  double max_d2 = std::numeric_limits<double>::infinity();  // faces farther than this are not offered
};

// Offers face f to the query: kept when its normal passes, it lies within the query's distance and
// it scores better (squared distance + the normal term; an exact tie goes to the smaller face index,
// so the answer does not depend on the order faces are offered in). Returns whether it was kept.
bool offer_face(PointQueryData& q, unsigned f) {
  if (f >= static_cast<unsigned>(q.F->rows())) return false;
  const Eigen::RowVector3d n = Eigen::Map<const Eigen::RowVector3d>(q.N + 3 * static_cast<size_t>(f));
  if (n.squaredNorm() == 0.0) return false;  // degenerate face
  if (q.min_cos > -1.0 && n.dot(q.normal) < q.min_cos) return false;
  const Eigen::RowVector3d a = q.V->row((*q.F)(f, 0)), b = q.V->row((*q.F)(f, 1)), c = q.V->row((*q.F)(f, 2));
  double penalty = q.normal_weight > 0.0 ? q.normal_weight * (1.0 - n.dot(q.normal)) : 0.0;
  // cannot win whatever its distance (off its plane, so not on it: see below)
  if (penalty > q.best_d2 && std::abs(n.dot(q.p - a)) > q.pad) return false;
  const TrianglePoint tp = closest_on_triangle(q.p, a, b, c);
  const double dist2 = (tp.point - q.p).squaredNorm();
  if (dist2 > q.max_d2) return false;
  if (dist2 <= q.pad * q.pad) penalty = 0.0;  // a point on the face (within float slack) is its own match
  const double d2 = dist2 + penalty;
  if (!(d2 < q.best_d2 || (d2 == q.best_d2 && static_cast<int>(f) < q.best_face))) return false;
  q.best_d2 = d2;
  q.best_face = static_cast<int>(f);
  q.best_point = tp.point;
  q.best_bary = tp.bary;
  return true;
}

// Embree point-query callback: exact point-triangle distance in double. Never throws.
bool point_query_callback(RTCPointQueryFunctionArguments* args) noexcept {
  auto* q = static_cast<PointQueryData*>(args->userPtr);
  if (!offer_face(*q, args->primID)) return false;
  const float r = static_cast<float>(std::sqrt(q->best_d2) + q->pad);
  if (r < args->query->radius) {
    args->query->radius = r;
    return true;
  }
  return false;
}
}  // namespace

ClosestPoint RayScene::closest_point(const Eigen::RowVector3d& p, double max_distance,
                                     const Eigen::RowVector3d& normal, double min_cos, int hint_face,
                                     double normal_weight) const {
  const Impl& s = *impl_;
  PointQueryData q{&s.V, &s.F, s.buf.N.data(), p, normal, min_cos, s.pad, kInf, -1, Eigen::RowVector3d::Zero(),
                   Eigen::RowVector3d::Zero(), normal_weight,
                   std::isfinite(max_distance) ? max_distance * max_distance : kInf};
  // a hint (a face near the answer: the last one found for a point that has moved a little) bounds
  // the search at once; the traversal still offers every nearer face, so the answer is the same
  if (hint_face >= 0) offer_face(q, static_cast<unsigned>(hint_face));
  RTCPointQuery query;
  query.x = static_cast<float>(p[0]);
  query.y = static_cast<float>(p[1]);
  query.z = static_cast<float>(p[2]);
  query.time = 0.0f;
  query.radius = std::isfinite(max_distance) ? static_cast<float>(max_distance + s.pad)
                                             : std::numeric_limits<float>::infinity();
  if (q.best_face >= 0) query.radius = std::min(query.radius, static_cast<float>(std::sqrt(q.best_d2) + s.pad));
  RTCPointQueryContext ctx;
  rtcInitPointQueryContext(&ctx);
  // a query point beyond float range finds nothing (Embree would assert on it)
  if (std::isfinite(query.x) && std::isfinite(query.y) && std::isfinite(query.z))
    rtcPointQuery(s.scene, &query, &ctx, point_query_callback, &q);
  ClosestPoint out;
  if (q.best_face >= 0) {
    const double d = (q.best_point - p).norm();
    if (d <= max_distance) {
      out.found = true;
      out.face = q.best_face;
      out.distance = d;
      out.point = q.best_point;
      out.bary = q.best_bary;
    }
  }
  return out;
}

LineHits RayScene::intersect_lines(const PointsRef& O, const PointsRef& D, double max_distance,
                                   int threads) const {
  if (O.rows() != D.rows()) {
    std::ostringstream os;
    os << "origins has " << O.rows() << " rows but directions has " << D.rows()
       << "; give one direction per origin.";
    throw InvalidInput(os.str());
  }
  if (std::isnan(max_distance) || max_distance < 0.0)
    throw InvalidInput("max_distance must be a non-negative number (use infinity for no bound).");
  const Eigen::Index k = O.rows();
  for (Eigen::Index i = 0; i < k; ++i) {
    if (!O.row(i).allFinite()) {
      std::ostringstream os;
      os << "Origin " << i << " has a non-finite coordinate.";
      throw InvalidInput(os.str());
    }
    const double n = D.row(i).norm();
    if (!std::isfinite(n) || n <= 0.0) {
      std::ostringstream os;
      os << "Direction " << i << " is zero or non-finite; every line needs a direction.";
      throw InvalidInput(os.str());
    }
  }
  LineHits out;
  out.hit.assign(k, 0);
  out.t = Eigen::VectorXd::Constant(k, kNaN);
  out.points = Points::Constant(k, 3, kNaN);
  out.face = Eigen::VectorXi::Constant(k, -1);
  out.normals = Points::Constant(k, 3, kNaN);
  const FaceNormals N = face_normals();
#pragma omp parallel for num_threads(thread_count(threads)) schedule(dynamic, 256)
  for (Eigen::Index i = 0; i < k; ++i) {
    Eigen::RowVector3d d;
    unit_direction(D.row(i), d);
    const Eigen::RowVector3d o = O.row(i);
    const LineHit h = cast_line(o, d, max_distance);
    if (h.hit) {
      out.hit[i] = 1;
      out.face[i] = h.face;
      out.t[i] = h.t;
      out.points.row(i) = o + h.t * d;
      out.normals.row(i) = N.row(h.face);
    }
  }
  impl_->check("casting rays");
  return out;
}

ClosestHits RayScene::closest_points(const PointsRef& P, double max_distance, int threads) const {
  if (std::isnan(max_distance) || max_distance < 0.0)
    throw InvalidInput("max_distance must be a non-negative number (use infinity for no bound).");
  const Eigen::Index k = P.rows();
  for (Eigen::Index i = 0; i < k; ++i) {
    if (!P.row(i).allFinite()) {
      std::ostringstream os;
      os << "Query point " << i << " has a non-finite coordinate.";
      throw InvalidInput(os.str());
    }
  }
  ClosestHits out;
  out.found.assign(k, 0);
  out.points = Points::Constant(k, 3, kNaN);
  out.face = Eigen::VectorXi::Constant(k, -1);
  out.distance = Eigen::VectorXd::Constant(k, kNaN);
  out.normals = Points::Constant(k, 3, kNaN);
  out.bary = Points::Constant(k, 3, kNaN);
  const FaceNormals N = face_normals();
  const Eigen::RowVector3d none = Eigen::RowVector3d::Zero();
#pragma omp parallel for num_threads(thread_count(threads)) schedule(dynamic, 256)
  for (Eigen::Index i = 0; i < k; ++i) {
    const ClosestPoint c = closest_point(P.row(i), max_distance, none, -2.0);
    if (c.found) {
      out.found[i] = 1;
      out.points.row(i) = c.point;
      out.face[i] = c.face;
      out.distance[i] = c.distance;
      out.normals.row(i) = N.row(c.face);
      out.bary.row(i) = c.bary;
    }
  }
  impl_->check("querying closest points");
  return out;
}

}  // namespace bodymodel
