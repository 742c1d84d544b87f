// libFuzzer target: the ray scene (Embree) and dense correspondence on an arbitrary scan mesh,
// warped template and options: RayScene, closest_points, intersect_lines, correspond.
// Input format: fuzz_arrays.hpp.
#include <cstddef>
#include <cstdint>

#include "bodymodel/correspondence.hpp"
#include "bodymodel/errors.hpp"
#include "bodymodel/raycast.hpp"
#include "fuzz_arrays.hpp"

using namespace bodymodel;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  fuzz::FuzzArrays in(data, size);
  const Points V = in.points(48);
  const Faces F = in.faces(static_cast<int>(V.rows()), 64);
  const Points W = in.points(48);
  const Faces TF = in.faces(static_cast<int>(W.rows()), 64);
  CorrespondenceOptions o;
  o.mode = in.flag() ? CorrespondenceMode::Paper : CorrespondenceMode::Robust;
  o.max_distance = in.value();
  o.max_normal_angle_deg = in.value();
  o.fallback_closest = in.flag();
  o.fallback_cone_deg = in.value();
  o.fill = in.flag();
  o.normal_weighting = in.flag() ? NormalWeighting::Angle : NormalWeighting::Mean;
  o.threads = in.count(2);
  const Points P = in.points(8);
  const Points D = in.points_exactly(static_cast<int>(P.rows()));
  const double max_distance = in.value();
  try {
    const RayScene scene(V, F);
    try {
      scene.closest_points(P, max_distance, 1);
    } catch (const InvalidInput&) {
    }
    try {
      scene.intersect_lines(P, D, max_distance, 1);
    } catch (const InvalidInput&) {
    }
    correspond(scene, W, TF, o);
  } catch (const InvalidInput&) {
  } catch (const NumericalError&) {
  }
  return 0;
}
