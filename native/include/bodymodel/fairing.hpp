// Fairing: new vertices placed so the surface continues smoothly through them (template hole
// filling). The positions of the `unknown` vertices make the uniform (umbrella) bi-Laplacian
// vanish at each of them, every other vertex fixed:
//   (L L)[u, u] X_u = -(L L)[u, f] V_f,   L = D - A the graph Laplacian of F's edges.
// Sparse and exact (one LDLT of the unknowns' rows), so a mesh of any size and any number of
// holes is one solve.
#pragma once
#include "bodymodel/types.hpp"

namespace bodymodel {

// V #V by 3 finite, F #F by 3 indices into V, unknown: distinct vertex indices. Returns V with the
// unknown rows replaced. Throws InvalidInput naming the problem, NumericalError when some unknown
// vertex is not connected (within two rings) to a fixed one, so its position is undetermined.
Points fair_vertices(const PointsRef& V, const FacesRef& F, const Eigen::VectorXi& unknown);

}  // namespace bodymodel
