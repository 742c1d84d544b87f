// Thin binding of correspond() (correspondence.hpp).
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>

#include "bindings.hpp"
#include "bodymodel/correspondence.hpp"

namespace py = pybind11;

namespace bodymodel::python {

void bind_correspondence(py::module_& m) {
  m.def(
      "correspond",
      [](const RayScene& scene, const PointsRef& W, const FacesRef& F, const std::string& mode,
         double max_distance, double max_normal_angle_deg, bool fallback_closest, bool fill,
         const std::string& normal_weighting, int threads, double fallback_cone_deg, py::object normals) {
        CorrespondenceOptions o;
        o.mode = parse_correspondence_mode(mode);
        o.normal_weighting = parse_normal_weighting(normal_weighting);
        o.max_distance = max_distance;
        o.max_normal_angle_deg = max_normal_angle_deg;
        o.fallback_closest = fallback_closest;
        o.fill = fill;
        o.threads = threads;
        o.fallback_cone_deg = fallback_cone_deg;
        Points N;
        if (!normals.is_none()) {
          N = normals.cast<Points>();
          o.normals = &N;
        }
        Correspondence c;
        {
          py::gil_scoped_release release;
          c = correspond(scene, W, F, o);
        }
        py::array_t<std::uint8_t> status({static_cast<py::ssize_t>(c.status.size())},
                                         {static_cast<py::ssize_t>(sizeof(std::uint8_t))});
        auto r = status.mutable_unchecked<1>();
        for (Eigen::Index i = 0; i < c.status.size(); ++i) r(i) = c.status[i];
        py::dict d;
        d["positions"] = std::move(c.positions);
        d["status"] = status;
        d["confidence"] = std::move(c.confidence);
        d["distance"] = std::move(c.distance);
        d["normals"] = std::move(c.normals);
        d["max_distance"] = c.max_distance;
        return d;
      },
      py::arg("scene"), py::arg("warped_vertices").noconvert(), py::arg("template_faces").noconvert(),
      py::arg("mode") = "robust", py::arg("max_distance") = 0.0, py::arg("max_normal_angle_deg") = 60.0,
      py::arg("fallback_closest") = true, py::arg("fill") = true, py::arg("normal_weighting") = "mean",
      py::arg("threads") = 0, py::arg("fallback_cone_deg") = 30.0, py::arg("normals") = py::none(),
      "Correspondence of a warped template onto the scan held by scene (see correspondence.hpp).");
}

}  // namespace bodymodel::python
