#include "bindings.hpp"

namespace bodymodel::python {

// Declared here, defined in bind_<capability>.cpp. Uncomment as each lands.
// void bind_tps(pybind11::module_& m);
void bind_raycast(pybind11::module_& m);
void bind_correspondence(pybind11::module_& m);

void bind_all(pybind11::module_& m) {
  (void)m;
  bind_raycast(m);
  bind_correspondence(m);
}

}  // namespace bodymodel::python
