// Normal-ray correspondence, robust acceptance, closest-point fallback and harmonic fill.
// See correspondence.hpp for the rules and the confidence formula.
#include "bodymodel/correspondence.hpp"

#include <omp.h>

#include <Eigen/Geometry>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <sstream>
#include <vector>

#include "bodymodel/errors.hpp"
#include "bodymodel/normals.hpp"

namespace bodymodel {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kPi = 3.14159265358979323846;
constexpr std::uint8_t kHit = static_cast<std::uint8_t>(CorrespondenceStatus::Hit);
constexpr std::uint8_t kFallback = static_cast<std::uint8_t>(CorrespondenceStatus::Fallback);
constexpr std::uint8_t kFilled = static_cast<std::uint8_t>(CorrespondenceStatus::Filled);
constexpr std::uint8_t kKept = static_cast<std::uint8_t>(CorrespondenceStatus::Kept);

double clamp01(double x) { return std::min(1.0, std::max(0.0, x)); }

int find_root(std::vector<int>& parent, int x) {
  while (parent[x] != x) {
    parent[x] = parent[parent[x]];
    x = parent[x];
  }
  return x;
}

}  // namespace

CorrespondenceMode parse_correspondence_mode(const std::string& s) {
  if (s == "robust") return CorrespondenceMode::Robust;
  if (s == "paper") return CorrespondenceMode::Paper;
  throw InvalidInput("mode must be \"robust\" or \"paper\", not \"" + s + "\".");
}

Correspondence correspond(const RayScene& scene, const PointsRef& W, const FacesRef& F,
                          const CorrespondenceOptions& opt) {
  const Eigen::Index k = W.rows();
  if (k == 0) throw InvalidInput("warped_vertices is empty; give the warped template's vertices.");
  for (Eigen::Index i = 0; i < k; ++i) {
    if (!W.row(i).allFinite()) {
      std::ostringstream os;
      os << "Warped vertex " << i << " has a non-finite coordinate; check the TPS warp.";
      throw InvalidInput(os.str());
    }
  }
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    for (int c = 0; c < 3; ++c) {
      if (F(f, c) < 0 || F(f, c) >= k) {
        std::ostringstream os;
        os << "Template face " << f << " refers to vertex " << F(f, c) << " but there are " << k
           << " warped vertices; warped_vertices and template_faces must come from the same template.";
        throw InvalidInput(os.str());
      }
    }
  }
  if (!std::isfinite(opt.max_distance) || opt.max_distance < 0.0)
    throw InvalidInput("max_distance must be a finite number >= 0 (0 = automatic).");
  if (!(opt.max_normal_angle_deg >= 0.0 && opt.max_normal_angle_deg <= 180.0))
    throw InvalidInput("max_normal_angle_deg must be between 0 and 180 degrees.");

  const double diag = (W.colwise().maxCoeff() - W.colwise().minCoeff()).norm();
  const double auto_distance = kAutoDistanceFraction * diag;
  const double D = opt.max_distance > 0.0 ? opt.max_distance : auto_distance;
  if (!(D > 0.0))
    throw InvalidInput("All warped vertices coincide, so the automatic max_distance is 0; pass max_distance > 0.");
  const double D_conf = D;  // distance scale of the confidence
  const double c0 = std::cos(opt.max_normal_angle_deg * kPi / 180.0);
  const double conf_den = std::max(1e-12, 1.0 - c0);
  const double cone_cos = std::cos(std::min(90.0, opt.fallback_cone_deg) * kPi / 180.0);

  Correspondence out;
  out.max_distance = D;
  if (opt.normals != nullptr && opt.normals->rows() != k)
    throw InvalidInput("normals must have one row per warped vertex.");
  const int nt = opt.threads > 0 ? opt.threads : omp_get_max_threads();
  out.normals = opt.normals != nullptr ? *opt.normals : vertex_normals(W, F, opt.normal_weighting, nt);
  out.positions = W;
  out.status = Eigen::Matrix<std::uint8_t, Eigen::Dynamic, 1>::Constant(k, kKept);
  out.confidence = Eigen::VectorXd::Zero(k);
  out.distance = Eigen::VectorXd::Constant(k, kNaN);
  const RayScene::FaceNormals FN = scene.face_normals();
  const bool robust = opt.mode == CorrespondenceMode::Robust;
  const double inf = std::numeric_limits<double>::infinity();

#pragma omp parallel for num_threads(nt) schedule(dynamic, 256)
  for (Eigen::Index i = 0; i < k; ++i) {
    const Eigen::RowVector3d n = out.normals.row(i);
    if (n.squaredNorm() == 0.0) continue;  // no valid face around it: no normal, no ray
    const Eigen::RowVector3d o = W.row(i);
    if (!robust) {
      // the nearer hit of the whole line (forward on a tie), t signed
      const LineHit best = scene.cast_line(o, n, inf);
      if (!best.hit) continue;
      const double t = best.t;
      const double c = best.normal.dot(n);
      out.positions.row(i) = best.point;
      out.status[i] = kHit;
      out.distance[i] = t;
      out.confidence[i] = clamp01(c) * clamp01(1.0 - (t / D_conf) * (t / D_conf));
      continue;
    }
    // Robust: the nearer compatible one of the first forward and the first backward hit.
    const auto [fwd, bwd] = scene.cast_both(o, n, D);
    const LineHit* best = nullptr;
    double t = kNaN, cbest = 0.0;
    if (fwd.hit) {
      const double c = fwd.normal.dot(n);
      if (c >= c0) {
        best = &fwd;
        t = fwd.t;
        cbest = c;
      }
    }
    if (bwd.hit && (!best || bwd.t < fwd.t)) {
      const double c = bwd.normal.dot(n);
      if (c >= c0) {
        best = &bwd;
        t = -bwd.t;
        cbest = c;
      }
    }
    if (best) {
      out.positions.row(i) = best->point;
      out.status[i] = kHit;
      out.distance[i] = t;
      out.confidence[i] = clamp01((cbest - c0) / conf_den) * clamp01(1.0 - (t / D) * (t / D));
      continue;
    }
    if (!opt.fallback_closest) continue;
    const ClosestPoint cp = scene.closest_point(o, D, n, c0);
    if (!cp.found) continue;
    if (opt.fallback_cone_deg >= 0.0) {
      const Eigen::RowVector3d off = cp.point - o;
      if (std::abs(off.dot(n)) < cone_cos * off.norm()) continue;
    }
    const double c = FN.row(cp.face).dot(n);
    out.positions.row(i) = cp.point;
    out.status[i] = kFallback;
    out.distance[i] = cp.distance;
    out.confidence[i] =
        0.5 * clamp01((c - c0) / conf_den) * clamp01(1.0 - (cp.distance / D) * (cp.distance / D));
  }

  if (!robust || !opt.fill) return out;

  // --- harmonic fill of the unmatched displacements -------------------------------------------
  std::vector<int> parent(k);
  std::iota(parent.begin(), parent.end(), 0);
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    for (int c = 0; c < 3; ++c) {
      const int a = find_root(parent, F(f, c)), b = find_root(parent, F(f, (c + 1) % 3));
      if (a != b) parent[a] = b;
    }
  }
  std::vector<char> has_match(k, 0);
  for (Eigen::Index i = 0; i < k; ++i)
    if (out.status[i] == kHit || out.status[i] == kFallback) has_match[find_root(parent, i)] = 1;
  std::vector<int> unknown(k, -1);
  int nu = 0;
  for (Eigen::Index i = 0; i < k; ++i) {
    if (out.status[i] == kKept && has_match[find_root(parent, i)]) unknown[i] = nu++;
  }
  if (nu == 0) return out;

  // Uniform graph Laplacian: each face adds weight 1 to each of its three edges (an interior edge
  // gets 2, a boundary edge 1). Unknown rows: sum_j w_ij (x_i - x_j) = 0 with x_j fixed when matched.
  std::vector<Eigen::Triplet<double>> trip;
  trip.reserve(static_cast<size_t>(F.rows()) * 12);
  Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(nu, 3);
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    for (int c = 0; c < 3; ++c) {
      const int a = F(f, c), b = F(f, (c + 1) % 3);
      if (a == b) continue;
      const int ua = unknown[a], ub = unknown[b];
      if (ua < 0 && ub < 0) continue;  // an edge between matched vertices adds nothing
      const Eigen::RowVector3d da = out.positions.row(a) - W.row(a);
      const Eigen::RowVector3d db = out.positions.row(b) - W.row(b);
      if (ua >= 0) {
        trip.emplace_back(ua, ua, 1.0);
        if (ub >= 0) trip.emplace_back(ua, ub, -1.0);
        else rhs.row(ua) += db;
      }
      if (ub >= 0) {
        trip.emplace_back(ub, ub, 1.0);
        if (ua >= 0) trip.emplace_back(ub, ua, -1.0);
        else rhs.row(ub) += da;
      }
    }
  }
  // A known neighbour of an unknown is always matched (an unmatched vertex in a component with a
  // match is itself an unknown), so rhs only carries matched displacements.
  Eigen::SparseMatrix<double> A(nu, nu);
  A.setFromTriplets(trip.begin(), trip.end());
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver;
  solver.compute(A);
  if (solver.info() != Eigen::Success)
    throw NumericalError("The harmonic fill could not factor its Laplacian; the template mesh may be degenerate.");
  const Eigen::MatrixXd X = solver.solve(rhs);
  if (solver.info() != Eigen::Success || !X.allFinite())
    throw NumericalError("The harmonic fill produced no finite solution; the template mesh may be degenerate.");
  for (Eigen::Index i = 0; i < k; ++i) {
    const int u = unknown[i];
    if (u < 0) continue;
    out.positions.row(i) = W.row(i) + X.row(u);
    out.status[i] = kFilled;
  }
  return out;
}

}  // namespace bodymodel
