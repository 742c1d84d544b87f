// libFuzzer target: Catmull-Clark subdivision (OpenSubdiv) of an arbitrary polygon cage at an
// arbitrary level and boundary rule, its limit operators, the cage Laplacian and the cage fit.
// Input format: fuzz_arrays.hpp (a cage: vertex count, then per face its size and its indices).
#include <cstddef>
#include <cstdint>

#include "bodymodel/errors.hpp"
#include "bodymodel/subdivision.hpp"
#include "fuzz_arrays.hpp"

using namespace bodymodel;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  fuzz::FuzzArrays in(data, size);
  Cage cage;
  cage.n_vertices = in.count(40);
  const int n_faces = in.count(32);
  for (int f = 0; f < n_faces; ++f) {
    const int sides = in.count(6);
    cage.face_counts.push_back(sides);
    for (int j = 0; j < sides; ++j) cage.face_vertices.push_back(in.index(cage.n_vertices));
  }
  SubdivisionOptions o;
  o.level = in.count(4);
  o.boundary = in.flag() ? BoundaryRule::EdgeAndCorner : BoundaryRule::EdgeOnly;
  o.limit = in.flag();
  const Points X = in.points_exactly(cage.n_vertices);
  const double mu = in.value();
  try {
    const SubdivisionSurface s = SubdivisionSurface::build(cage, o);
    s.refine(X);
    s.refined_triangles();
    if (s.has_limit()) {
      s.limit_positions(X);
      s.limit_normals(X);
    }
    const SparseMatrix L = cage_laplacian(cage);
    const CageFit fit(s.refine_operator(), L, mu);
    const Points targets = s.refine(X);
    fit.solve(targets);
    fit.solve(targets, X);
  } catch (const InvalidInput&) {
  } catch (const NumericalError&) {
  }
  return 0;
}
