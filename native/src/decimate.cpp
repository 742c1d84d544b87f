// Quadric-error edge-collapse decimation; see decimate.hpp for the rules.
#include "bodymodel/decimate.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <queue>
#include <sstream>
#include <vector>

#include "bodymodel/errors.hpp"

namespace bodymodel {
namespace {

constexpr double kPi = 3.14159265358979323846;
using Vec3 = Eigen::Vector3d;
using Mat4 = Eigen::Matrix4d;

struct Candidate {
  double cost;
  int u, v;
  unsigned vu, vv;
  bool operator>(const Candidate& o) const {
    if (cost != o.cost) return cost > o.cost;
    if (u != o.u) return u > o.u;
    return v > o.v;
  }
};

Mat4 plane_quadric(const Vec3& n, const Vec3& p, double weight) {
  Eigen::Vector4d q(n.x(), n.y(), n.z(), -n.dot(p));
  return weight * q * q.transpose();
}

double tri_quality(const Vec3& a, const Vec3& b, const Vec3& c) {
  const double area2 = (b - a).cross(c - a).norm();  // 2 x area
  const double s = (b - a).squaredNorm() + (c - b).squaredNorm() + (a - c).squaredNorm();
  return s > 0.0 ? 2.0 * std::sqrt(3.0) * area2 / s : 0.0;  // 1 for an equilateral triangle
}

struct Mesh {
  std::vector<Vec3> pos;
  std::vector<Mat4> Q;
  std::vector<std::array<int, 3>> face;
  std::vector<char> face_alive, vert_alive;
  std::vector<std::vector<int>> vfaces;
  std::vector<unsigned> version;
  std::vector<int> merged_into;

  void clean(int v) {
    auto& l = vfaces[v];
    l.erase(std::remove_if(l.begin(), l.end(), [&](int f) { return !face_alive[f]; }), l.end());
  }
  bool has(int f, int v) const { return face[f][0] == v || face[f][1] == v || face[f][2] == v; }
  std::vector<int> ring(int v) {
    clean(v);
    std::vector<int> r;
    for (int f : vfaces[v])
      for (int c = 0; c < 3; ++c)
        if (face[f][c] != v) r.push_back(face[f][c]);
    std::sort(r.begin(), r.end());
    r.erase(std::unique(r.begin(), r.end()), r.end());
    return r;
  }
  int edge_faces(int u, int v) {
    clean(u);
    int n = 0;
    for (int f : vfaces[u]) n += has(f, v);
    return n;
  }
  bool on_boundary(int v) {
    for (int w : ring(v))
      if (edge_faces(v, w) == 1) return true;
    return false;
  }
};

}  // namespace

DecimateResult decimate(const PointsRef& V, const FacesRef& F, const DecimateOptions& opt) {
  const int nv = static_cast<int>(V.rows());
  if (nv == 0 || F.rows() == 0) throw InvalidInput("decimate: the mesh is empty; give vertices and triangles.");
  if (opt.target_vertices < 4) throw InvalidInput("decimate: target_vertices must be at least 4.");
  for (int i = 0; i < nv; ++i)
    if (!V.row(i).allFinite()) {
      std::ostringstream os;
      os << "decimate: vertex " << i << " has a non-finite coordinate.";
      throw InvalidInput(os.str());
    }
  Mesh m;
  m.pos.resize(nv);
  for (int i = 0; i < nv; ++i) m.pos[i] = V.row(i).transpose();
  m.Q.assign(nv, Mat4::Zero());
  m.vfaces.resize(nv);
  m.vert_alive.assign(nv, 0);
  m.version.assign(nv, 0);
  m.merged_into.assign(nv, -1);
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    std::array<int, 3> t{F(f, 0), F(f, 1), F(f, 2)};
    for (int c = 0; c < 3; ++c)
      if (t[c] < 0 || t[c] >= nv) {
        std::ostringstream os;
        os << "decimate: face " << f << " refers to vertex " << t[c] << " but the mesh has " << nv << " vertices.";
        throw InvalidInput(os.str());
      }
    if (t[0] == t[1] || t[1] == t[2] || t[0] == t[2]) continue;
    const int id = static_cast<int>(m.face.size());
    m.face.push_back(t);
    m.face_alive.push_back(1);
    for (int c = 0; c < 3; ++c) {
      m.vfaces[t[c]].push_back(id);
      m.vert_alive[t[c]] = 1;
    }
  }
  // plane quadrics (area weighted)
  for (size_t f = 0; f < m.face.size(); ++f) {
    const Vec3 a = m.pos[m.face[f][0]], b = m.pos[m.face[f][1]], c = m.pos[m.face[f][2]];
    Vec3 n = (b - a).cross(c - a);
    const double len = n.norm();
    if (!(len > 0.0)) continue;
    const Mat4 K = plane_quadric(n / len, a, 0.5 * len);
    for (int k = 0; k < 3; ++k) m.Q[m.face[f][k]] += K;
  }
  // boundary quadrics
  for (size_t f = 0; f < m.face.size(); ++f) {
    const Vec3 a = m.pos[m.face[f][0]], b = m.pos[m.face[f][1]], c = m.pos[m.face[f][2]];
    Vec3 n = (b - a).cross(c - a);
    if (!(n.norm() > 0.0)) continue;
    n.normalize();
    for (int k = 0; k < 3; ++k) {
      const int u = m.face[f][k], v = m.face[f][(k + 1) % 3];
      if (m.edge_faces(u, v) != 1) continue;
      const Vec3 e = m.pos[v] - m.pos[u];
      Vec3 p = e.cross(n);
      if (!(p.norm() > 0.0)) continue;
      const Mat4 K = plane_quadric(p.normalized(), m.pos[u], opt.boundary_weight * e.squaredNorm());
      m.Q[u] += K;
      m.Q[v] += K;
    }
  }

  auto optimal = [&](int u, int v, Vec3& x) {
    const Mat4 Q = m.Q[u] + m.Q[v];
    const Eigen::Matrix3d A = Q.topLeftCorner<3, 3>();
    const Vec3 b = -Q.topRightCorner<3, 1>();
    auto cost = [&](const Vec3& p) {
      Eigen::Vector4d h(p.x(), p.y(), p.z(), 1.0);
      return std::max(0.0, h.dot(Q * h));
    };
    const double scale = A.norm();
    Eigen::FullPivLU<Eigen::Matrix3d> lu(A);
    lu.setThreshold(1e-9);
    bool ok = scale > 0.0 && lu.rank() == 3;
    if (ok) {
      x = lu.solve(b);
      // stay near the edge: a far optimum means an ill-conditioned system
      const double elen = (m.pos[u] - m.pos[v]).norm();
      ok = x.allFinite() && (x - 0.5 * (m.pos[u] + m.pos[v])).norm() <= 2.0 * elen + 1e-12;
    }
    if (!ok) {
      const Vec3 c[3] = {m.pos[u], m.pos[v], 0.5 * (m.pos[u] + m.pos[v])};
      double best = cost(c[2]);
      x = c[2];
      for (int i = 0; i < 2; ++i)
        if (cost(c[i]) < best) {
          best = cost(c[i]);
          x = c[i];
        }
    }
    return cost(x);
  };

  std::priority_queue<Candidate, std::vector<Candidate>, std::greater<Candidate>> heap;
  auto push = [&](int u, int v) {
    if (u > v) std::swap(u, v);
    Vec3 x;
    const double c = optimal(u, v, x);
    heap.push({c, u, v, m.version[u], m.version[v]});
  };
  for (size_t f = 0; f < m.face.size(); ++f)
    for (int k = 0; k < 3; ++k) {
      const int u = m.face[f][k], v = m.face[f][(k + 1) % 3];
      if (u < v || m.edge_faces(u, v) == 1) push(u, v);  // each interior edge once, boundary edges too
    }

  int alive = 0;
  for (int i = 0; i < nv; ++i) alive += m.vert_alive[i];
  const double cos_max = std::cos(opt.max_normal_turn_deg * kPi / 180.0);

  while (alive > opt.target_vertices && !heap.empty()) {
    const Candidate cd = heap.top();
    heap.pop();
    const int u = cd.u, v = cd.v;
    if (!m.vert_alive[u] || !m.vert_alive[v] || m.version[u] != cd.vu || m.version[v] != cd.vv) continue;
    const int ef = m.edge_faces(u, v);
    if (ef == 0) continue;
    // link condition
    const std::vector<int> ru = m.ring(u), rv = m.ring(v);
    std::vector<int> common;
    std::set_intersection(ru.begin(), ru.end(), rv.begin(), rv.end(), std::back_inserter(common));
    if (static_cast<int>(common.size()) != ef) continue;
    if (ef == 2 && m.on_boundary(u) && m.on_boundary(v)) continue;  // would pinch two rims together
    if (ru.size() + rv.size() <= 6) continue;                       // a tetrahedron-like remnant
    Vec3 x;
    optimal(u, v, x);
    // geometric checks on the faces that survive
    bool ok = true;
    for (int w : {u, v}) {
      for (int f : m.vfaces[w]) {
        if (m.has(f, u) && m.has(f, v)) continue;
        Vec3 p[3], q[3];
        for (int c = 0; c < 3; ++c) {
          const int id = m.face[f][c];
          p[c] = m.pos[id];
          q[c] = (id == u || id == v) ? x : m.pos[id];
        }
        const Vec3 n0 = (p[1] - p[0]).cross(p[2] - p[0]), n1 = (q[1] - q[0]).cross(q[2] - q[0]);
        const double l0 = n0.norm(), l1 = n1.norm();
        if (!(l1 > 0.0) || (l0 > 0.0 && n0.dot(n1) < cos_max * l0 * l1) || tri_quality(q[0], q[1], q[2]) < opt.min_quality) {
          ok = false;
          break;
        }
      }
      if (!ok) break;
    }
    if (!ok) continue;
    // collapse v into u
    for (int f : m.vfaces[u])
      if (m.has(f, v)) m.face_alive[f] = 0;
    for (int f : m.vfaces[v]) {
      if (!m.face_alive[f]) continue;
      for (int c = 0; c < 3; ++c)
        if (m.face[f][c] == v) m.face[f][c] = u;
      m.vfaces[u].push_back(f);
    }
    m.vfaces[v].clear();
    m.pos[u] = x;
    m.Q[u] += m.Q[v];
    m.vert_alive[v] = 0;
    m.merged_into[v] = u;
    ++m.version[u];
    ++m.version[v];
    --alive;
    m.clean(u);
    for (int w : m.ring(u)) push(u, w);
  }

  // compact
  DecimateResult r;
  std::vector<int> newid(nv, -1);
  std::vector<char> used(nv, 0);
  int nf = 0;
  for (size_t f = 0; f < m.face.size(); ++f)
    if (m.face_alive[f]) {
      ++nf;
      for (int c = 0; c < 3; ++c) used[m.face[f][c]] = 1;
    }
  int k = 0;
  for (int i = 0; i < nv; ++i)
    if (used[i]) newid[i] = k++;
  r.V.resize(k, 3);
  for (int i = 0; i < nv; ++i)
    if (used[i]) r.V.row(newid[i]) = m.pos[i].transpose();
  r.F.resize(nf, 3);
  int j = 0;
  for (size_t f = 0; f < m.face.size(); ++f)
    if (m.face_alive[f]) {
      for (int c = 0; c < 3; ++c) r.F(j, c) = newid[m.face[f][c]];
      ++j;
    }
  r.vertex_map.resize(nv);
  for (int i = 0; i < nv; ++i) {
    int w = i;
    while (m.merged_into[w] >= 0) w = m.merged_into[w];
    r.vertex_map[i] = newid[w];
  }
  return r;
}

}  // namespace bodymodel
