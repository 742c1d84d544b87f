#include "bindings.hpp"

namespace bodymodel::python {

// Each is defined in its bind_<capability>.cpp.
void bind_tps(pybind11::module_& m);
void bind_normals(pybind11::module_& m);
void bind_pca(pybind11::module_& m);  // pca + generalized Procrustes
void bind_raycast(pybind11::module_& m);
void bind_correspondence(pybind11::module_& m);
void bind_nonrigid_icp(pybind11::module_& m);
void bind_surface_fit(pybind11::module_& m);
void bind_skinning(pybind11::module_& m);
void bind_decimate(pybind11::module_& m);
void bind_fairing(pybind11::module_& m);
void bind_subdivision(pybind11::module_& m);

void bind_all(pybind11::module_& m) {
  bind_tps(m);
  bind_normals(m);
  bind_pca(m);
  bind_raycast(m);
  bind_correspondence(m);
  bind_nonrigid_icp(m);
  bind_surface_fit(m);
  bind_skinning(m);
  bind_decimate(m);
  bind_fairing(m);
  bind_subdivision(m);
}

}  // namespace bodymodel::python
