// Thin binding of decimate() (decimate.hpp). Shapes and dtypes are checked by bodymodel.core.template_prep.
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>

#include "bindings.hpp"
#include "bodymodel/decimate.hpp"

namespace py = pybind11;

namespace bodymodel::python {

void bind_decimate(py::module_& m) {
  m.def(
      "decimate",
      [](const PointsRef& V, const FacesRef& F, int target_vertices, double boundary_weight,
         double max_normal_turn_deg, double min_quality) {
        DecimateOptions o;
        o.target_vertices = target_vertices;
        o.boundary_weight = boundary_weight;
        o.max_normal_turn_deg = max_normal_turn_deg;
        o.min_quality = min_quality;
        DecimateResult r;
        {
          py::gil_scoped_release release;
          r = decimate(V, F, o);
        }
        py::dict d;
        d["vertices"] = std::move(r.V);
        d["faces"] = std::move(r.F);
        d["vertex_map"] = std::move(r.vertex_map);
        return d;
      },
      py::arg("vertices").noconvert(), py::arg("faces").noconvert(), py::arg("target_vertices"),
      py::arg("boundary_weight") = 100.0, py::arg("max_normal_turn_deg") = 60.0, py::arg("min_quality") = 0.05,
      "Quadric-error edge-collapse decimation to a target vertex count (see decimate.hpp).");
}

}  // namespace bodymodel::python
