// Thin binding of fair_vertices() (fairing.hpp). Shapes and dtypes are checked by bodymodel.core.template_prep.
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>

#include "bindings.hpp"
#include "bodymodel/fairing.hpp"

namespace py = pybind11;

namespace bodymodel::python {

void bind_fairing(py::module_& m) {
  m.def(
      "fair_vertices",
      [](const PointsRef& V, const FacesRef& F, const Eigen::VectorXi& unknown) {
        py::gil_scoped_release release;
        return fair_vertices(V, F, unknown);
      },
      py::arg("vertices").noconvert(), py::arg("faces").noconvert(), py::arg("unknown"),
      "V with the unknown vertices placed where the uniform bi-Laplacian vanishes, the rest fixed (fairing.hpp).");
}

}  // namespace bodymodel::python
