// Thin bindings of the skin-weight graph steps (skinning.hpp). Checked and called by
// bodymodel.core.skinning (which falls back to numpy when a module without them is loaded).
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>

#include "bindings.hpp"
#include "bodymodel/skinning.hpp"

namespace py = pybind11;

namespace bodymodel::python {

void bind_skinning(py::module_& m) {
  m.def("segment_distances", &segment_distances, py::arg("points").noconvert(), py::arg("heads").noconvert(),
        py::arg("tails").noconvert(), py::call_guard<py::gil_scoped_release>(),
        "points (n,3), heads (B,3), tails (B,3) float64 -> (n,B): distance of each point to each segment");
  m.def("mesh_edges", &mesh_edges, py::arg("faces").noconvert(), py::arg("n"), py::call_guard<py::gil_scoped_release>(),
        "faces (m,3) int32, n -> (E,2) int32: the undirected edges (a < b) of the triangles, each once, sorted");
  m.def("graph_components", &graph_components, py::arg("n"), py::arg("ea").noconvert(), py::arg("eb").noconvert(),
        py::call_guard<py::gil_scoped_release>(),
        "n, ea (E,) int32, eb (E,) int32 -> (n,) int32: each vertex's component, named by its smallest vertex index");
  m.def("propagate_labels", &propagate_labels, py::arg("labels").noconvert(), py::arg("ea").noconvert(),
        py::arg("eb").noconvert(), py::arg("max_iterations") = 10000, py::call_guard<py::gil_scoped_release>(),
        "labels (n,) int32 (-1 unknown) -> (n,) int32: unknown vertices filled layer by layer with the smallest "
        "label of their labelled neighbours");
  m.def("diffuse_labels", &diffuse_labels, py::arg("labels").noconvert(), py::arg("n_labels"),
        py::arg("ea").noconvert(), py::arg("eb").noconvert(), py::arg("iterations"), py::arg("threads") = 0,
        py::call_guard<py::gil_scoped_release>(),
        "labels (n,) int32 in [0, n_labels) -> (n, n_labels) float32: one-hot labels after `iterations` steps of "
        "W_i <- W_i / 2 + (sum of the neighbours' W) / (2 deg_i)");
}

}  // namespace bodymodel::python
