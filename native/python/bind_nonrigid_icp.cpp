// Thin binding of nonrigid_icp() (nonrigid_icp.hpp). The options struct is bound as it is, so its defaults
// are written in one place (the header) and checked in one place (check_options).
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <vector>

#include "bindings.hpp"
#include "bodymodel/nonrigid_icp.hpp"

namespace py = pybind11;

namespace bodymodel::python {

void bind_nonrigid_icp(py::module_& m) {
  py::class_<NonrigidIcpOptions>(m, "NonrigidIcpOptions", "Options of nonrigid_icp (see nonrigid_icp.hpp).")
      .def(py::init<>())
      .def_readwrite("stiffness", &NonrigidIcpOptions::stiffness)
      .def_readwrite("iterations_per_stage", &NonrigidIcpOptions::iterations_per_stage)
      .def_readwrite("tolerance", &NonrigidIcpOptions::tolerance)
      .def_readwrite("gamma", &NonrigidIcpOptions::gamma)
      .def_readwrite("landmark_weight", &NonrigidIcpOptions::landmark_weight)
      .def_readwrite("landmark_decay", &NonrigidIcpOptions::landmark_decay)
      .def_readwrite("max_distance", &NonrigidIcpOptions::max_distance)
      .def_readwrite("max_normal_angle_deg", &NonrigidIcpOptions::max_normal_angle_deg)
      .def_readwrite("reject_boundary", &NonrigidIcpOptions::reject_boundary)
      .def_readwrite("cone_deg", &NonrigidIcpOptions::cone_deg)
      .def_readwrite("cone_min_distance", &NonrigidIcpOptions::cone_min_distance)
      .def_readwrite("initial_target_stages", &NonrigidIcpOptions::initial_target_stages)
      .def_readwrite("threads", &NonrigidIcpOptions::threads)
      .def("check", &check_options, "Raises ValueError naming the first option that cannot work.");
  m.def(
      "nonrigid_icp",
      [](const RayScene& scene, const PointsRef& S, const PointsRef& R, const FacesRef& F, const Eigen::VectorXi& lm_face,
         const PointsRef& lm_bary, const PointsRef& lm_target, const Eigen::VectorXd& prior_weights,
         const PointsRef& init_targets, const Eigen::VectorXd& init_weights, const NonrigidIcpOptions& o) {
        NonrigidIcpResult r;
        {
          py::gil_scoped_release release;
          r = nonrigid_icp(scene, S, R, F, lm_face, lm_bary, lm_target, prior_weights, init_targets, init_weights, o);
        }
        py::dict d;
        d["vertices"] = std::move(r.vertices);
        d["weights"] = std::move(r.weights);
        d["distance"] = std::move(r.distance);
        d["iterations"] = r.iterations;
        d["matched_fraction"] = r.matched_fraction;
        d["seconds_match"] = r.seconds_match;
        d["seconds_factorize"] = r.seconds_factorize;
        d["seconds_solve"] = r.seconds_solve;
        return d;
      },
      py::arg("scene"), py::arg("start").noconvert(), py::arg("rest").noconvert(), py::arg("faces").noconvert(), py::arg("landmark_faces"),
      py::arg("landmark_bary").noconvert(), py::arg("landmark_targets").noconvert(), py::arg("prior_weights"),
      py::arg("initial_targets").noconvert(), py::arg("initial_weights"), py::arg("options"),
      "Optimal-step non-rigid ICP of a start shape onto the scan held by scene (see nonrigid_icp.hpp).");
}

}  // namespace bodymodel::python
