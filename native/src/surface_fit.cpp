// Smooth non-rigid surface fit; see surface_fit.hpp for the energy, the schedule and the matching rules.
#include "bodymodel/surface_fit.hpp"

#include <omp.h>

#include <Eigen/Geometry>
#include <Eigen/SparseCore>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>
#include <utility>
#include <vector>

#include "bodymodel/blas_threads.hpp"
#include "bodymodel/errors.hpp"
#include "bodymodel/mesh_operators.hpp"
#include "bodymodel/normals.hpp"
#include "bodymodel/refinement_inputs.hpp"
#include "bodymodel/skinning.hpp"  // graph_components
#include "bodymodel/sparse_cholesky.hpp"

namespace bodymodel {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kPi = 3.14159265358979323846;
constexpr double kAnchorWeight = 1e-6;  // weak pull to the start shape (per unit area)
using Clock = std::chrono::steady_clock;
using Sparse = Eigen::SparseMatrix<double>;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// Barycentric coordinates of a point q lying on triangle (a, b, c).
Eigen::RowVector3d barycentric(const Eigen::RowVector3d& q, const Eigen::RowVector3d& a, const Eigen::RowVector3d& b,
                               const Eigen::RowVector3d& c) {
  const Eigen::RowVector3d e0 = b - a, e1 = c - a, e2 = q - a;
  const double d00 = e0.dot(e0), d01 = e0.dot(e1), d11 = e1.dot(e1), d20 = e2.dot(e0), d21 = e2.dot(e1);
  const double den = d00 * d11 - d01 * d01;
  if (!(den > 1e-300)) return Eigen::RowVector3d(1.0, 0.0, 0.0);
  const double v = (d11 * d20 - d01 * d21) / den, w = (d00 * d21 - d01 * d20) / den;
  return Eigen::RowVector3d(1.0 - v - w, v, w);
}

}  // namespace

std::vector<std::uint8_t> faces_touching_boundary(const Faces& F) {
  // Every edge (a < b) listed under a; an edge listed once is a boundary edge. Linear in #F (each
  // vertex's list is short), where one sort of all 3 #F edges took most of a fit's scan set-up.
  const Eigen::Index nv = F.size() ? F.maxCoeff() + 1 : 0;
  std::vector<int> start(static_cast<size_t>(nv) + 1, 0);
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int c = 0; c < 3; ++c) ++start[static_cast<size_t>(std::min(F(f, c), F(f, (c + 1) % 3))) + 1];
  for (size_t v = 0; v < static_cast<size_t>(nv); ++v) start[v + 1] += start[v];
  std::vector<int> other(static_cast<size_t>(start.back())), fill(start.begin(), start.end() - 1);
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int c = 0; c < 3; ++c) {
      const int a = F(f, c), b = F(f, (c + 1) % 3);
      other[static_cast<size_t>(fill[static_cast<size_t>(std::min(a, b))]++)] = std::max(a, b);
    }
  std::vector<std::uint8_t> on_boundary(static_cast<size_t>(nv), 0), flag(static_cast<size_t>(F.rows()), 0);
  for (size_t v = 0; v < static_cast<size_t>(nv); ++v) {
    const auto first = other.begin() + start[v], last = other.begin() + start[v + 1];
    std::sort(first, last);
    for (auto i = first; i != last;) {
      auto j = i;
      while (j != last && *j == *i) ++j;
      if (j - i == 1) on_boundary[v] = on_boundary[static_cast<size_t>(*i)] = 1;
      i = j;
    }
  }
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int c = 0; c < 3; ++c)
      if (on_boundary[static_cast<size_t>(F(f, c))]) flag[static_cast<size_t>(f)] = 1;
  return flag;
}

ScanSurface scan_surface(const RayScene& scan, int threads) {
  if (threads <= 0) threads = omp_get_max_threads();
  const Points& V = scan.vertices();
  ScanSurface out;
  out.faces = coincident_vertices_merged(V, scan.faces());  // an unwelded scan's own surface
  out.rim = faces_touching_boundary(out.faces);
  out.vertex_normals = vertex_normals(V, out.faces, NormalWeighting::Mean, threads);
  out.vertex_areas = lumped_vertex_areas(V, out.faces);
  for (Eigen::Index j = 0; j < V.rows(); ++j)
    if (!(out.vertex_normals.row(j).squaredNorm() > 0.5)) out.vertex_areas[j] = 0.0;
  out.z_order = z_ordered_vertices(V, out.vertex_areas);
  return out;
}

SurfaceFitResult fit_surface(const RayScene& scan, const PointsRef& S, const FacesRef& F, const Eigen::VectorXi& lm_face,
                             const PointsRef& lm_bary, const PointsRef& lm_target, const SurfaceFitOptions& opt) {
  return fit_surface(scan, scan_surface(scan, opt.threads), S, F, lm_face, lm_bary, lm_target, opt);
}

SurfaceFitResult fit_surface(const RayScene& scan, const ScanSurface& surface, const PointsRef& S, const FacesRef& F,
                             const Eigen::VectorXi& lm_face, const PointsRef& lm_bary, const PointsRef& lm_target,
                             const SurfaceFitOptions& opt) {
  if (surface.faces.rows() != scan.n_faces() || surface.vertex_normals.rows() != scan.n_vertices() ||
      surface.vertex_areas.size() != scan.n_vertices() || surface.rim.size() != static_cast<size_t>(scan.n_faces()))
    throw InvalidInput("The scan surface given to the surface fit was made for another scan (its vertex or face count differs).");
  // ---- input checks (the Python layer checks shapes and dtypes; these guard the native entry point)
  check_template_and_landmarks(S, F, lm_face, lm_bary, lm_target, "the surface fit");
  const Eigen::Index k = S.rows(), L = lm_face.size();
  const size_t stages = opt.smoothing.size();
  if (stages == 0) throw InvalidInput("The smoothing schedule is empty; give at least one length.");
  for (size_t s = 0; s < stages; ++s) {
    if (!(opt.smoothing[s] > 0.0) || !std::isfinite(opt.smoothing[s]))
      throw InvalidInput("Every smoothing length must be a finite number > 0 (a fraction of the body's diagonal).");
    if (s && opt.smoothing[s] > opt.smoothing[s - 1])
      throw InvalidInput("The smoothing schedule goes from smooth to detailed: each length at most the one before.");
  }
  if (opt.max_distance.size() != 1 && opt.max_distance.size() != stages)
    throw InvalidInput("Give one match distance per smoothing stage, or one for all stages.");
  for (double d : opt.max_distance)
    if (!(d > 0.0) || !std::isfinite(d)) throw InvalidInput("Every match distance must be a finite number > 0.");
  if (opt.normal_scale.size() > 1 && opt.normal_scale.size() != stages)
    throw InvalidInput("Give one normal-term scale per smoothing stage, one for all stages, or none (= the match distances).");
  for (double d : opt.normal_scale)
    if (!(d > 0.0) || !std::isfinite(d)) throw InvalidInput("Every normal-term scale must be a finite number > 0.");
  if (opt.iterations_per_stage < 1) throw InvalidInput("iterations_per_stage must be at least 1.");
  if (!(opt.reverse_weight >= 0.0) || !(opt.landmark_weight >= 0.0) || !std::isfinite(opt.landmark_decay))
    throw InvalidInput("reverse_weight and landmark_weight must be >= 0, landmark_decay finite.");
  if (!(opt.max_normal_angle_deg > 0.0 && opt.max_normal_angle_deg <= 180.0))
    throw InvalidInput("max_normal_angle_deg must lie in (0, 180].");
  if (!(opt.normal_weight >= 0.0) || !std::isfinite(opt.normal_weight))
    throw InvalidInput("normal_weight must be a finite number >= 0 (0 = the closest compatible point).");

  // ---- internal frame: centred on S, unit diagonal
  const Eigen::RowVector3d centre = S.colwise().mean();
  const double diag = (S.colwise().maxCoeff() - S.colwise().minCoeff()).norm();
  if (!(diag > 0.0)) throw InvalidInput("All start-shape vertices coincide; the template is degenerate.");
  const Points s = (S.rowwise() - centre) / diag;
  const Faces Fm = F;
  const Eigen::VectorXd area = lumped_vertex_areas(s, F);
  if (!(area.sum() > 0.0)) throw InvalidInput("Every template face has zero area; the template is degenerate.");

  // ---- smoothness operator K = L' M^-1 L and the fixed pattern of the system
  // The weak pull to the start shape, per vertex: its area, or the mean area for a vertex that no
  // face uses (it has no other term and must keep its place, not make the system singular).
  Eigen::VectorXd anchor(k);
  const double mean_area = area.sum() / static_cast<double>(k);
  for (Eigen::Index i = 0; i < k; ++i) anchor[i] = kAnchorWeight * (area[i] > 0.0 ? area[i] : mean_area);
  // A piece of the template that no landmark is on (a template used as it is, with the islands a
  // scan has) is held by its matches alone, and a small one by nothing: its affine motions cost no
  // bending, and with the weak pull only its system is too ill-conditioned to factorise. It is held
  // to its start as firmly as a match would hold it (one piece, the usual template: no change).
  {
    Eigen::VectorXi ea(2 * F.rows()), eb(2 * F.rows());  // two edges per face join its corners
    for (Eigen::Index f = 0; f < F.rows(); ++f) {
      ea[2 * f] = ea[2 * f + 1] = F(f, 0);
      eb[2 * f] = F(f, 1);
      eb[2 * f + 1] = F(f, 2);
    }
    const Eigen::VectorXi piece = graph_components(static_cast<int>(k), ea, eb);  // skinning.hpp
    std::vector<std::uint8_t> held(static_cast<size_t>(k), 0);
    for (Eigen::Index l = 0; l < L; ++l) held[static_cast<size_t>(piece[F(lm_face[l], 0)])] = 1;
    for (Eigen::Index i = 0; i < k; ++i)
      if (!held[static_cast<size_t>(piece[i])]) anchor[i] = area[i] > 0.0 ? area[i] : mean_area;
  }
  const Sparse K = thin_plate_energy(s, F);  // L' M^-1 L (mesh_operators.hpp)
  Sparse Z(k, k);  // the 1-ring and the diagonal with zero values: every data term stays inside
  {
    std::vector<Eigen::Triplet<double>> t;
    t.reserve(static_cast<size_t>(F.rows()) * 9 + static_cast<size_t>(k));
    for (Eigen::Index f = 0; f < F.rows(); ++f)
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) t.emplace_back(F(f, a), F(f, b), 0.0);
    for (Eigen::Index i = 0; i < k; ++i) t.emplace_back(i, i, 0.0);  // also a vertex no face uses
    Z.setFromTriplets(t.begin(), t.end());
  }
  const Points Ks = K * s;
  // The smoothing never goes below two mean edge lengths of the template: finer than its own
  // vertices, the thin-plate term could not keep the scan's per-vertex noise out of it.
  double edge_sum = 0.0;
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int c = 0; c < 3; ++c) edge_sum += (s.row(F(f, c)) - s.row(F(f, (c + 1) % 3))).norm();
  const double min_smoothing = 2.0 * edge_sum / static_cast<double>(3 * F.rows());

  // ---- landmarks: B (#L by #k), constant B'B and B't
  Sparse BtB(k, k);
  Points Btt = Points::Zero(k, 3);
  {
    std::vector<Eigen::Triplet<double>> t;
    for (Eigen::Index l = 0; l < L; ++l) {
      const Eigen::RowVector3d target = (lm_target.row(l) - centre) / diag;
      for (int a = 0; a < 3; ++a) {
        const int va = F(lm_face[l], a);
        Btt.row(va) += lm_bary(l, a) * target;
        for (int b = 0; b < 3; ++b) t.emplace_back(va, F(lm_face[l], b), lm_bary(l, a) * lm_bary(l, b));
      }
    }
    BtB.setFromTriplets(t.begin(), t.end());
  }
  // The system alpha K + beta B'B + D on one fixed pattern (K's 2-ring, which holds every face's
  // 1-ring and so every landmark and data term): K's and B'B's values laid out on it once, and the
  // place of every diagonal entry and of every face's 3 x 3 block, so that each step writes its
  // values in place instead of sorting triplets and adding sparse matrices.
  Sparse A = K + BtB * 0.0 + Z;
  const Sparse Kp = A, Bp = K * 0.0 + BtB + Z;
  A.makeCompressed();
  const Eigen::Map<const Eigen::VectorXd> Kv(Kp.valuePtr(), Kp.nonZeros()), Bv(Bp.valuePtr(), Bp.nonZeros());
  if (Kp.nonZeros() != Bp.nonZeros() || A.nonZeros() != Kp.nonZeros())
    throw NumericalError("Surface fit: the system's pattern is inconsistent.");
  auto place = [&](int r, int c) -> Eigen::Index {  // index of (r, c) in A's values (column c)
    const int* first = A.innerIndexPtr() + A.outerIndexPtr()[c];
    const int* last = A.innerIndexPtr() + A.outerIndexPtr()[c + 1];
    const int* at = std::lower_bound(first, last, r);
    if (at == last || *at != r) throw NumericalError("Surface fit: a term falls outside the system's pattern.");
    return at - A.innerIndexPtr();
  };
  std::vector<Eigen::Index> diag_at(static_cast<size_t>(k)), face_at(static_cast<size_t>(9 * F.rows()));
  for (Eigen::Index i = 0; i < k; ++i) diag_at[static_cast<size_t>(i)] = place(static_cast<int>(i), static_cast<int>(i));
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) face_at[static_cast<size_t>(9 * f + 3 * a + b)] = place(F(f, a), F(f, b));

  const int threads = opt.threads > 0 ? opt.threads : omp_get_max_threads();
  // ---- the scan: rims, vertex normals and areas, the reverse samples
  const Points& SV = scan.vertices();
  const std::vector<std::uint8_t> no_rim;
  const std::vector<std::uint8_t>& scan_rim = opt.reject_boundary ? surface.rim : no_rim;
  const std::vector<std::uint8_t> tmpl_rim = opt.reject_boundary ? faces_touching_boundary(Fm) : std::vector<std::uint8_t>();
  std::vector<int> samples;
  Points sample_normal;
  Eigen::VectorXd sample_area;
  if (opt.reverse_weight > 0.0) {
    const Points& SN = surface.vertex_normals;
    const Eigen::Index want = opt.reverse_samples > 0 ? opt.reverse_samples : (k + 3) / 4;
    // spread evenly over the scan's surface however its density varies (a scanner's dense face and
    // hands, a coarse back) and whatever its vertex order; only vertices with a normal (the others
    // have no area in the surface)
    const Eigen::VectorXd usable_area = surface.vertex_areas / (diag * diag);
    const std::vector<AreaSample> picked = even_area_samples_along(surface.z_order, usable_area, want);
    const Eigen::Index r = static_cast<Eigen::Index>(picked.size());
    samples.resize(picked.size());
    sample_normal.resize(r, 3);
    sample_area.resize(r);
    for (Eigen::Index q = 0; q < r; ++q) {
      samples[static_cast<size_t>(q)] = picked[static_cast<size_t>(q)].vertex;
      sample_normal.row(q) = SN.row(picked[static_cast<size_t>(q)].vertex);
      sample_area[q] = picked[static_cast<size_t>(q)].area;
    }
  }
  const Eigen::Index R = static_cast<Eigen::Index>(samples.size());

  // ---- iterate
  const double min_cos = std::cos(opt.max_normal_angle_deg * kPi / 180.0);
  set_blas_threads(1);  // the factorisation's fronts are small; concurrent fits must not queue for one pool
  Points x = s;
  Eigen::VectorXd w(k), dist(k);
  Points U(k, 3);
  std::vector<std::uint8_t> r_ok(static_cast<size_t>(R), 0);
  std::vector<int> r_face(static_cast<size_t>(R), -1);  // also the next step's search hint
  std::vector<int> hint(static_cast<size_t>(k), -1);    // each vertex's last matched scan face
  Points r_bary(R, 3);
  Eigen::VectorXd r_w(R);
  SurfaceFitResult res;
  SupernodalCholesky solver;
  bool analysed = false;
  const double l0 = std::max(opt.smoothing.front(), min_smoothing);

  for (size_t stage = 0; stage < stages; ++stage) {
    const double ell = std::max(opt.smoothing[stage], min_smoothing);
    const double alpha = ell * ell * ell * ell;
    const double beta = opt.landmark_weight * std::pow(ell / l0, opt.landmark_decay);
    const double dmax = (opt.max_distance.size() == 1 ? opt.max_distance[0] : opt.max_distance[stage]) * diag;
    const double half = 0.5 * dmax;
    const std::vector<double>& ns = opt.normal_scale.empty() ? opt.max_distance : opt.normal_scale;
    const double nscale = (ns.size() == 1 ? ns[0] : ns[stage]) * diag;
    const double nw = opt.normal_weight * nscale * nscale;  // the matches' normal term, in squared scan units
    for (int it = 0; it < opt.iterations_per_stage; ++it, ++res.steps) {
      auto tm = Clock::now();
      const Points X = (x * diag).rowwise() + centre;  // current, in scan units
      const Points N = vertex_normals(X, F, NormalWeighting::Mean, threads);
#pragma omp parallel for schedule(dynamic, 256) num_threads(threads)
      for (Eigen::Index i = 0; i < k; ++i) {
        w[i] = 0.0;
        dist[i] = kNaN;
        const Eigen::RowVector3d n = N.row(i);
        if (n.squaredNorm() < 0.5) continue;
        const ClosestPoint cp = scan.closest_point(X.row(i), dmax, n, min_cos, hint[static_cast<size_t>(i)], nw);
        if (cp.found) hint[static_cast<size_t>(i)] = cp.face;
        if (!cp.found || (!scan_rim.empty() && scan_rim[static_cast<size_t>(cp.face)])) continue;
        const double r = cp.distance / half;
        w[i] = area[i] / (1.0 + r * r);
        dist[i] = cp.distance;
        U.row(i) = (cp.point - centre) / diag;
      }
      if (R > 0) {
        const RayScene tmpl(X, F);
#pragma omp parallel for schedule(dynamic, 256) num_threads(threads)
        for (Eigen::Index q = 0; q < R; ++q) {
          r_ok[q] = 0;
          const ClosestPoint cp = tmpl.closest_point(SV.row(samples[q]), dmax, sample_normal.row(q), min_cos, r_face[q], nw);
          if (!cp.found || (!tmpl_rim.empty() && tmpl_rim[static_cast<size_t>(cp.face)])) continue;
          const int f = cp.face;
          r_face[q] = f;
          r_bary.row(q) = barycentric(cp.point, X.row(F(f, 0)), X.row(F(f, 1)), X.row(F(f, 2)));
          const double r = cp.distance / half;
          r_w[q] = opt.reverse_weight * sample_area[q] / (1.0 + r * r);
          r_ok[q] = 1;
        }
      }
      res.seconds_match += seconds_since(tm);

      // -- the normal equations: alpha K + data + beta B'B + anchor, on the fixed pattern
      auto tf = Clock::now();
      Eigen::Map<Eigen::VectorXd> val(A.valuePtr(), A.nonZeros());
      val = alpha * Kv + beta * Bv;
      Points rhs = alpha * Ks + beta * Btt;
      for (Eigen::Index i = 0; i < k; ++i) {
        val[diag_at[static_cast<size_t>(i)]] += w[i] + anchor[i];
        rhs.row(i) += anchor[i] * s.row(i);
        if (w[i] > 0.0) rhs.row(i) += w[i] * U.row(i);
      }
      Eigen::Index r_matched = 0;
      for (Eigen::Index q = 0; q < R; ++q) {
        if (!r_ok[q]) continue;
        ++r_matched;
        const Eigen::RowVector3d p = (SV.row(samples[q]) - centre) / diag;
        const int f = r_face[q];
        for (int a = 0; a < 3; ++a) {
          rhs.row(F(f, a)) += r_w[q] * r_bary(q, a) * p;
          for (int b = 0; b < 3; ++b) val[face_at[static_cast<size_t>(9 * f + 3 * a + b)]] += r_w[q] * r_bary(q, a) * r_bary(q, b);
        }
      }
      if (!analysed) {  // the pattern is fixed (the template's faces): analysed once per run of scans
        solver.analyze_shared(A);
        analysed = true;
      }
      const bool factored = solver.factorize(A);
      res.seconds_factorize += seconds_since(tf);
      if (!factored) throw NumericalError("Surface fit: the normal equations could not be factorised.");
      auto ts = Clock::now();
      Points xn = solver.solve(rhs);
      res.seconds_solve += seconds_since(ts);
      if (!xn.allFinite()) throw NumericalError("Surface fit: the solve produced non-finite values.");
      x = std::move(xn);
      res.reverse_matched_fraction = R ? static_cast<double>(r_matched) / static_cast<double>(R) : 0.0;
    }
  }
  res.vertices = (x * diag).rowwise() + centre;
  res.weights = w;
  res.distance = dist;
  res.matched_fraction = static_cast<double>((w.array() > 0.0).count()) / static_cast<double>(k);
  return res;
}

}  // namespace bodymodel
