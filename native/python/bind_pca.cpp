// Thin bindings: pca_fit, pca_project, pca_reconstruct, generalized_procrustes.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "bindings.hpp"
#include "bodymodel/errors.hpp"
#include "bodymodel/pca.hpp"
#include "bodymodel/procrustes.hpp"

namespace py = pybind11;

namespace bodymodel::python {
namespace {
using MatRef = Eigen::Ref<const RowMatrix>;
using VecRef = Eigen::Ref<const Eigen::RowVectorXd>;
using Array3 = py::array_t<double, py::array::c_style>;
}  // namespace

void bind_pca(py::module_& m) {
  m.def(
      "pca_fit",
      [](MatRef X, int n_components, const std::string& method) {
        PcaMethod meth;
        if (method == "gram") meth = PcaMethod::Gram;
        else if (method == "svd") meth = PcaMethod::Svd;
        else throw InvalidInput("unknown PCA method '" + method + "'; use 'gram' or 'svd'.");
        PcaModel model;
        {
          py::gil_scoped_release release;
          model = pca_fit(X, n_components, meth);
        }
        py::dict d;
        d["mean"] = Eigen::VectorXd(model.mean.transpose());
        d["components"] = std::move(model.components);
        d["variances"] = std::move(model.variances);
        d["total_variance"] = model.total_variance;
        return d;
      },
      py::arg("X").noconvert(), py::arg("n_components"), py::arg("method") = "gram",
      "X (N,D) float64 C-contiguous -> dict mean (D,), components (t,D), variances (t,), total_variance");
  m.def(
      "pca_project", [](VecRef mean, MatRef components, MatRef X) { return pca_project(mean, components, X); },
      py::arg("mean").noconvert(), py::arg("components").noconvert(), py::arg("X").noconvert(),
      py::call_guard<py::gil_scoped_release>(), "(X - mean) @ components.T -> (M,t)");
  m.def(
      "pca_reconstruct", [](VecRef mean, MatRef components, MatRef B) { return pca_reconstruct(mean, components, B); },
      py::arg("mean").noconvert(), py::arg("components").noconvert(), py::arg("B").noconvert(),
      py::call_guard<py::gil_scoped_release>(), "mean + B @ components -> (M,D)");

  m.def(
      "procrustes_align",
      [](const PointsRef& source, const PointsRef& target, std::optional<Eigen::VectorXd> weights,
         bool with_scale) {
        Eigen::Matrix3d R;
        Eigen::RowVector3d t;
        double s = 1.0;
        procrustes_align(source, target, with_scale, R, t, s, weights.value_or(Eigen::VectorXd()));
        return py::make_tuple(R, t, s);
      },
      py::arg("source").noconvert(), py::arg("target").noconvert(), py::arg("weights") = py::none(),
      py::arg("with_scale") = false,
      "(R (3,3), t (3,), s): target ~ s * source @ R.T + t, weighted least squares, det R = +1.");
  m.def(
      "generalized_procrustes",
      [](Array3 shapes, const std::string& mode, int max_iterations, double tolerance) {
        if (shapes.ndim() != 3 || shapes.shape(2) != 3)
          throw InvalidInput("generalized_procrustes needs shapes of shape (N, k, 3).");
        ProcrustesOptions opt;
        if (mode == "rigid") opt.mode = ProcrustesMode::Rigid;
        else if (mode == "similarity") opt.mode = ProcrustesMode::Similarity;
        else throw InvalidInput("unknown Procrustes mode '" + mode + "'; use 'rigid' or 'similarity'.");
        opt.max_iterations = max_iterations;
        opt.tolerance = tolerance;
        const py::ssize_t N = shapes.shape(0), k = shapes.shape(1);
        // The (N,k,3) C-contiguous buffer is an (N*k,3) row-major matrix: no copy.
        const Eigen::Map<const Points> stacked(shapes.data(), N * k, 3);
        ProcrustesResult r;
        {
          py::gil_scoped_release release;
          r = generalized_procrustes(stacked, N, opt);
        }
        auto* owner = new Points(std::move(r.aligned));
        py::capsule free_owner(owner, [](void* p) { delete static_cast<Points*>(p); });
        // Strides are always explicit: pybind11 2.10 cannot read numpy 2's item size.
        const py::ssize_t sz = sizeof(double);
        py::array_t<double> aligned({N, k, py::ssize_t(3)}, {k * 3 * sz, 3 * sz, sz}, owner->data(), free_owner);
        Array3 rotations({N, py::ssize_t(3), py::ssize_t(3)}, {9 * sz, 3 * sz, sz});
        double* rot = rotations.mutable_data();
        for (py::ssize_t i = 0; i < N; ++i)
          Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(rot + i * 9) = r.rotations[i];
        py::dict d;
        d["aligned"] = aligned;
        d["rotations"] = rotations;
        d["translations"] = std::move(r.translations);
        d["scales"] = std::move(r.scales);
        d["reference"] = std::move(r.reference);
        d["iterations"] = r.iterations;
        d["converged"] = r.converged;
        return d;
      },
      py::arg("shapes").noconvert(), py::arg("mode") = "rigid", py::arg("max_iterations") = 50,
      py::arg("tolerance") = 1e-10,
      "shapes (N,k,3) float64 C-contiguous -> dict aligned (N,k,3), rotations (N,3,3), translations (N,3), "
      "scales (N,), reference (k,3); aligned_i = s_i * shapes_i @ R_i.T + t_i");
}

}  // namespace bodymodel::python
