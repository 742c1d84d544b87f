// Optimal-step non-rigid ICP; see nonrigid_icp.hpp for the energy, the schedule and the matching rules.
#include "bodymodel/nonrigid_icp.hpp"

#include <omp.h>

#include <Eigen/OrderingMethods>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>
#include <utility>
#include <vector>

#include "bodymodel/errors.hpp"
#include "bodymodel/normals.hpp"
#include "bodymodel/refinement_inputs.hpp"
#include "bodymodel/mesh_operators.hpp"  // coincident_vertices_merged
#include "bodymodel/surface_fit.hpp"  // faces_touching_boundary

namespace bodymodel {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kPi = 3.14159265358979323846;
constexpr double kAnchorWeight = 1e-4;  // weak pull to the start shape, against unit data weights

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

}  // namespace

void check_options(const NonrigidIcpOptions& opt) {
  if (opt.stiffness.empty()) throw InvalidInput("The stiffness schedule is empty; give at least one value.");
  for (double a : opt.stiffness)
    if (!(a > 0.0) || !std::isfinite(a)) throw InvalidInput("Every stiffness value must be a finite number > 0.");
  for (std::size_t s = 1; s < opt.stiffness.size(); ++s)
    if (opt.stiffness[s] > opt.stiffness[s - 1])
      throw InvalidInput("The stiffness schedule goes from stiff to soft: each value at most the one before.");
  if (opt.iterations_per_stage < 1) throw InvalidInput("iterations_per_stage must be at least 1.");
  if (!(opt.landmark_weight >= 0.0) || !(opt.gamma > 0.0) || !std::isfinite(opt.landmark_decay))
    throw InvalidInput("landmark_weight must be >= 0, gamma > 0 and landmark_decay finite.");
  if (!(opt.max_distance >= 0.0) || !(opt.cone_min_distance >= 0.0))
    throw InvalidInput("max_distance and cone_min_distance must be >= 0 (0 = automatic).");
  if (!(opt.max_normal_angle_deg > 0.0 && opt.max_normal_angle_deg <= 180.0) ||
      !(opt.cone_deg > 0.0 && opt.cone_deg <= 180.0))
    throw InvalidInput("max_normal_angle_deg and cone_deg must lie in (0, 180].");
  if (opt.initial_target_stages < 0) throw InvalidInput("initial_target_stages must be >= 0.");
}

NonrigidIcpResult nonrigid_icp(const RayScene& scan, const PointsRef& S, const PointsRef& Rest, const FacesRef& F,
                               const Eigen::VectorXi& lm_face, const PointsRef& lm_bary,
                               const PointsRef& lm_target, const Eigen::VectorXd& prior_weights,
                               const PointsRef& init_targets, const Eigen::VectorXd& init_weights,
                               const NonrigidIcpOptions& opt) {
  const Eigen::Index k = S.rows();
  check_template_and_landmarks(S, F, lm_face, lm_bary, lm_target, "non-rigid ICP");
  if (Rest.rows() != 0 && Rest.rows() != k)
    throw InvalidInput("The rest shape must be empty or have one row per start-shape vertex.");
  const bool have_rest = Rest.rows() == k;
  if (have_rest) check_finite_rows(Rest, "rest shape");
  const Eigen::Index L = lm_face.size();
  if (prior_weights.size() != 0 && prior_weights.size() != k)
    throw InvalidInput("prior_weights must be empty or hold one weight per template vertex.");
  if (prior_weights.size() && !(prior_weights.array() >= 0.0).all())
    throw InvalidInput("prior_weights must be finite and >= 0.");
  const bool have_init = init_targets.rows() > 0;
  if (have_init && (init_targets.rows() != k || init_weights.size() != k))
    throw InvalidInput("initial_targets must be #k by 3 and initial_weights #k (one per template vertex), or both empty.");
  if (have_init) check_finite_rows(init_targets, "initial target");
  check_options(opt);

  // ---- internal frame: centred, unit diagonal
  // (the frame of the start shape: it is in the scan's units and place, as the targets)
  const Eigen::RowVector3d centre = S.colwise().mean();
  const double diag = (S.colwise().maxCoeff() - S.colwise().minCoeff()).norm();
  if (!(diag > 0.0)) throw InvalidInput("All start-shape vertices coincide; the template is degenerate.");
  const double inv = 1.0 / diag;
  Points s;  // normalised rest shape (its own centre and diagonal: only its shape matters)
  if (have_rest) {
    const Eigen::RowVector3d rc = Rest.colwise().mean();
    const double rd = (Rest.colwise().maxCoeff() - Rest.colwise().minCoeff()).norm();
    if (!(rd > 0.0)) throw InvalidInput("All rest-shape vertices coincide; the template is degenerate.");
    s = (Rest.rowwise() - rc) / rd;
  } else {
    s = (S.rowwise() - centre) * inv;
  }
  const double max_d = opt.max_distance > 0.0 ? opt.max_distance : kNicpAutoDistanceFraction * diag;
  const double cone_min = opt.cone_min_distance > 0.0 ? opt.cone_min_distance : 0.002 * diag;
  const double on_surface = 1e-4 * diag;  // "on the scan already" (0.2 mm on a 1.75 m body)
  const double min_cos = std::cos(opt.max_normal_angle_deg * kPi / 180.0);
  const double cone_cos = opt.cone_deg >= 0.0 ? std::cos(opt.cone_deg * kPi / 180.0) : -2.0;
  const std::vector<std::uint8_t> rim = opt.reject_boundary ? faces_touching_boundary(coincident_vertices_merged(scan.vertices(), scan.faces()))
                                                             : std::vector<std::uint8_t>();

  // ---- block adjacency (self + edge neighbours), sorted per vertex
  std::vector<std::vector<int>> adj(static_cast<size_t>(k));
  for (Eigen::Index i = 0; i < k; ++i) adj[i].push_back(static_cast<int>(i));
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int c = 0; c < 3; ++c) {
      const int a = F(f, c), b = F(f, (c + 1) % 3);
      if (a == b) continue;
      adj[a].push_back(b);
      adj[b].push_back(a);
    }
  std::vector<int> degree(static_cast<size_t>(k));
  for (Eigen::Index i = 0; i < k; ++i) {
    auto& v = adj[i];
    std::sort(v.begin(), v.end());
    v.erase(std::unique(v.begin(), v.end()), v.end());
    degree[i] = static_cast<int>(v.size()) - 1;
  }
  // Fill-reducing order of the vertices: AMD on the k x k vertex graph rather than on the 4k x 4k
  // scalar matrix (the 4 unknowns of a vertex share their sparsity, and the vertex graph is 16
  // times smaller to order: ~0.1 s less per call on a 13k-vertex template, the same fill). Block b
  // of the system holds vertex order[b]; vertex i is block blk[i]. The system is assembled in that
  // order and factorised without reordering.
  std::vector<int> blk(static_cast<size_t>(k)), order(static_cast<size_t>(k));
  {
    std::vector<Eigen::Triplet<double>> trip;
    for (Eigen::Index i = 0; i < k; ++i)
      for (int j : adj[i]) trip.emplace_back(static_cast<int>(i), j, 1.0);
    Eigen::SparseMatrix<double> G(k, k);
    G.setFromTriplets(trip.begin(), trip.end());
    Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, int> pinv;
    Eigen::AMDOrdering<int> amd;
    amd(G, pinv);  // pinv.indices()[new] = old
    for (Eigen::Index b = 0; b < k; ++b) {
      order[b] = pinv.indices()[b];
      blk[order[b]] = static_cast<int>(b);
    }
  }
  std::vector<std::vector<int>> nbr(static_cast<size_t>(k));  // per block: its neighbour blocks, sorted
  for (Eigen::Index b = 0; b < k; ++b) {
    for (int j : adj[order[b]]) nbr[b].push_back(blk[j]);
    std::sort(nbr[b].begin(), nbr[b].end());
  }
  // Compressed column storage of the symmetric 4k x 4k matrix with full 4x4 blocks: column 4j+c
  // holds, for each block i in nbr[j] (sorted), rows 4i..4i+3.
  const Eigen::Index n4 = 4 * k;
  std::vector<int> outer(static_cast<size_t>(n4) + 1, 0);
  for (Eigen::Index j = 0; j < k; ++j)
    for (int b = 0; b < 4; ++b) outer[4 * j + b + 1] = outer[4 * j + b] + 4 * static_cast<int>(nbr[j].size());
  const int nnz = outer[n4];
  std::vector<int> inner(static_cast<size_t>(nnz));
  for (Eigen::Index j = 0; j < k; ++j)
    for (int b = 0; b < 4; ++b) {
      int p = outer[4 * j + b];
      for (int i : nbr[j])
        for (int a = 0; a < 4; ++a) inner[p++] = 4 * i + a;
    }
  auto block_pos = [&](int i, int j) -> int {  // index of row block i within column block j
    const auto& v = nbr[j];
    return static_cast<int>(std::lower_bound(v.begin(), v.end(), i) - v.begin());
  };
  std::vector<int> self_pos(static_cast<size_t>(k));
  for (Eigen::Index j = 0; j < k; ++j) self_pos[j] = block_pos(static_cast<int>(j), static_cast<int>(j));

  Eigen::SparseMatrix<double> A(n4, n4);
  A.resizeNonZeros(nnz);
  std::copy(outer.begin(), outer.end(), A.outerIndexPtr());
  std::copy(inner.begin(), inner.end(), A.innerIndexPtr());
  std::fill(A.valuePtr(), A.valuePtr() + nnz, 0.0);
  for (Eigen::Index j = 0; j < k; ++j)
    for (int b = 0; b < 4; ++b) A.coeffRef(4 * j + b, 4 * j + b) = 1.0;  // a non-singular pattern for the analysis
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>, Eigen::Lower, Eigen::NaturalOrdering<int>> solver;
  solver.analyzePattern(A);
  if (solver.info() != Eigen::Success) throw NumericalError("Non-rigid ICP: the symbolic analysis of the normal equations failed.");

  // landmark rows: for each landmark the 3 (vertex, coefficient-vector) pairs
  std::vector<std::array<int, 3>> lm_v(static_cast<size_t>(L));
  std::vector<std::array<Eigen::Vector4d, 3>> lm_c(static_cast<size_t>(L));
  Points lm_t(L, 3);
  for (Eigen::Index l = 0; l < L; ++l) {
    for (int c = 0; c < 3; ++c) {
      const int v = F(lm_face[l], c);
      lm_v[l][c] = blk[v];  // the block of the vertex
      lm_c[l][c] << s(v, 0), s(v, 1), s(v, 2), 1.0;
      lm_c[l][c] *= lm_bary(l, c);
    }
    lm_t.row(l) = (lm_target.row(l) - centre) * inv;
  }

  // ---- state
  Points X(n4, 3);  // per-vertex affine, identity
  X.setZero();
  for (Eigen::Index i = 0; i < k; ++i) X.block<3, 3>(4 * i, 0).setIdentity();
  const Points V0 = (S.rowwise() - centre) * inv;  // start (normalised)
  Points V = V0;  // current deformed (normalised)
  Points U = Points::Zero(k, 3);    // targets (normalised)
  Eigen::VectorXd w(k), dist(k);
  Points rhs(n4, 3);
  NonrigidIcpResult res;
  const int threads = opt.threads > 0 ? opt.threads : omp_get_max_threads();
  const double g2[4] = {1.0, 1.0, 1.0, opt.gamma * opt.gamma};
  const double alpha0 = opt.stiffness.front();

  std::vector<int> hint(static_cast<size_t>(k), -1);  // each vertex's last matched scan face: a search hint
  for (size_t stage = 0; stage < opt.stiffness.size(); ++stage) {
    const double alpha2 = opt.stiffness[stage] * opt.stiffness[stage];
    const double beta = opt.landmark_weight * std::pow(opt.stiffness[stage] / alpha0, opt.landmark_decay);
    const double beta2 = beta * beta;
    const bool use_init = have_init && static_cast<int>(stage) < opt.initial_target_stages;
    int it = 0;
    for (; it < opt.iterations_per_stage; ++it) {
      // -- data targets
      auto tm = Clock::now();
      if (use_init) {
        for (Eigen::Index i = 0; i < k; ++i) {
          U.row(i) = (init_targets.row(i) - centre) * inv;
          double wi = init_weights[i];
          if (prior_weights.size()) wi *= prior_weights[i];
          w[i] = std::isfinite(wi) && wi > 0.0 ? wi : 0.0;
          dist[i] = w[i] > 0.0 ? (U.row(i) - V.row(i)).norm() * diag : kNaN;
        }
      } else {
        const Points Vw = (V * diag).rowwise() + centre;  // current, in scan units
        const Points N = vertex_normals(Vw, F, NormalWeighting::Mean, threads);
#pragma omp parallel for schedule(dynamic, 256) num_threads(threads)
        for (Eigen::Index i = 0; i < k; ++i) {
          w[i] = 0.0;
          dist[i] = kNaN;
          const double pw = prior_weights.size() ? prior_weights[i] : 1.0;
          const Eigen::RowVector3d n = N.row(i);
          if (!(pw > 0.0) || n.squaredNorm() < 0.5) continue;
          const Eigen::RowVector3d p = Vw.row(i);
          // a vertex already on the surface (within on_surface) matches where it is, whatever the
          // normals say (sharp features, where no adjacent face is within the angle)
          const ClosestPoint here = scan.closest_point(p, on_surface, n, -2.0);
          if (here.found) {
            w[i] = pw;
            dist[i] = here.distance;
            U.row(i) = (here.point - centre) * inv;
            continue;
          }
          const ClosestPoint cp = scan.closest_point(p, max_d, n, min_cos, hint[static_cast<size_t>(i)]);
          if (!cp.found) continue;
          hint[static_cast<size_t>(i)] = cp.face;
          if (!rim.empty() && rim[static_cast<size_t>(cp.face)]) continue;
          const Eigen::RowVector3d off = cp.point - p;
          const double d = off.norm();
          if (d > cone_min && std::abs(off.dot(n)) < cone_cos * d) continue;
          w[i] = pw;
          dist[i] = d;
          U.row(i) = (cp.point - centre) * inv;
        }
      }
      res.seconds_match += seconds_since(tm);

      // -- normal equations
      auto tf = Clock::now();
      double* val = A.valuePtr();
      std::fill(val, val + nnz, 0.0);
      rhs.setZero();
      for (Eigen::Index j = 0; j < k; ++j) {  // block j = vertex order[j]
        const int vj = order[j];
        const auto& nb = nbr[j];
        for (int b = 0; b < 4; ++b) {
          const int col = outer[4 * j + b];
          for (size_t q = 0; q < nb.size(); ++q) {
            const double v = nb[q] == j ? alpha2 * g2[b] * degree[vj] : -alpha2 * g2[b];
            val[col + 4 * static_cast<int>(q) + b] += v;
          }
        }
        {
          // data, plus a weak pull (kAnchorWeight) towards the start shape so that vertices
          // without data in a part without landmarks (an isolated piece of the template) keep a
          // well-posed, non-singular system instead of an undetermined affine map
          const Eigen::Vector4d sh(s(vj, 0), s(vj, 1), s(vj, 2), 1.0);
          const int sp = self_pos[j];
          const double wj = w[vj] + kAnchorWeight;
          for (int b = 0; b < 4; ++b)
            for (int a = 0; a < 4; ++a) val[outer[4 * j + b] + 4 * sp + a] += wj * sh[a] * sh[b];
          for (int a = 0; a < 4; ++a)
            rhs.row(4 * j + a) += sh[a] * (w[vj] * U.row(vj) + kAnchorWeight * V0.row(vj));
        }
      }
      for (Eigen::Index l = 0; l < L && beta2 > 0.0; ++l) {
        for (int c = 0; c < 3; ++c) {
          const int vi = lm_v[l][c];
          for (int a = 0; a < 4; ++a) rhs.row(4 * vi + a) += beta2 * lm_c[l][c][a] * lm_t.row(l);
          for (int d = 0; d < 3; ++d) {
            const int vj = lm_v[l][d];  // column block vj, row block vi
            const int pos = block_pos(vi, vj);
            for (int b = 0; b < 4; ++b)
              for (int a = 0; a < 4; ++a)
                val[outer[4 * vj + b] + 4 * pos + a] += beta2 * lm_c[l][c][a] * lm_c[l][d][b];
          }
        }
      }
      solver.factorize(A);
      res.seconds_factorize += seconds_since(tf);
      if (solver.info() != Eigen::Success)
        throw NumericalError("Non-rigid ICP: the normal equations could not be factorised (too few matches for the stiffness?).");
      auto ts = Clock::now();
      X = solver.solve(rhs);
      res.seconds_solve += seconds_since(ts);
      if (!X.allFinite()) throw NumericalError("Non-rigid ICP: the solve produced non-finite values.");

      Points Vn(k, 3);
      for (Eigen::Index i = 0; i < k; ++i)
        Vn.row(i) = s.row(i) * X.block<3, 3>(4 * blk[i], 0) + X.row(4 * blk[i] + 3);
      const double motion = (Vn - V).rowwise().norm().mean();
      V = std::move(Vn);
      if (motion < opt.tolerance) {
        ++it;
        break;
      }
    }
    res.iterations.push_back(it);
  }
  res.vertices = (V * diag).rowwise() + centre;
  res.weights = w;
  res.distance = dist;
  res.matched_fraction = static_cast<double>((w.array() > 0.0).count()) / static_cast<double>(k);
  return res;
}

}  // namespace bodymodel
