// See blas_threads.hpp.
#include "bodymodel/blas_threads.hpp"

#include <omp.h>

#ifdef BODYMODEL_OPENBLAS
extern "C" void openblas_set_num_threads(int num_threads);
extern "C" int openblas_get_num_threads(void);
#endif

namespace bodymodel {

void set_blas_threads(int n) {
#ifdef BODYMODEL_OPENBLAS
  const int want = n >= 1 ? n : omp_get_max_threads();
  if (openblas_get_num_threads() != want) openblas_set_num_threads(want);
#else
  (void)n;
#endif
}

int blas_threads() {
#ifdef BODYMODEL_OPENBLAS
  return openblas_get_num_threads();
#else
  return 0;
#endif
}

}  // namespace bodymodel
