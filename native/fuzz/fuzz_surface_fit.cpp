// libFuzzer target: the smooth surface fit (fit_surface) and the non-rigid ICP (nonrigid_icp) of an
// arbitrary template onto an arbitrary scan, with arbitrary landmarks and options.
// Input format: fuzz_arrays.hpp.
#include <cstddef>
#include <cstdint>

#include "bodymodel/errors.hpp"
#include "bodymodel/nonrigid_icp.hpp"
#include "bodymodel/raycast.hpp"
#include "bodymodel/surface_fit.hpp"
#include "fuzz_arrays.hpp"

using namespace bodymodel;

namespace {

std::vector<double> values(fuzz::FuzzArrays& in, int max) {
  std::vector<double> v(in.count(max));
  for (double& x : v) x = in.value();
  return v;
}

Eigen::VectorXd vector_of(fuzz::FuzzArrays& in, int rows) {
  Eigen::VectorXd v(rows);
  for (int i = 0; i < rows; ++i) v[i] = in.value();
  return v;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  fuzz::FuzzArrays in(data, size);
  const Points V = in.points(48);
  const Faces F = in.faces(static_cast<int>(V.rows()), 64);
  const Points S = in.points(48);
  const Faces TF = in.faces(static_cast<int>(S.rows()), 64);
  const int n_landmarks = in.count(6);
  Eigen::VectorXi landmark_faces(n_landmarks);
  for (int i = 0; i < n_landmarks; ++i) landmark_faces[i] = in.index(static_cast<int>(TF.rows()));
  const Points bary = in.flag() ? in.points(6) : in.points_exactly(n_landmarks);
  const Points targets = in.points_exactly(n_landmarks);
  const int k = static_cast<int>(S.rows());

  const bool icp = in.flag();
  try {
    const RayScene scene(V, F);
    if (!icp) {
      SurfaceFitOptions o;
      if (in.flag()) {  // the stages, or the defaults
        o.smoothing = values(in, 4);
        o.max_distance = values(in, 4);
      }
      o.iterations_per_stage = in.count(3);
      o.max_normal_angle_deg = in.value();
      o.reverse_weight = in.value();
      o.reverse_samples = in.count(64);
      o.landmark_weight = in.value();
      o.landmark_decay = in.value();
      o.reject_boundary = in.flag();
      o.threads = 1;
      fit_surface(scene, S, TF, landmark_faces, bary, targets, o);
    } else {
      NonrigidIcpOptions o;
      if (in.flag()) o.stiffness = values(in, 4);
      o.iterations_per_stage = in.count(3);
      o.tolerance = in.value();
      o.gamma = in.value();
      o.landmark_weight = in.value();
      o.landmark_decay = in.value();
      o.max_distance = in.value();
      o.max_normal_angle_deg = in.value();
      o.reject_boundary = in.flag();
      o.cone_deg = in.value();
      o.cone_min_distance = in.value();
      o.initial_target_stages = in.count(3);
      o.threads = 1;
      // the rest shape, prior weights and initial targets: absent, the template's size, or any size
      const Points R = in.flag() ? Points() : (in.flag() ? in.points_exactly(k) : in.points(48));
      const Eigen::VectorXd prior = in.flag() ? Eigen::VectorXd() : vector_of(in, in.flag() ? k : in.count(48));
      const Points initial = in.flag() ? Points() : (in.flag() ? in.points_exactly(k) : in.points(48));
      const Eigen::VectorXd initial_w = in.flag() ? Eigen::VectorXd() : vector_of(in, in.flag() ? k : in.count(48));
      nonrigid_icp(scene, S, R, TF, landmark_faces, bary, targets, prior, initial, initial_w, o);
    }
  } catch (const InvalidInput&) {
  } catch (const NumericalError&) {
  }
  return 0;
}
