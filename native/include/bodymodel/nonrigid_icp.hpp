// Optimal-step non-rigid ICP (Amberg, Romdhani, Vetter, CVPR 2007): a template mesh deformed onto
// a scan by one affine transform per vertex, from stiff to soft.
//
//   RayScene scan(Vscan, Fscan);                 // built once per scan (the one correspond() uses)
//   NonrigidIcpResult r = nonrigid_icp(scan, S, F, landmarks, options);
//
// S #k by 3: the starting shape (e.g. the TPS-warped template); F #f by 3: the template's faces;
// R #k by 3: the rest shape the stiffness is measured against (empty: R = S). With R = the
// template itself (Amberg's formulation) the TPS's own distortion is not free: the deformation is
// kept as locally affine as possible from the template to the scan, S only gives the first match.
// The unknowns X (4k by 3) hold the per-vertex affine maps, v_i' = [r_i 1] X_i (r_i = row i of R,
// in an internal frame: centred on R and divided by its bounding-box diagonal, so that the
// stiffness values below do not depend on the units). Each step minimises
//
//   E(X) = sum_i w_i |[r_i 1] X_i - u_i|^2                        data: u_i = matched scan point
//        + alpha^2 sum_{(i,j) edges} |G (X_i - X_j)|^2             stiffness, G = diag(1,1,1,gamma)
//        + beta^2 sum_l |sum_c b_lc [r_{f_l c} 1] X_{f_l c} - t_l|^2   landmarks (barycentric on F)
//        + 1e-4 sum_i |[r_i 1] X_i - s_i|^2                         a weak pull to the start shape that
//          keeps the system non-singular where a piece of the template has no data and no landmark
//
// exactly, through its sparse normal equations (4k unknowns, 3 right-hand sides), with Eigen's
// SimplicialLDLT: the sparsity pattern never changes, so the symbolic analysis is done once and
// every step only refactorises numerically. Starting from v' = S, for each stiffness
// alpha of the schedule (decreasing) it iterates: match -> solve, until the mean vertex motion is
// below `tolerance` (x the diagonal of S) or `iterations_per_stage` steps.
//
// Matching (the data term) for the current deformed vertex v'_i with normal n_i (mean of the
// adjacent face normals of the deformed template):
//   - a vertex within 1e-4 x diag(S) of the scan matches its closest point as it is (it lies on
//     the surface; this keeps a template registered onto itself exactly in place);
//   - the exact closest point q on the scan within max_distance among the faces whose normal is
//     within max_normal_angle_deg of n_i (RayScene::closest_point, an exact constrained optimum);
//   - rejected when q lies on a face touching the scan's boundary (a hole's rim: a vertex over a
//     hole must not be dragged into its rim) or, when |q - v'_i| > cone_min_distance, when the
//     offset leaves a cone of cone_deg around the normal line (a tangential offset = a hole);
//   - weight w_i = prior_weight_i (1 if not given) when accepted, 0 otherwise.
// With initial targets (u0, w0), e.g. the robust normal-ray correspondence, the first
// `initial_target_stages` stages use them instead of matching.
//
// Deterministic (the matching is parallel but every vertex is independent).
#pragma once
#include <vector>

#include "bodymodel/raycast.hpp"
#include "bodymodel/types.hpp"

namespace bodymodel {

// Automatic match bound: 0.008 x the bbox diagonal of S (about 15 mm on a 1.75 m body). Chosen on
// the shared simulated population against its dense truth (TPS + robust rays start, mh000 template):
// 35 mm let vertices match other body parts (mean 5.0 mm, p95 13 mm), 15 mm gave 4.1 / 10.1 mm,
// 10 mm 4.3 / 11.1 mm (too few matches where the TPS is far off).
constexpr double kNicpAutoDistanceFraction = 0.008;

struct NonrigidIcpOptions {
  // Stiffness schedule alpha (decreasing), in the normalised frame (diagonal of S = 1).
  std::vector<double> stiffness = {30.0, 10.0, 5.0, 3.0, 2.0};  // why these: core/refine.py
  int iterations_per_stage = 1;       // >= 1: match/solve steps per stiffness at most
  double tolerance = 2e-4;            // stop a stage when the mean vertex motion < tolerance x diag(S)
  double gamma = 1.0;                 // weight of the translation part in the stiffness term
  double landmark_weight = 10.0;      // beta (per landmark, against the unit data weight of a vertex)
  // beta at stage s = landmark_weight * (alpha_s / alpha_0)^landmark_decay (0: constant).
  double landmark_decay = 0.5;
  double max_distance = 0.0;          // scan units; 0 = auto: kNicpAutoDistanceFraction x the bbox diagonal of S
  double max_normal_angle_deg = 30.0;
  bool reject_boundary = true;        // no matches on faces touching the scan's boundary
  double cone_deg = 45.0;             // offsets farther than cone_min_distance must be this close to the normal
  double cone_min_distance = 0.0;     // scan units; 0 = auto: 0.002 x the bbox diagonal of S
  int initial_target_stages = 0;      // stages that use the given initial targets instead of matching
  int threads = 0;                    // 0 = all OpenMP threads
};

// Throws InvalidInput naming the first option that cannot work (nonrigid_icp calls it too).
void check_options(const NonrigidIcpOptions& options);

struct NonrigidIcpResult {
  Points vertices;                    // #k by 3 deformed template
  Eigen::VectorXd weights;            // #k data weight of the last step (0 = unmatched)
  Eigen::VectorXd distance;           // #k distance to the matched scan point of the last step (NaN unmatched)
  std::vector<int> iterations;        // steps done per stage
  double matched_fraction = 0.0;      // fraction of vertices with a data weight > 0 at the last step
  double seconds_match = 0.0, seconds_factorize = 0.0, seconds_solve = 0.0;
};

// S #k by 3 (finite), R empty or #k by 3, F #f by 3 (indices into S). Landmarks: landmark_faces (#L) face indices into
// F, landmark_bary #L by 3 barycentric coordinates on those faces, landmark_targets #L by 3 on the
// scan (L may be 0). prior_weights: empty or #k values >= 0 (a vertex with 0 never gets data).
// initial_targets / initial_weights: empty, or #k by 3 and #k (used by the first
// options.initial_target_stages stages). Throws InvalidInput naming the problem, NumericalError
// when the normal equations cannot be factorised.
NonrigidIcpResult nonrigid_icp(const RayScene& scan, const PointsRef& S, const PointsRef& R, const FacesRef& F,
                               const Eigen::VectorXi& landmark_faces, const PointsRef& landmark_bary,
                               const PointsRef& landmark_targets, const Eigen::VectorXd& prior_weights,
                               const PointsRef& initial_targets, const Eigen::VectorXd& initial_weights,
                               const NonrigidIcpOptions& options = {});


}  // namespace bodymodel
