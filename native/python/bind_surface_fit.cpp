// Thin binding of fit_surface() (surface_fit.hpp). The options struct is bound as it is, so its
// defaults are written in one place (the header); shapes and dtypes are checked by bodymodel.core.refine.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "bindings.hpp"
#include "bodymodel/surface_fit.hpp"

namespace py = pybind11;

namespace bodymodel::python {

void bind_surface_fit(py::module_& m) {
  py::class_<SurfaceFitOptions>(m, "SurfaceFitOptions", "Options of fit_surface (see surface_fit.hpp).")
      .def(py::init<>())
      .def_readwrite("smoothing", &SurfaceFitOptions::smoothing)
      .def_readwrite("max_distance", &SurfaceFitOptions::max_distance)
      .def_readwrite("normal_scale", &SurfaceFitOptions::normal_scale)
      .def_readwrite("iterations_per_stage", &SurfaceFitOptions::iterations_per_stage)
      .def_readwrite("max_normal_angle_deg", &SurfaceFitOptions::max_normal_angle_deg)
      .def_readwrite("normal_weight", &SurfaceFitOptions::normal_weight)
      .def_readwrite("reverse_weight", &SurfaceFitOptions::reverse_weight)
      .def_readwrite("reverse_samples", &SurfaceFitOptions::reverse_samples)
      .def_readwrite("landmark_weight", &SurfaceFitOptions::landmark_weight)
      .def_readwrite("landmark_decay", &SurfaceFitOptions::landmark_decay)
      .def_readwrite("reject_boundary", &SurfaceFitOptions::reject_boundary)
      .def_readwrite("threads", &SurfaceFitOptions::threads);
  py::class_<SurfaceFitResult>(m, "SurfaceFitResult", "Result of fit_surface (see surface_fit.hpp).")
      .def_readonly("vertices", &SurfaceFitResult::vertices)
      .def_readonly("weights", &SurfaceFitResult::weights)
      .def_readonly("distance", &SurfaceFitResult::distance)
      .def_readonly("matched_fraction", &SurfaceFitResult::matched_fraction)
      .def_readonly("reverse_matched_fraction", &SurfaceFitResult::reverse_matched_fraction)
      .def_readonly("steps", &SurfaceFitResult::steps)
      .def_readonly("seconds_match", &SurfaceFitResult::seconds_match)
      .def_readonly("seconds_factorize", &SurfaceFitResult::seconds_factorize)
      .def_readonly("seconds_solve", &SurfaceFitResult::seconds_solve);
  py::class_<ScanSurface>(m, "ScanSurface",
                          "What the surface fit reads of a scan besides its scene (see surface_fit.hpp); "
                          "made by scan_surface(scene), given to fit_surface(..., surface=).")
      .def_property_readonly("vertices", [](const ScanSurface& s) { return s.vertex_areas.size(); })
      .def_property_readonly("sampled_vertices", [](const ScanSurface& s) { return s.z_order.size(); });
  m.def("scan_surface", &scan_surface, py::arg("scene"), py::arg("threads") = 0, py::call_guard<py::gil_scoped_release>(),
        "The scan's surface for the fit, made once per scan (see surface_fit.hpp).");
  m.def(
      "fit_surface",
      [](const RayScene& scene, const PointsRef& start, const FacesRef& faces, const Eigen::VectorXi& landmark_faces,
         const PointsRef& landmark_bary, const PointsRef& landmark_targets, const SurfaceFitOptions& options,
         const ScanSurface* surface) {
        return surface ? fit_surface(scene, *surface, start, faces, landmark_faces, landmark_bary, landmark_targets, options)
                       : fit_surface(scene, start, faces, landmark_faces, landmark_bary, landmark_targets, options);
      },
      py::arg("scene"), py::arg("start").noconvert(), py::arg("faces").noconvert(), py::arg("landmark_faces"),
      py::arg("landmark_bary").noconvert(), py::arg("landmark_targets").noconvert(), py::arg("options"),
      py::arg("surface") = nullptr, py::call_guard<py::gil_scoped_release>(),
      "Smooth non-rigid fit of a start shape onto the scan held by scene (see surface_fit.hpp); surface: "
      "scan_surface(scene), made once for several fits onto the scan, or None.");
}

}  // namespace bodymodel::python
