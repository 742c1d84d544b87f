// Thin bindings: SubdivisionSurface (Catmull-Clark operators), cage_laplacian, CageFit.
// Sparse operators cross as CSR parts (data, indices, indptr, shape) with explicit strides (pybind11
// 2.10's own sparse caster sizes arrays wrongly under numpy 2, and it would need scipy here);
// bodymodel/core/subdivision.py makes scipy.sparse.csr_matrix of them and holds the checks.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <memory>
#include <string>

#include "bindings.hpp"
#include "bodymodel/errors.hpp"
#include "bodymodel/subdivision.hpp"

namespace py = pybind11;

namespace bodymodel::python {
namespace {

using IntArray = py::array_t<int, py::array::c_style | py::array::forcecast>;

Cage make_cage(const IntArray& face_vertices, const IntArray& face_counts, int n_vertices) {
  if (face_vertices.ndim() != 1 || face_counts.ndim() != 1) {
    throw InvalidInput("face_vertices and face_counts must be flat (1-D) integer arrays.");
  }
  Cage c;
  c.n_vertices = n_vertices;
  c.face_vertices.assign(face_vertices.data(), face_vertices.data() + face_vertices.size());
  c.face_counts.assign(face_counts.data(), face_counts.data() + face_counts.size());
  return c;
}

BoundaryRule parse_boundary(const std::string& s) {
  if (s == "edge_only") return BoundaryRule::EdgeOnly;
  if (s == "edge_and_corner") return BoundaryRule::EdgeAndCorner;
  throw InvalidInput("unknown boundary rule '" + s +
                     "'; use 'edge_only' (Blender's 'All', its default) or 'edge_and_corner' (Blender's 'Keep Corners').");
}

template <typename T>
py::array_t<T> copy_1d(const T* p, py::ssize_t n) {
  py::array_t<T> a({n}, {static_cast<py::ssize_t>(sizeof(T))});
  if (n > 0) std::copy(p, p + n, a.mutable_data());
  return a;
}

// CSR parts of a compressed row-major matrix: (data (nnz,) float64, indices (nnz,) int32,
// indptr (rows+1,) int32, (rows, cols)).
py::tuple csr_parts(const SparseMatrix& M) {
  SparseMatrix C = M;
  C.makeCompressed();
  const py::ssize_t nnz = C.nonZeros();
  return py::make_tuple(copy_1d<double>(C.valuePtr(), nnz), copy_1d<int>(C.innerIndexPtr(), nnz),
                        copy_1d<int>(C.outerIndexPtr(), static_cast<py::ssize_t>(C.rows()) + 1),
                        py::make_tuple(C.rows(), C.cols()));
}

std::string boundary_name(BoundaryRule b) { return b == BoundaryRule::EdgeOnly ? "edge_only" : "edge_and_corner"; }

}  // namespace

void bind_subdivision(py::module_& m) {
  py::class_<SubdivisionSurface>(m, "SubdivisionSurface",
                                 "Uniform Catmull-Clark refinement of a polygon cage as sparse operators.")
      .def(py::init([](const IntArray& face_vertices, const IntArray& face_counts, int n_vertices, int level,
                       const std::string& boundary, bool limit) {
             Cage c = make_cage(face_vertices, face_counts, n_vertices);
             SubdivisionOptions o;
             o.level = level;
             o.boundary = parse_boundary(boundary);
             o.limit = limit;
             py::gil_scoped_release release;
             return SubdivisionSurface::build(c, o);
           }),
           py::arg("face_vertices"), py::arg("face_counts"), py::arg("n_vertices"), py::arg("level") = 2,
           py::arg("boundary") = "edge_only", py::arg("limit") = true)
      .def("refine", &SubdivisionSurface::refine, py::arg("cage").noconvert(),
           py::call_guard<py::gil_scoped_release>(), "cage (C,3) float64 -> refined vertices (R,3) = S @ cage")
      .def("limit_positions", &SubdivisionSurface::limit_positions, py::arg("cage").noconvert(),
           py::call_guard<py::gil_scoped_release>())
      .def("limit_normals", &SubdivisionSurface::limit_normals, py::arg("cage").noconvert(),
           py::call_guard<py::gil_scoped_release>())
      .def("refine_operator_csr", [](const SubdivisionSurface& s) { return csr_parts(s.refine_operator()); })
      .def("limit_operator_csr", [](const SubdivisionSurface& s) { return csr_parts(s.limit_operator()); })
      .def("limit_du_operator_csr", [](const SubdivisionSurface& s) { return csr_parts(s.limit_du_operator()); })
      .def("limit_dv_operator_csr", [](const SubdivisionSurface& s) { return csr_parts(s.limit_dv_operator()); })
      .def_property_readonly("refined_quads", &SubdivisionSurface::refined_quads)
      .def_property_readonly("refined_triangles", &SubdivisionSurface::refined_triangles)
      .def_property_readonly("level", &SubdivisionSurface::level)
      .def_property_readonly("n_cage_vertices", &SubdivisionSurface::n_cage_vertices)
      .def_property_readonly("n_refined_vertices", &SubdivisionSurface::n_refined_vertices)
      .def_property_readonly("has_limit", &SubdivisionSurface::has_limit)
      .def_property_readonly("boundary", [](const SubdivisionSurface& s) { return boundary_name(s.boundary()); });

  m.def(
      "cage_laplacian",
      [](const IntArray& face_vertices, const IntArray& face_counts, int n_vertices) {
        return csr_parts(cage_laplacian(make_cage(face_vertices, face_counts, n_vertices)));
      },
      py::arg("face_vertices"), py::arg("face_counts"), py::arg("n_vertices"),
      "uniform graph Laplacian (C,C) of the cage edges as CSR parts (data, indices, indptr, shape)");

  py::class_<CageFit>(m, "CageFit",
                      "argmin_C |S C - X|^2 + mu |Lap (C - prior)|^2, factorised once, solved many times.")
      .def(py::init([](const SubdivisionSurface& surface, const IntArray& face_vertices, const IntArray& face_counts,
                       int n_vertices, double mu) {
             Cage c = make_cage(face_vertices, face_counts, n_vertices);
             py::gil_scoped_release release;
             return std::make_unique<CageFit>(surface.refine_operator(), cage_laplacian(c), mu);
           }),
           py::arg("surface"), py::arg("face_vertices"), py::arg("face_counts"), py::arg("n_vertices"), py::arg("mu"),
           "the fit of surface's refinement operator with the cage's uniform Laplacian")
      .def(
          "solve", [](const CageFit& self, PointsRef targets) { return self.solve(targets); },
          py::arg("targets").noconvert(), py::call_guard<py::gil_scoped_release>(),
          "targets (R,3) float64 -> cage (C,3)")
      .def(
          "solve", [](const CageFit& self, PointsRef targets, PointsRef prior) { return self.solve(targets, prior); },
          py::arg("targets").noconvert(), py::arg("prior").noconvert(), py::call_guard<py::gil_scoped_release>(),
          "targets (R,3), prior (C,3) float64 -> cage (C,3)")
      .def_property_readonly("mu", &CageFit::mu)
      .def_property_readonly("n_cage_vertices", &CageFit::n_cage_vertices)
      .def_property_readonly("n_targets", &CageFit::n_targets);
}

}  // namespace bodymodel::python
