// Bi-Laplacian fairing of chosen vertices; see fairing.hpp.
#include "bodymodel/fairing.hpp"

#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <string>
#include <vector>

#include "bodymodel/errors.hpp"

namespace bodymodel {

Points fair_vertices(const PointsRef& V, const FacesRef& F, const Eigen::VectorXi& unknown) {
  using Sparse = Eigen::SparseMatrix<double, Eigen::RowMajor>;
  const Eigen::Index n = V.rows();
  if (!V.allFinite()) throw InvalidInput("Fairing: the vertices hold non-finite values.");
  if (F.size() && (F.minCoeff() < 0 || F.maxCoeff() >= n))
    throw InvalidInput("Fairing: a face refers to a vertex index outside the vertex array.");
  Points out = V;
  if (unknown.size() == 0) return out;
  std::vector<int> local(static_cast<size_t>(n), -1);
  for (Eigen::Index q = 0; q < unknown.size(); ++q) {
    const int v = unknown[q];
    if (v < 0 || v >= n)
      throw InvalidInput("Fairing: unknown vertex " + std::to_string(v) + " is outside the vertex array.");
    if (local[static_cast<size_t>(v)] >= 0)
      throw InvalidInput("Fairing: unknown vertex " + std::to_string(v) + " is listed twice.");
    local[static_cast<size_t>(v)] = static_cast<int>(q);
  }
  // adjacency (each edge once per direction), then L = D - A
  std::vector<Eigen::Triplet<double>> t;
  t.reserve(static_cast<size_t>(F.rows()) * 6);
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int c = 0; c < 3; ++c) {
      const int a = F(f, c), b = F(f, (c + 1) % 3);
      if (a == b) continue;
      t.emplace_back(a, b, 1.0);
      t.emplace_back(b, a, 1.0);
    }
  Sparse A(n, n);
  A.setFromTriplets(t.begin(), t.end());
  A.coeffs().setOnes();  // an edge of two faces counts once
  t.clear();
  for (Eigen::Index i = 0; i < n; ++i) {
    double degree = 0.0;
    for (Sparse::InnerIterator it(A, i); it; ++it) {
      t.emplace_back(i, it.col(), -1.0);
      degree += 1.0;
    }
    t.emplace_back(i, i, degree);
  }
  Sparse L(n, n);
  L.setFromTriplets(t.begin(), t.end());
  // rows of L L at the unknowns, split into the unknown columns (system) and the fixed ones (rhs)
  const Eigen::Index m = unknown.size();
  Sparse Lu(m, n);
  {
    std::vector<Eigen::Triplet<double>> r;
    for (Eigen::Index q = 0; q < m; ++q)
      for (Sparse::InnerIterator it(L, unknown[q]); it; ++it) r.emplace_back(q, it.col(), it.value());
    Lu.setFromTriplets(r.begin(), r.end());
  }
  const Sparse M = Lu * L;
  std::vector<Eigen::Triplet<double>> s;
  Points rhs = Points::Zero(m, 3);
  for (Eigen::Index q = 0; q < m; ++q)
    for (Sparse::InnerIterator it(M, q); it; ++it) {
      const int c = local[static_cast<size_t>(it.col())];
      if (c >= 0)
        s.emplace_back(q, c, it.value());
      else
        rhs.row(q) -= it.value() * V.row(it.col());
    }
  Eigen::SparseMatrix<double> S(m, m);
  S.setFromTriplets(s.begin(), s.end());
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(S);
  if (solver.info() != Eigen::Success)
    throw NumericalError("Fairing: some new vertices are not connected to the fixed surface, so their "
                         "positions are undetermined.");
  const Points X = solver.solve(rhs);
  if (!X.allFinite() || (solver.vectorD().array() <= 0.0).any())
    throw NumericalError("Fairing: some new vertices are not connected to the fixed surface, so their "
                         "positions are undetermined.");
  for (Eigen::Index q = 0; q < m; ++q) out.row(unknown[q]) = X.row(q);
  return out;
}

}  // namespace bodymodel
