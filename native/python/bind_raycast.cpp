// Thin bindings of RayScene (raycast.hpp). Shapes/dtypes are checked by bodymodel.core.correspondence.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

#include "bindings.hpp"
#include "bodymodel/raycast.hpp"

namespace py = pybind11;

namespace bodymodel::python {


namespace {
py::array_t<bool> to_bool_array(const std::vector<std::uint8_t>& v) {
  // Explicit strides: pybind11 2.10 reads the dtype's item size from a struct numpy 2 changed.
  py::array_t<bool> a({static_cast<py::ssize_t>(v.size())}, {static_cast<py::ssize_t>(sizeof(bool))});
  auto r = a.mutable_unchecked<1>();
  for (size_t i = 0; i < v.size(); ++i) r(static_cast<py::ssize_t>(i)) = v[i] != 0;
  return a;
}
}  // namespace

void bind_raycast(py::module_& m) {
  const double inf = std::numeric_limits<double>::infinity();
  py::class_<RayScene>(m, "RayScene",
                       "Embree BVH of a triangle mesh, built once: vertices (n,3) float64, faces (m,3) int32.")
      .def(py::init<const PointsRef&, const FacesRef&>(), py::arg("vertices").noconvert(),
           py::arg("faces").noconvert(), py::call_guard<py::gil_scoped_release>())
      .def(
          "intersect_lines",
          [](const RayScene& s, const PointsRef& O, const PointsRef& D, double max_distance, int threads) {
            LineHits h;
            {
              py::gil_scoped_release release;
              h = s.intersect_lines(O, D, max_distance, threads);
            }
            py::dict d;
            d["hit"] = to_bool_array(h.hit);
            d["t"] = std::move(h.t);
            d["points"] = std::move(h.points);
            d["face"] = std::move(h.face);
            d["normals"] = std::move(h.normals);
            return d;
          },
          py::arg("origins").noconvert(), py::arg("directions").noconvert(), py::arg("max_distance") = inf,
          py::arg("threads") = 0,
          "Nearest intersection of each whole line (both directions); t is signed along the unit direction.")
      .def(
          "cast_rays",
          [](const RayScene& s, const PointsRef& O, const PointsRef& D, double max_distance) {
            if (O.rows() != D.rows())   // D.row(i) below must exist for every origin
              throw std::invalid_argument("origins and directions must have the same number of rows; give one "
                                          "direction per origin.");
            if (std::isnan(max_distance) || max_distance < 0.0)
              throw std::invalid_argument("max_distance must be a non-negative number (use infinity for no bound).");
            const Eigen::Index k = O.rows();
            std::vector<std::uint8_t> hit(static_cast<size_t>(k), 0);
            Eigen::VectorXd t = Eigen::VectorXd::Constant(k, std::numeric_limits<double>::quiet_NaN());
            Points points = Points::Constant(k, 3, std::numeric_limits<double>::quiet_NaN());
            Eigen::VectorXi face = Eigen::VectorXi::Constant(k, -1);
            {
              py::gil_scoped_release release;
              for (Eigen::Index i = 0; i < k; ++i) {
                const Eigen::RowVector3d d = D.row(i).normalized();
                const LineHit h = s.cast(O.row(i), d, max_distance);
                if (!h.hit) continue;
                hit[static_cast<size_t>(i)] = 1;
                t(i) = h.t;
                points.row(i) = h.point;
                face(i) = h.face;
              }
            }
            py::dict d;
            d["hit"] = to_bool_array(hit);
            d["t"] = std::move(t);
            d["points"] = std::move(points);
            d["face"] = std::move(face);
            return d;
          },
          py::arg("origins").noconvert(), py::arg("directions").noconvert(), py::arg("max_distance") = inf,
          "First hit in front of each origin (t in [0, max_distance] along the unit direction).")
      .def(
          "closest_points",
          [](const RayScene& s, const PointsRef& P, double max_distance, int threads) {
            ClosestHits h;
            {
              py::gil_scoped_release release;
              h = s.closest_points(P, max_distance, threads);
            }
            py::dict d;
            d["found"] = to_bool_array(h.found);
            d["points"] = std::move(h.points);
            d["face"] = std::move(h.face);
            d["distance"] = std::move(h.distance);
            d["normals"] = std::move(h.normals);
            d["bary"] = std::move(h.bary);
            return d;
          },
          py::arg("points").noconvert(), py::arg("max_distance") = inf, py::arg("threads") = 0,
          "Exact closest surface point of each query point within max_distance, with its face and "
          "barycentric coordinates in that face (NaN / -1 where none lies within max_distance).")
      .def_property_readonly("n_vertices", &RayScene::n_vertices)
      .def_property_readonly("n_faces", &RayScene::n_faces);
}

}  // namespace bodymodel::python
