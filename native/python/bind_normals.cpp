// Thin binding: vertex_normals.
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>

#include <string>

#include "bindings.hpp"
#include "bodymodel/errors.hpp"
#include "bodymodel/normals.hpp"

namespace py = pybind11;

namespace bodymodel::python {

void bind_normals(py::module_& m) {
  m.def(
      "vertex_normals",
      [](PointsRef V, FacesRef F, const std::string& weighting) {
        const NormalWeighting w = parse_normal_weighting(weighting);
        return vertex_normals(V, F, w);
      },
      py::arg("V").noconvert(), py::arg("F").noconvert(), py::arg("weighting") = "mean",
      py::call_guard<py::gil_scoped_release>(),
      "V (n,3) float64, F (m,3) int32 -> (n,3) unit vertex normals ((0,0,0) for vertices without a valid face)");
}

}  // namespace bodymodel::python
