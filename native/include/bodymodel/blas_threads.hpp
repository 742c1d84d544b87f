// The BLAS's own thread pool, set per entry point.
//
// Eigen hands its large dense products to the BLAS (EIGEN_USE_BLAS; OpenBLAS in the Linux and
// Windows builds). OpenBLAS keeps one pool of threads per process. The PCA's products are large and
// use it; the fits' are the fronts of a sparse factorisation (sparse_cholesky.hpp), too small to
// gain from it (12.5k-vertex system: 30.4 ms with the pool, 27.7 ms with one thread), and `register
// --jobs N` runs N fits at once on threads of one process, whose calls then queue for that one pool:
// with two jobs on two cores the factorisations took 2x as long. So a fit runs its BLAS calls in its
// own thread, and the PCA sets the pool back to every core.
#pragma once

namespace bodymodel {

// The BLAS's thread count: n >= 1, or every OpenMP thread for n <= 0. A no-op for a BLAS other
// than OpenBLAS (Accelerate, Eigen's own kernels), which has no such pool.
void set_blas_threads(int n);
// The BLAS's thread count now, or 0 where the BLAS is not OpenBLAS.
int blas_threads();

}  // namespace bodymodel
