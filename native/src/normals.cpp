#include "bodymodel/normals.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <sstream>
#include <vector>

#include "bodymodel/errors.hpp"
#include "bodymodel/mesh_operators.hpp"  // coincident_vertices_merged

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

OrientedFaces orient_outward(const PointsRef& V, const FacesRef& F) {
  constexpr double kPi = 3.14159265358979323846;
  const Eigen::Index nf = F.rows(), nv = V.rows();
  OrientedFaces out;
  out.faces = F;
  if (nf == 0) return out;
  for (Eigen::Index f = 0; f < nf; ++f)
    for (int c = 0; c < 3; ++c)
      if (F(f, c) < 0 || F(f, c) >= nv) {
        std::ostringstream msg;
        msg << "face " << f << " refers to vertex " << F(f, c) << ", but the mesh has " << nv << " vertices.";
        throw InvalidInput(msg.str());
      }
  const Faces C = coincident_vertices_merged(V, F);
  // Every edge (a < b) of a face with three distinct corners, listed under a with its direction.
  struct Half {
    int other, slot;  // slot = 3 face + corner (the edge from that corner to the next)
    bool forward;     // the face runs a -> b
  };
  std::vector<int> start(static_cast<size_t>(nv) + 1, 0);
  const auto valid = [&](Eigen::Index f) { return C(f, 0) != C(f, 1) && C(f, 1) != C(f, 2) && C(f, 0) != C(f, 2); };
  for (Eigen::Index f = 0; f < nf; ++f)
    if (valid(f))
      for (int c = 0; c < 3; ++c) ++start[static_cast<size_t>(std::min(C(f, c), C(f, (c + 1) % 3))) + 1];
  for (size_t v = 0; v < static_cast<size_t>(nv); ++v) start[v + 1] += start[v];
  std::vector<Half> half(static_cast<size_t>(start.back()));
  {
    std::vector<int> fill(start.begin(), start.end() - 1);
    for (Eigen::Index f = 0; f < nf; ++f) {
      if (!valid(f)) continue;
      for (int c = 0; c < 3; ++c) {
        const int a = C(f, c), b = C(f, (c + 1) % 3);
        half[static_cast<size_t>(fill[static_cast<size_t>(std::min(a, b))]++)] =
            Half{std::max(a, b), static_cast<int>(3 * f + c), a < b};
      }
    }
  }
  // Across each edge exactly two faces share: the other face, and whether one must be turned to
  // agree with the other (both run the edge the same way). -1: a rim or a non-manifold edge.
  std::vector<int> nbr(static_cast<size_t>(3 * nf), -1);
  std::vector<std::uint8_t> must_turn(static_cast<size_t>(3 * nf), 0);
  for (size_t v = 0; v + 1 < start.size(); ++v) {
    const int b0 = start[v], b1 = start[v + 1];
    for (int i = b0; i < b1; ++i) {   // a vertex's list is short: pair by a scan, not a sort
      const Half& x = half[static_cast<size_t>(i)];
      int match = -1, count = 0;
      for (int j = b0; j < b1; ++j)
        if (j != i && half[static_cast<size_t>(j)].other == x.other) {
          match = j;
          ++count;
        }
      if (count != 1) continue;
      const Half& y = half[static_cast<size_t>(match)];
      nbr[static_cast<size_t>(x.slot)] = y.slot / 3;
      must_turn[static_cast<size_t>(x.slot)] = x.forward == y.forward;
    }
  }
  // Each piece wound like its first face, then turned out as a whole if it is inside out.
  std::vector<std::int8_t> turned(static_cast<size_t>(nf), -1);  // -1: not reached yet
  std::vector<int> piece, stack;
  for (Eigen::Index seed = 0; seed < nf; ++seed) {
    if (turned[static_cast<size_t>(seed)] >= 0 || !valid(seed)) continue;
    ++out.pieces;
    piece.clear();
    stack.assign(1, static_cast<int>(seed));
    turned[static_cast<size_t>(seed)] = 0;
    while (!stack.empty()) {
      const int f = stack.back();
      stack.pop_back();
      piece.push_back(f);
      for (int c = 0; c < 3; ++c) {
        const int g = nbr[static_cast<size_t>(3 * f + c)];
        if (g < 0 || turned[static_cast<size_t>(g)] >= 0) continue;  // reached: a conflict is a surface with no two sides
        turned[static_cast<size_t>(g)] =
            static_cast<std::int8_t>(turned[static_cast<size_t>(f)] ^ must_turn[static_cast<size_t>(3 * f + c)]);
        stack.push_back(g);
      }
    }
    // signed volume about the piece's area-weighted centroid, and its area
    Eigen::RowVector3d centre = Eigen::RowVector3d::Zero();
    double area = 0.0;
    for (int f : piece) {
      const Eigen::RowVector3d a = V.row(F(f, 0)), b = V.row(F(f, 1)), c = V.row(F(f, 2));
      const double w = 0.5 * (b - a).cross(c - a).norm();
      centre += w * (a + b + c) / 3.0;
      area += w;
    }
    if (!(area > 0.0)) continue;
    centre /= area;
    double volume = 0.0;
    for (int f : piece) {
      const Eigen::RowVector3d a = V.row(F(f, 0)) - centre, b = V.row(F(f, 1)) - centre, c = V.row(F(f, 2)) - centre;
      const double v = a.dot(b.cross(c)) / 6.0;
      volume += turned[static_cast<size_t>(f)] ? -v : v;
    }
    // "clearly" inside out: by more than a twentieth of the volume a sphere of that area holds, on
    // a surface that nearly closes (under a tenth of its edges on a rim: a body with its holes, not
    // a shred of a few faces, whose inside is not defined)
    int rim = 0;
    for (int f : piece)
      for (int c = 0; c < 3; ++c) rim += nbr[static_cast<size_t>(3 * f + c)] < 0;
    const double sphere = std::pow(area, 1.5) / (6.0 * std::sqrt(kPi));
    if (volume < -0.05 * sphere && rim < 0.1 * 3.0 * static_cast<double>(piece.size())) {
      for (int f : piece) turned[static_cast<size_t>(f)] ^= 1;
      ++out.pieces_turned_out;
    }
  }
  for (Eigen::Index f = 0; f < nf; ++f)
    if (turned[static_cast<size_t>(f)] == 1) {
      std::swap(out.faces(f, 1), out.faces(f, 2));
      ++out.faces_turned;
    }
  return out;
}

}  // namespace bodymodel
