// Dense correspondence of a warped template onto a scan (the paper's Fig. 5, plus a robust mode).
//
//   RayScene scan(Vscan, Fscan);                       // built once per scan
//   Correspondence c = correspond(scan, W, Ftemplate, options);
//
// W #k by 3: the template's vertices after the TPS warp; Ftemplate #f by 3: the template's faces.
// Template normals n_i = normalised mean of the unit normals of the faces around vertex i
// (the paper's rule; computed from W and Ftemplate; degenerate faces ignored).
//
// Mode Paper : the nearest intersection of the line W_i + t n_i (both directions, no bounds);
//              a miss keeps W_i (status Kept).
// Mode Robust: candidates = the first hit forward and the first hit backward; keep the nearer one
//              with |t| <= max_distance and angle(n_i, n_hit) <= max_normal_angle_deg (signed: a
//              back-facing hit is rejected) -> Hit. Otherwise (fallback_closest) the exact closest
//              surface point within max_distance among the faces whose normal is compatible
//              (an Embree point query that skips incompatible faces, so it is the exact constrained
//              optimum, not a k-nearest heuristic), accepted only if the offset lies within
//              fallback_cone_deg of the normal line (a tangential offset means a hole) -> Fallback. Otherwise unmatched; with fill the
//              unmatched displacements (position - W) are solved harmonically (uniform graph
//              Laplacian of the template, matched vertices as Dirichlet data, SimplicialLDLT)
//              -> Filled; parts of the template without any matched vertex keep W -> Kept.
//
// Confidence (documented formula), with c = cos(angle(n_i, n_hit)), c0 = cos(max_normal_angle_deg),
// d = |distance|, D = max_distance (the auto value in Paper mode too):
//   Hit      : clamp((c - c0) / (1 - c0), 0, 1) * clamp(1 - (d / D)^2, 0, 1)
//   Fallback : 0.5 * the same expression with the closest-point distance and its face normal
//   Paper hit: clamp(c, 0, 1) * clamp(1 - (d / D)^2, 0, 1)   (no rejection, so only informative)
//   Filled, Kept: 0.
#pragma once
#include <cstdint>
#include <string>

#include "bodymodel/normals.hpp"
#include "bodymodel/raycast.hpp"
#include "bodymodel/types.hpp"

namespace bodymodel {

enum class CorrespondenceMode { Paper, Robust };

// Automatic max_distance = kAutoDistanceFraction x the bbox diagonal of the warped template.
// 0.01 (about 20 mm on a 1.7 m body) was the best of 0.03 / 0.015 / 0.01 / 0.0075 on the shared
// simulated population (TPS from 25 landmarks, errors against the dense truth): the TPS residual
// is ~6 mm median, ~20 mm at p95, so hits farther than ~2 cm are mostly another body part.
constexpr double kAutoDistanceFraction = 0.01;

enum class CorrespondenceStatus : std::uint8_t { Hit = 0, Fallback = 1, Filled = 2, Kept = 3 };


struct CorrespondenceOptions {
  CorrespondenceMode mode = CorrespondenceMode::Robust;
  double max_distance = 0.0;          // 0 = auto: kAutoDistanceFraction x bbox diagonal of the warped vertices
  double max_normal_angle_deg = 60.0;  // Robust: reject hits whose normal differs by more
  bool fallback_closest = true;        // Robust: closest compatible surface point when no ray hit
  // Robust: a fallback point q is accepted only if the offset q - W_i lies within this cone
  // (degrees) around the normal line: |(q - W_i) . n_i| >= cos(cone) |q - W_i|. Offsets that are
  // mostly tangential (the rim of a scan hole seen from the vertex over the hole) are left to the
  // fill instead of sliding the vertex along the surface. Negative: no cone test.
  double fallback_cone_deg = 30.0;
  bool fill = true;                    // Robust: harmonic fill of what is still unmatched
  NormalWeighting normal_weighting = NormalWeighting::Mean;  // Mean is the paper's rule
  int threads = 0;                     // 0 = all OpenMP threads
  // Template normals to cast along (#k by 3, unit), e.g. a subdivision surface's limit normals;
  // nullptr = vertex_normals(W, F, normal_weighting). Not owned; must outlive the call.
  const Points* normals = nullptr;
};

struct Correspondence {
  Points positions;                                  // #k by 3
  Eigen::Matrix<std::uint8_t, Eigen::Dynamic, 1> status;  // #k CorrespondenceStatus values
  Eigen::VectorXd confidence;                        // #k in [0,1]
  Eigen::VectorXd distance;                          // #k signed hit t or closest distance (NaN none)
  Points normals;                                    // #k by 3 template normals used
  double max_distance = 0.0;                         // the bound used (auto resolved)
};

Correspondence correspond(const RayScene& scene, const PointsRef& warped_vertices,
                          const FacesRef& template_faces, const CorrespondenceOptions& options = {});

// Parse helper for the bindings ("robust"/"paper"); throws InvalidInput otherwise.
CorrespondenceMode parse_correspondence_mode(const std::string& s);

}  // namespace bodymodel
