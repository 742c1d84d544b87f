#include "bindings.hpp"

namespace bodymodel::python {

// Declared here, defined in bind_<capability>.cpp. Uncomment as each lands.
// void bind_tps(pybind11::module_& m);
void bind_tps(pybind11::module_& m);     // native-tps-pca
void bind_normals(pybind11::module_& m);  // native-tps-pca
void bind_pca(pybind11::module_& m);      // native-tps-pca (pca + procrustes)

void bind_all(pybind11::module_& m) {
  (void)m;
  bind_tps(m);      // native-tps-pca
  bind_normals(m);  // native-tps-pca
  bind_pca(m);      // native-tps-pca
}

}  // namespace bodymodel::python
