// Per-vertex normals of a triangle mesh.
//   Mean  : the paper's (Fig. 5): normalised mean of the unit normals of the adjacent faces.
//   Angle : angle-weighted (each adjacent face's unit normal weighted by its corner angle).
// Degenerate (zero-area) faces are ignored; a vertex with no valid face (or whose face normals
// cancel) gets (0,0,0). Face normals follow the winding order (right-hand rule).
#pragma once
#include <string>

#include "bodymodel/types.hpp"

namespace bodymodel {

enum class NormalWeighting { Mean, Angle };

// V: #V by 3, F: #F by 3 indices into V -> #V by 3 unit normals (or zero rows).
// Throws InvalidInput for an out-of-range face index (naming the face) or a non-finite vertex.
// threads > 1: Angle's face normals and corner angles, and the normalisation, on that many OpenMP
// threads; the result is the same bit for bit.
Points vertex_normals(PointsRef V, FacesRef F, NormalWeighting weighting = NormalWeighting::Mean, int threads = 1);

// "mean" (the paper's) or "angle"; anything else throws InvalidInput.
NormalWeighting parse_normal_weighting(const std::string& name);

}  // namespace bodymodel
