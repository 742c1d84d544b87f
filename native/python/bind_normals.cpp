// Thin binding: vertex_normals, orient_outward.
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
  m.def(
      "orient_outward",
      [](PointsRef V, FacesRef F) {
        OrientedFaces r;
        {
          py::gil_scoped_release release;
          r = orient_outward(V, F);
        }
        py::dict d;
        d["faces"] = std::move(r.faces);
        d["faces_turned"] = r.faces_turned;
        d["pieces"] = r.pieces;
        d["pieces_turned_out"] = r.pieces_turned_out;
        return d;
      },
      py::arg("V").noconvert(), py::arg("F").noconvert(),
      "V (n,3) float64, F (m,3) int32 -> {faces, faces_turned, pieces, pieces_turned_out}: the faces wound "
      "consistently and outward (normals.hpp)");
}

}  // namespace bodymodel::python
