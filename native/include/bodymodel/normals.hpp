// Per-vertex normals of a triangle mesh.
//   Mean  : the paper's (Fig. 5): normalised mean of the unit normals of the adjacent faces.
//   Angle : angle-weighted (each adjacent face's unit normal weighted by its corner angle).
// Degenerate (zero-area) faces are ignored; a vertex with no valid face (or whose face normals
// cancel) gets (0,0,0). Face normals follow the winding order (right-hand rule).
#pragma once
#include <string>

#include <Eigen/Core>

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

// A scan's faces wound so that their normals face out: consistently across every edge two faces
// share (exactly coincident vertices count as one, so an unwelded file orients too), then each
// edge-connected piece turned as a whole when its signed volume about its own centroid is
// clearly negative (an inside-out surface, as a mirrored export or reversed winding leaves) and it
// nearly closes (under a tenth of its edges on a rim). A piece whose volume is about zero (a flat
// floor or sheet) or that is mostly rim (a shred of a few faces) keeps its winding. Reversing a face
// swaps its last two corners. The faces are F itself when nothing needs turning.
struct OrientedFaces {
  Faces faces;
  Eigen::Index faces_turned = 0;
  int pieces = 0;              // edge-connected pieces (over the faces with area)
  int pieces_turned_out = 0;   // pieces turned as a whole because they were inside out
};
OrientedFaces orient_outward(const PointsRef& V, const FacesRef& F);

}  // namespace bodymodel
