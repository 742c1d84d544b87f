// Thin bindings: TPS class (fit once, apply many), vertex_normals.
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>

#include <memory>
#include <optional>
#include <string>

#include "bindings.hpp"
#include "bodymodel/errors.hpp"
#include "bodymodel/tps.hpp"

namespace py = pybind11;

namespace bodymodel::python {
namespace {

// The fitted spline is immutable and shared: fit() swaps in a new one (with the GIL held) and
// apply() keeps its own reference while it runs without the GIL, so a fit from another thread
// can never change a spline under a running apply().
struct PyTps {
  std::string kernel;
  TpsOptions options;
  std::shared_ptr<const ThinPlateSpline> tps;
  std::shared_ptr<const ThinPlateSpline> fitted() const {
    if (!tps) throw InvalidInput("this TPS has not been fitted yet; call fit(src, dst) first.");
    return tps;
  }
};

}  // namespace

void bind_tps(py::module_& m) {
  py::class_<PyTps>(m, "TPS", "3D thin-plate spline: fit(src, dst) once, apply(points) many times.")
      .def(py::init([](const std::string& kernel, double smoothing) {
             PyTps t;
             t.kernel = kernel;
             t.options.kernel = parse_tps_kernel(kernel);
             t.options.smoothing = smoothing;
             return t;
           }),
           py::arg("kernel") = "r2logr2", py::arg("smoothing") = 0.0)
      .def(
          "fit",
          [](PyTps& self, PointsRef src, PointsRef dst) -> PyTps& {
            std::shared_ptr<const ThinPlateSpline> fitted;
            {
              py::gil_scoped_release release;
              fitted = std::make_shared<const ThinPlateSpline>(ThinPlateSpline::fit(src, dst, self.options));
            }
            self.tps = std::move(fitted);
            return self;
          },
          py::arg("src").noconvert(), py::arg("dst").noconvert(), py::return_value_policy::reference_internal,
          "src (n,3), dst (n,3) float64 C-contiguous -> self")
      .def(
          "apply",
          [](const PyTps& self, PointsRef points) {
            const auto tps = self.fitted();
            py::gil_scoped_release release;
            return tps->apply(points);
          },
          py::arg("points").noconvert(),
          "points (m,3) float64 C-contiguous -> (m,3)")
      .def_property_readonly("control_points", [](const PyTps& s) { return Points(s.fitted()->control_points()); })
      .def_property_readonly("weights", [](const PyTps& s) { return Points(s.fitted()->weights()); })
      .def_property_readonly("affine",
                             [](const PyTps& s) { return Eigen::Matrix<double, 4, 3>(s.fitted()->affine()); })
      .def_property_readonly("kernel", [](const PyTps& s) { return s.kernel; })
      .def_property_readonly("smoothing", [](const PyTps& s) { return s.options.smoothing; })
      .def_property_readonly("fitted", [](const PyTps& s) { return static_cast<bool>(s.tps); });
}

}  // namespace bodymodel::python
