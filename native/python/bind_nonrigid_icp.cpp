// Thin binding of nonrigid_icp() (nonrigid_icp.hpp). Shapes and dtypes are checked by bodymodel.core.refine.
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
  m.def(
      "nonrigid_icp",
      [](const RayScene& scene, const PointsRef& S, const PointsRef& R, const FacesRef& F, const Eigen::VectorXi& lm_face,
         const PointsRef& lm_bary, const PointsRef& lm_target, const Eigen::VectorXd& prior_weights,
         const PointsRef& init_targets, const Eigen::VectorXd& init_weights, const std::vector<double>& stiffness,
         int iterations_per_stage, double tolerance, double gamma, double landmark_weight, double landmark_decay,
         double max_distance, double max_normal_angle_deg, bool reject_boundary, double cone_deg,
         double cone_min_distance, int initial_target_stages, int threads) {
        NonrigidIcpOptions o;
        o.stiffness = stiffness;
        o.iterations_per_stage = iterations_per_stage;
        o.tolerance = tolerance;
        o.gamma = gamma;
        o.landmark_weight = landmark_weight;
        o.landmark_decay = landmark_decay;
        o.max_distance = max_distance;
        o.max_normal_angle_deg = max_normal_angle_deg;
        o.reject_boundary = reject_boundary;
        o.cone_deg = cone_deg;
        o.cone_min_distance = cone_min_distance;
        o.initial_target_stages = initial_target_stages;
        o.threads = threads;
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
      py::arg("initial_targets").noconvert(), py::arg("initial_weights"), py::arg("stiffness"),
      py::arg("iterations_per_stage"), py::arg("tolerance"), py::arg("gamma"), py::arg("landmark_weight"),
      py::arg("landmark_decay"), py::arg("max_distance"), py::arg("max_normal_angle_deg"),
      py::arg("reject_boundary"), py::arg("cone_deg"), py::arg("cone_min_distance"),
      py::arg("initial_target_stages"), py::arg("threads"),
      "Optimal-step non-rigid ICP of a start shape onto the scan held by scene (see nonrigid_icp.hpp).");
  m.def(
      "closest_barycentric",
      [](const PointsRef& V, const FacesRef& F, const PointsRef& P) {
        Eigen::VectorXi face;
        Points bary;
        closest_barycentric(V, F, P, face, bary);
        return py::make_tuple(face, bary);
      },
      py::arg("vertices").noconvert(), py::arg("faces").noconvert(), py::arg("points").noconvert(),
      "Closest point of each point on the mesh as (face (L,), barycentric (L,3)).");
}

}  // namespace bodymodel::python
