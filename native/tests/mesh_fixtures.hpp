// Closed-form test meshes shared by the ray and correspondence tests (header-only, inline).
#pragma once
#include <Eigen/Geometry>
#include <cmath>
#include <functional>
#include <map>
#include <utility>
#include <vector>

#include "bodymodel/raycast.hpp"
#include "bodymodel/types.hpp"

namespace bodymodel::testing {

struct TestMesh {
  Points V;
  Faces F;
};

// Axis-aligned box [-h,h]^3 (12 triangles, outward winding).
inline TestMesh box_mesh(double h) {
  TestMesh m;
  m.V.resize(8, 3);
  for (int i = 0; i < 8; ++i) m.V.row(i) << ((i & 1) ? h : -h), ((i & 2) ? h : -h), ((i & 4) ? h : -h);
  m.F.resize(12, 3);
  m.F << 0, 2, 1, 1, 2, 3,   // z = -h, normal -z
      4, 5, 6, 5, 7, 6,      // z = +h
      0, 1, 4, 1, 5, 4,      // y = -h
      2, 6, 3, 3, 6, 7,      // y = +h
      0, 4, 2, 2, 4, 6,      // x = -h
      1, 3, 5, 3, 7, 5;      // x = +h
  return m;
}

// Icosphere of radius r: icosahedron subdivided `levels` times, vertices projected to the sphere.
inline TestMesh icosphere(double r, int levels) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  std::vector<Eigen::RowVector3d> v = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                                       {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  std::vector<Eigen::Vector3i> f = {{0, 11, 5}, {0, 5, 1}, {0, 1, 7}, {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                                    {11, 10, 2}, {10, 7, 6}, {7, 1, 8}, {3, 9, 4}, {3, 4, 2}, {3, 2, 6}, {3, 6, 8},
                                    {3, 8, 9}, {4, 9, 5}, {2, 4, 11}, {6, 2, 10}, {8, 6, 7}, {9, 8, 1}};
  for (auto& p : v) p.normalize();
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      auto key = std::make_pair(std::min(a, b), std::max(a, b));
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back((v[a] + v[b]).normalized());
      mid[key] = static_cast<int>(v.size()) - 1;
      return static_cast<int>(v.size()) - 1;
    };
    std::vector<Eigen::Vector3i> g;
    for (const auto& tri : f) {
      const int a = midpoint(tri[0], tri[1]), b = midpoint(tri[1], tri[2]), c = midpoint(tri[2], tri[0]);
      g.push_back({tri[0], a, c});
      g.push_back({tri[1], b, a});
      g.push_back({tri[2], c, b});
      g.push_back({a, b, c});
    }
    f.swap(g);
  }
  TestMesh m;
  m.V.resize(static_cast<Eigen::Index>(v.size()), 3);
  for (size_t i = 0; i < v.size(); ++i) m.V.row(static_cast<Eigen::Index>(i)) = r * v[i];
  m.F.resize(static_cast<Eigen::Index>(f.size()), 3);
  for (size_t i = 0; i < f.size(); ++i) m.F.row(static_cast<Eigen::Index>(i)) = f[i].transpose();
  return m;
}

// Regular grid over [x0,x1] x [y0,y1] with z = height(x,y); winding gives normals towards +z.
// keep(cx, cy) decides per face (its centroid) whether it is kept; vertices are all kept.
inline TestMesh grid_mesh(int nx, int ny, double x0, double x1, double y0, double y1,
                          const std::function<double(double, double)>& height,
                          const std::function<bool(double, double)>& keep = nullptr) {
  TestMesh m;
  m.V.resize((nx + 1) * (ny + 1), 3);
  for (int j = 0; j <= ny; ++j)
    for (int i = 0; i <= nx; ++i) {
      const double x = x0 + (x1 - x0) * i / nx, y = y0 + (y1 - y0) * j / ny;
      m.V.row(j * (nx + 1) + i) << x, y, height(x, y);
    }
  std::vector<Eigen::Vector3i> f;
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const int a = j * (nx + 1) + i, b = a + 1, c = a + nx + 1, d = c + 1;
      const Eigen::Vector3i t1(a, b, d), t2(a, d, c);
      for (const auto& t : {t1, t2}) {
        const Eigen::RowVector3d cen = (m.V.row(t[0]) + m.V.row(t[1]) + m.V.row(t[2])) / 3.0;
        if (!keep || keep(cen[0], cen[1])) f.push_back(t);
      }
    }
  m.F.resize(static_cast<Eigen::Index>(f.size()), 3);
  for (size_t i = 0; i < f.size(); ++i) m.F.row(static_cast<Eigen::Index>(i)) = f[i].transpose();
  return m;
}

// Flip the winding of every face (normals point the other way).
inline Faces flipped(const Faces& F) {
  Faces G = F;
  G.col(1) = F.col(2);
  G.col(2) = F.col(1);
  return G;
}

// Surface points (face, barycentric) of the closest points of P on (V, F), as the product makes
// landmark anchors: through RayScene::closest_points.
inline void surface_points(const Points& V, const Faces& F, const Points& P, Eigen::VectorXi& face,
                           Points& bary) {
  const RayScene scene(V, F);
  ClosestHits h = scene.closest_points(P);
  face = h.face;
  bary = h.bary;
}

}  // namespace bodymodel::testing
