// The PCA through the Gram matrix (bodymodel::pca_fit) on random data, timed: the kernel behind
// `build-model`. bench/bench_blas.py builds this twice, with Eigen's own kernels and with the
// static OpenBLAS (cmake/BodymodelBlas.cmake), and runs both alternately.
//   bodymodel_bench_pca_<blas> N D COMPONENTS REPEATS  -> one line per repeat: "wall_s cpu_s"
#include <Eigen/Core>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>

#include "bodymodel/pca.hpp"

int main(int argc, char** argv) {
  if (argc != 5) {
    std::fprintf(stderr, "usage: %s N D COMPONENTS REPEATS\n", argv[0]);
    return 2;
  }
  const int N = std::atoi(argv[1]), D = std::atoi(argv[2]), k = std::atoi(argv[3]), reps = std::atoi(argv[4]);
  std::srand(1);
  const bodymodel::RowMatrix X = bodymodel::RowMatrix::Random(N, D);
  double check = 0.0;
  for (int r = 0; r < reps; ++r) {
    const auto w0 = std::chrono::steady_clock::now();
    const std::clock_t c0 = std::clock();
    const bodymodel::PcaModel m = bodymodel::pca_fit(X, k, bodymodel::PcaMethod::Gram);
    const double cpu = double(std::clock() - c0) / CLOCKS_PER_SEC;
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
    check += m.variances.sum();
    std::printf("%.4f %.4f\n", wall, cpu);
  }
  std::fprintf(stderr, "variance sum %.12g\n", check / reps);
  return 0;
}
