// The surface fit's normal equations factorised by SupernodalCholesky (native/src/sparse_cholesky.cpp,
// what the fit uses) and by Eigen's SimplicialLDLT (what it used before), alternately, in one run.
// Driven by bench/bench_factorisation.py:
//
//   bodymodel_bench_factorisation V.bin F.bin SMOOTHING REPEATS
//
// V.bin: #V x 3 float64 (row-major), F.bin: #F x 3 int32, a template; the system is the fit's at a
// smoothing length SMOOTHING (fraction of the diagonal): alpha L' M^-1 L + the data weights (each
// vertex's area) + the anchor, in the fit's internal frame. Prints one JSON object.
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <vector>

#include "bodymodel/mesh_operators.hpp"
#include "bodymodel/sparse_cholesky.hpp"

namespace {
using Sparse = Eigen::SparseMatrix<double>;
using Clock = std::chrono::steady_clock;

template <class T>
std::vector<T> read_all(const char* path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) {
    std::fprintf(stderr, "cannot read %s\n", path);
    std::exit(2);
  }
  f.seekg(0, std::ios::end);
  const auto bytes = static_cast<size_t>(f.tellg());
  f.seekg(0);
  std::vector<T> v(bytes / sizeof(T));
  f.read(reinterpret_cast<char*>(v.data()), static_cast<std::streamsize>(v.size() * sizeof(T)));
  return v;
}

double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }
}  // namespace

int main(int argc, char** argv) {
  if (argc != 5) {
    std::fprintf(stderr, "usage: %s V.bin F.bin SMOOTHING REPEATS\n", argv[0]);
    return 2;
  }
  auto vv = read_all<double>(argv[1]);
  auto ff = read_all<int>(argv[2]);
  const double ell = std::atof(argv[3]);
  const int repeats = std::max(1, std::atoi(argv[4]));
  const Eigen::Index n = static_cast<Eigen::Index>(vv.size() / 3), m = static_cast<Eigen::Index>(ff.size() / 3);
  bodymodel::Points V = Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>>(vv.data(), n, 3);
  const bodymodel::Faces F = Eigen::Map<Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>>(ff.data(), m, 3);
  const double diag = (V.colwise().maxCoeff() - V.colwise().minCoeff()).norm();
  V = (V.rowwise() - V.colwise().mean()) / diag;
  // The fit's own operators (mesh_operators.hpp), so that this solves what the fit solves.
  const Eigen::VectorXd area = bodymodel::lumped_vertex_areas(V, F);
  Sparse A = (ell * ell * ell * ell) * bodymodel::thin_plate_energy(V, F);
  for (Eigen::Index i = 0; i < n; ++i) A.coeffRef(i, i) += area[i] * (1.0 + 1e-6);
  A.makeCompressed();
  const Eigen::MatrixXd B = A * V;

  Eigen::SimplicialLDLT<Sparse> simplicial;
  bodymodel::SupernodalCholesky supernodal;
  auto t0 = Clock::now();
  simplicial.analyzePattern(A);
  const double simplicial_analyse = since(t0);
  t0 = Clock::now();
  supernodal.analyze(A);
  const double supernodal_analyse = since(t0);
  double best[2][2] = {{1e30, 1e30}, {1e30, 1e30}};  // [method][factorise, solve]
  Eigen::MatrixXd Xs, Xn;
  for (int r = 0; r < repeats; ++r)
    for (int k = 0; k < 2; ++k) {
      const int method = (r % 2 == 0) ? k : 1 - k;  // alternate which goes first
      if (method == 0) {
        t0 = Clock::now();
        simplicial.factorize(A);
        best[0][0] = std::min(best[0][0], since(t0));
        t0 = Clock::now();
        Xs = simplicial.solve(B);
        best[0][1] = std::min(best[0][1], since(t0));
      } else {
        t0 = Clock::now();
        if (!supernodal.factorize(A)) return 3;
        best[1][0] = std::min(best[1][0], since(t0));
        t0 = Clock::now();
        Xn = Eigen::MatrixXd(supernodal.solve(bodymodel::RowMatrix(B)));
        best[1][1] = std::min(best[1][1], since(t0));
      }
    }
  if (simplicial.info() != Eigen::Success) return 3;
  std::printf(
      "{\"vertices\": %ld, \"nonzeros_A\": %ld, \"nonzeros_L_simplicial\": %ld, \"entries_L_supernodal\": %ld, "
      "\"supernodes\": %ld, \"analyse_s\": [%.6f, %.6f], \"factorise_s\": [%.6f, %.6f], \"solve_s\": [%.6f, %.6f], "
      "\"solution_difference\": %.3e}\n",
      static_cast<long>(n), static_cast<long>(A.nonZeros()), static_cast<long>(simplicial.matrixL().nestedExpression().nonZeros()),
      static_cast<long>(supernodal.factor_entries()), static_cast<long>(supernodal.supernodes()), simplicial_analyse,
      supernodal_analyse, best[0][0], best[1][0], best[0][1], best[1][1], (Xs - Xn).norm() / Xs.norm());
  return 0;
}
