// Discrete differential operators on a triangle mesh; see mesh_operators.hpp.
#include "bodymodel/mesh_operators.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numeric>
#include <vector>

#include "bodymodel/errors.hpp"

namespace bodymodel {

Eigen::VectorXd lumped_vertex_areas(const PointsRef& V, const FacesRef& F) {
  Eigen::VectorXd a = Eigen::VectorXd::Zero(V.rows());
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    const Eigen::RowVector3d e1 = V.row(F(f, 1)) - V.row(F(f, 0)), e2 = V.row(F(f, 2)) - V.row(F(f, 0));
    const double third = e1.cross(e2).norm() / 6.0;
    for (int c = 0; c < 3; ++c) a[F(f, c)] += third;
  }
  return a;
}

Eigen::SparseMatrix<double> cotangent_laplacian(const PointsRef& V, const FacesRef& F) {
  std::vector<Eigen::Triplet<double>> t;
  t.reserve(static_cast<size_t>(F.rows()) * 12);
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    for (int c = 0; c < 3; ++c) {
      const int i = F(f, c), j = F(f, (c + 1) % 3), o = F(f, (c + 2) % 3);
      const Eigen::RowVector3d e1 = V.row(i) - V.row(o), e2 = V.row(j) - V.row(o);
      const double cr = e1.cross(e2).norm();
      const double w = std::clamp(cr > 1e-300 ? 0.5 * e1.dot(e2) / cr : 0.0, 0.0, 1e3);
      t.emplace_back(i, j, -w);
      t.emplace_back(j, i, -w);
      t.emplace_back(i, i, w);
      t.emplace_back(j, j, w);
    }
  }
  Eigen::SparseMatrix<double> L(V.rows(), V.rows());
  L.setFromTriplets(t.begin(), t.end());
  return L;
}

Eigen::SparseMatrix<double> thin_plate_energy(const PointsRef& V, const FacesRef& F) {
  const Eigen::Index k = V.rows();
  const Eigen::VectorXd area = lumped_vertex_areas(V, F);
  const double floor = k > 0 ? 1e-6 * area.sum() / static_cast<double>(k) : 0.0;
  Eigen::VectorXd minv(k);
  for (Eigen::Index i = 0; i < k; ++i) minv[i] = floor > 0.0 ? 1.0 / std::max(area[i], floor) : 0.0;
  const Eigen::SparseMatrix<double> L = cotangent_laplacian(V, F);
  return Eigen::SparseMatrix<double>(L.transpose()) * minv.asDiagonal() * L;
}

Faces coincident_vertices_merged(const PointsRef& V, const FacesRef& F) {
  const Eigen::Index n = V.rows();
  struct Key {
    double x, y, z;
    int index;
  };
  std::vector<Key> keys(static_cast<size_t>(n));
  for (Eigen::Index j = 0; j < n; ++j) keys[static_cast<size_t>(j)] = Key{V(j, 0), V(j, 1), V(j, 2), static_cast<int>(j)};
  std::sort(keys.begin(), keys.end(), [](const Key& a, const Key& b) {
    if (a.x != b.x) return a.x < b.x;
    if (a.y != b.y) return a.y < b.y;
    if (a.z != b.z) return a.z < b.z;
    return a.index < b.index;
  });
  std::vector<int> canonical;
  for (size_t r = 1; r < keys.size(); ++r) {
    const Key &k = keys[r], &p = keys[r - 1];
    if (k.x != p.x || k.y != p.y || k.z != p.z) continue;
    if (canonical.empty()) {
      canonical.resize(static_cast<size_t>(n));
      std::iota(canonical.begin(), canonical.end(), 0);
    }
    canonical[static_cast<size_t>(k.index)] = canonical[static_cast<size_t>(p.index)];
  }
  Faces out = F;
  if (canonical.empty()) return out;  // no position repeats
  for (Eigen::Index f = 0; f < out.rows(); ++f)
    for (int c = 0; c < 3; ++c) {
      const int v = out(f, c);
      if (v >= 0 && v < n) out(f, c) = canonical[static_cast<size_t>(v)];
    }
  return out;
}

namespace {
// The 21 low bits of x spread to every third bit (for a 63-bit Morton code).
std::uint64_t spread_bits(std::uint64_t x) {
  x &= 0x1fffff;
  x = (x | x << 32) & 0x1f00000000ffffULL;
  x = (x | x << 16) & 0x1f0000ff0000ffULL;
  x = (x | x << 8) & 0x100f00f00f00f00fULL;
  x = (x | x << 4) & 0x10c30c30c30c30c3ULL;
  x = (x | x << 2) & 0x1249249249249249ULL;
  return x;
}
}  // namespace

std::vector<int> z_ordered_vertices(const PointsRef& V, const Eigen::VectorXd& area) {
  const Eigen::Index n = std::min<Eigen::Index>(V.rows(), area.size());
  std::vector<int> order;
  Eigen::RowVector3d lo = Eigen::RowVector3d::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
  for (Eigen::Index j = 0; j < n; ++j) {
    if (!(area[j] > 0.0) || !std::isfinite(area[j]) || !V.row(j).allFinite()) continue;
    order.push_back(static_cast<int>(j));
    lo = lo.cwiseMin(V.row(j));
    hi = hi.cwiseMax(V.row(j));
  }
  if (order.empty()) return order;
  const Eigen::RowVector3d scale = (hi - lo).cwiseMax(1e-300).cwiseInverse() * 2097151.0;
  std::vector<std::uint64_t> code(static_cast<size_t>(n), 0);
  for (int j : order) {
    const Eigen::RowVector3d q = (V.row(j) - lo).cwiseProduct(scale);
    code[static_cast<size_t>(j)] = spread_bits(static_cast<std::uint64_t>(q[0])) |
                                   spread_bits(static_cast<std::uint64_t>(q[1])) << 1 |
                                   spread_bits(static_cast<std::uint64_t>(q[2])) << 2;
  }
  std::sort(order.begin(), order.end(), [&](int a, int b) {
    return code[static_cast<size_t>(a)] != code[static_cast<size_t>(b)] ? code[static_cast<size_t>(a)] < code[static_cast<size_t>(b)] : a < b;
  });
  return order;
}

std::vector<AreaSample> even_area_samples_along(const std::vector<int>& order, const Eigen::VectorXd& area,
                                                Eigen::Index count) {
  std::vector<AreaSample> out;
  if (count <= 0 || order.empty()) return out;
  double total = 0.0;  // summed in curve order: the same sum whatever the input order
  for (int j : order) {
    if (j < 0 || j >= area.size()) throw InvalidInput("even_area_samples_along: a vertex of the order has no area.");
    total += area[j];
  }
  const double step = total / static_cast<double>(count);
  double acc = 0.0, next = 0.5 * step;
  for (int j : order) {
    acc += area[j];
    int steps = 0;
    for (; next < acc; next += step) ++steps;
    if (steps > 0) out.push_back({j, steps * step});
  }
  return out;
}

std::vector<AreaSample> even_area_samples(const PointsRef& V, const Eigen::VectorXd& area, Eigen::Index count) {
  if (count <= 0) return {};
  return even_area_samples_along(z_ordered_vertices(V, area), area, count);
}

}  // namespace bodymodel
