// libFuzzer target: mesh decimation (quadric edge collapse), vertex normals and the edge list of
// an arbitrary mesh with arbitrary options. Input format: fuzz_arrays.hpp.
#include <cstddef>
#include <cstdint>

#include "bodymodel/decimate.hpp"
#include "bodymodel/errors.hpp"
#include "bodymodel/normals.hpp"
#include "bodymodel/skinning.hpp"
#include "fuzz_arrays.hpp"

using namespace bodymodel;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  fuzz::FuzzArrays in(data, size);
  const Points V = in.points(64);
  const Faces F = in.faces(static_cast<int>(V.rows()), 96);
  DecimateOptions o;
  o.target_vertices = in.count(70) - 4;
  o.boundary_weight = in.value();
  o.max_normal_turn_deg = in.value();
  o.min_quality = in.value();
  const NormalWeighting weighting = in.flag() ? NormalWeighting::Angle : NormalWeighting::Mean;
  try {
    decimate(V, F, o);
  } catch (const InvalidInput&) {
  } catch (const NumericalError&) {
  }
  try {
    vertex_normals(V, F, weighting);
  } catch (const InvalidInput&) {
  } catch (const NumericalError&) {
  }
  try {
    mesh_edges(F, static_cast<int>(V.rows()));
  } catch (const InvalidInput&) {
  } catch (const NumericalError&) {
  }
  return 0;
}
