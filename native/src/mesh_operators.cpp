// Discrete differential operators on a triangle mesh; see mesh_operators.hpp.
#include "bodymodel/mesh_operators.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <vector>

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

}  // namespace bodymodel
