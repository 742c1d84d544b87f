#include "bodymodel/normals.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <sstream>
#include <vector>

#include "bodymodel/errors.hpp"

namespace bodymodel {

Points vertex_normals(PointsRef V, FacesRef F, NormalWeighting weighting, int threads) {
  const Eigen::Index nv = V.rows();
  for (Eigen::Index i = 0; i < nv; ++i) {
    if (!V.row(i).allFinite()) {
      std::ostringstream msg;
      msg << "vertex " << i << " has a non-finite coordinate (NaN or infinity); fix the mesh before "
          << "computing normals.";
      throw InvalidInput(msg.str());
    }
  }
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    for (int c = 0; c < 3; ++c) {
      const int idx = F(f, c);
      if (idx < 0 || idx >= nv) {
        std::ostringstream msg;
        msg << "face " << f << " refers to vertex " << idx << ", but the mesh has " << nv
            << " vertices (valid indices are 0.." << nv - 1 << ").";
        throw InvalidInput(msg.str());
      }
    }
  }

  // Each face's unit normal, added to its corners' sums in face order: the same additions in the
  // same order whatever the thread count, so the normals do not depend on it (bit for bit). Mean
  // weighting does it in one pass (a buffer of face normals cost more than their computation);
  // Angle computes the face normals and corner angles on `threads` threads first.
  const Eigen::Index nf = F.rows();
  const int nt = std::max(1, threads);
  // The unit normal of face f, or false if it is degenerate (by topology, zero area, or a sliver
  // whose sine is at round-off level relative to its edge lengths).
  const auto face_normal = [&](Eigen::Index f, Eigen::Vector3d& u) {
    const int ia = F(f, 0), ib = F(f, 1), ic = F(f, 2);
    if (ia == ib || ib == ic || ia == ic) return false;
    const Eigen::Vector3d a = V.row(ia).transpose(), b = V.row(ib).transpose(), c = V.row(ic).transpose();
    const Eigen::Vector3d e1 = b - a, e2 = c - a;
    const Eigen::Vector3d cr = e1.cross(e2);
    const double len = cr.norm();
    const double ref = e1.squaredNorm() + e2.squaredNorm();
    if (!(len > 0.0) || len <= 1e-14 * ref) return false;
    u = cr / len;
    return true;
  };
  Points N = Points::Zero(nv, 3);
  if (weighting == NormalWeighting::Mean) {
    Eigen::Vector3d u;
    for (Eigen::Index f = 0; f < nf; ++f) {
      if (!face_normal(f, u)) continue;
      for (int k = 0; k < 3; ++k) N.row(F(f, k)) += u.transpose();
    }
  } else {
    Points un(nf, 3);
    Points corner_weight(nf, 3);
    std::vector<std::uint8_t> valid(static_cast<size_t>(nf), 0);
#pragma omp parallel for num_threads(nt) schedule(static) if (nt > 1)
    for (Eigen::Index f = 0; f < nf; ++f) {
      Eigen::Vector3d u;
      if (!face_normal(f, u)) continue;
      un.row(f) = u.transpose();
      valid[static_cast<size_t>(f)] = 1;
      const Eigen::Vector3d p[3] = {V.row(F(f, 0)).transpose(), V.row(F(f, 1)).transpose(),
                                    V.row(F(f, 2)).transpose()};
      for (int k = 0; k < 3; ++k) {
        const Eigen::Vector3d a = p[(k + 1) % 3] - p[k], b = p[(k + 2) % 3] - p[k];
        corner_weight(f, k) = std::atan2(a.cross(b).norm(), a.dot(b));
      }
    }
    for (Eigen::Index f = 0; f < nf; ++f) {
      if (!valid[static_cast<size_t>(f)]) continue;
      const Eigen::RowVector3d u = un.row(f);
      for (int k = 0; k < 3; ++k) N.row(F(f, k)) += corner_weight(f, k) * u;
    }
  }
#pragma omp parallel for num_threads(nt) schedule(static) if (nt > 1)
  for (Eigen::Index i = 0; i < nv; ++i) {
    const double len = N.row(i).norm();
    if (len > 1e-12) N.row(i) /= len;
    else N.row(i).setZero();
  }
  return N;
}

NormalWeighting parse_normal_weighting(const std::string& name) {
  if (name == "mean") return NormalWeighting::Mean;
  if (name == "angle") return NormalWeighting::Angle;
  throw InvalidInput("unknown normal weighting '" + name + "'; use 'mean' (the paper's) or 'angle'.");
}

}  // namespace bodymodel
