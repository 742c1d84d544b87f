// Quadric-error edge-collapse decimation (Garland & Heckbert 1997) of a triangle mesh to a target
// vertex count, for preparing a template of even density.
//
//   DecimateResult r = decimate(V, F, {.target_vertices = 13000});
//
// Every vertex carries the area-weighted quadric of its faces' planes; boundary edges add a
// perpendicular-plane quadric (x boundary_weight) so open rims keep their shape. The cheapest edge
// (u, v) collapses into the position minimising the summed quadric (or the best of u, v and the
// midpoint where that 3x3 system is singular), unless the collapse
//   - breaks the link condition (the one-rings of u and v share more vertices than the faces of
//     the edge: the collapse would pinch the surface into a non-manifold),
//   - flips or degenerates any surrounding face (normal turning by more than max_normal_turn_deg),
//   - or would create a face with aspect (4 sqrt(3) area / sum of squared edges) below min_quality.
// Edges refused now are retried when their neighbourhood changes. Deterministic.
#pragma once
#include "bodymodel/types.hpp"

namespace bodymodel {

struct DecimateOptions {
  int target_vertices = 10000;        // stop at this many (used) vertices or when no edge can collapse
  double boundary_weight = 100.0;     // weight of the boundary-preserving quadrics
  double max_normal_turn_deg = 60.0;  // refuse collapses that turn a face normal more than this
  double min_quality = 0.05;          // refuse collapses that create needle triangles
};

struct DecimateResult {
  Points V;                 // #V' by 3
  Faces F;                  // #F' by 3
  Eigen::VectorXi vertex_map;  // #V (input) -> index in V' of the vertex it was merged into (-1: unused)
};

// V #V by 3 finite, F #F by 3 indices into V (a manifold or nearly manifold triangle mesh).
// Throws InvalidInput naming the problem.
DecimateResult decimate(const PointsRef& V, const FacesRef& F, const DecimateOptions& options = {});

}  // namespace bodymodel
