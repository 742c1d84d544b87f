// Smooth non-rigid surface fit: a template mesh deformed onto a scan by a displacement field that
// is as smooth as possible (thin-plate energy), with correspondences in both directions.
//
//   RayScene scan(Vscan, Fscan);                        // built once per scan
//   SurfaceFitResult r = fit_surface(scan, S, F, lm_face, lm_bary, lm_target, options);
//
// S #k by 3: the start shape (e.g. the TPS-warped, pre-aligned template) in the scan's frame;
// F #f by 3: the template's faces. The unknowns are the vertex positions X (#k by 3); each step
// minimises, in an internal frame (centred on S, divided by its bounding-box diagonal, so that
// every weight below is free of units):
//
//   E(X) = sum_i a_i rho_i |x_i - c_i|^2                    template -> scan: c_i = the scan point
//                                                           nearest to x_i with a compatible normal
//                                                           (nearest in position and normal: below)
//        + w_r sum_j a'_j rho_j |sum_c b_jc x_{f_j c} - q_j|^2   scan -> template: q_j a scan
//                                                           vertex, (f_j, b_j) its closest point on
//                                                           the current template (this is what
//                                                           pulls the template into concave parts:
//                                                           armpits, crotch, between the fingers)
//        + alpha (X - S)' K (X - S)                         smoothness: K = L' M^-1 L, the thin-plate
//                                                           (bi-Laplacian) energy of the displacement
//                                                           (L the cotangent Laplacian of S with
//                                                           non-negative weights, M its lumped areas)
//        + beta sum_l |sum_c b_lc x_{f_l c} - t_l|^2        landmarks (barycentric on F), annealed
//        + 1e-6 sum_i a_i |x_i - s_i|^2                     keeps parts without data well posed
//
// a_i: the area of vertex i on S, a'_j: the area of scan vertex j (both in the internal frame), so
// both data terms are surface integrals and do not depend on either mesh's density. The thin-plate
// energy is zero for any affine displacement and penalises bending of the displacement field:
// per-vertex jitter, which the data's noise would put into a model's shape keys, costs the most.
//
// Schedule (coarse to fine): for each smoothing length l_s (a fraction of the diagonal; the
// displacement's features narrower than about l_s are suppressed; never less than two mean edge
// lengths of the template, below which it could not filter per-vertex noise), alpha = l_s^4, beta =
// landmark_weight * (l_s / l_0)^landmark_decay, and matches are accepted within max_distance_s
// (a fraction of the diagonal). Each stage runs iterations_per_stage match -> solve steps.
//
// Matching rules, both directions: the normals must agree within max_normal_angle_deg (scan face
// vs template vertex normal; template face vs scan vertex normal), the match must lie within the
// stage's distance, and no match may land on a face that touches a boundary (a hole's rim in the
// scan, or in the template); robust weight rho = 1 / (1 + (d / (0.5 max_distance_s))^2). Of the
// faces that pass, the match is the point minimising d^2 + normal_weight * (normal_scale_s diag)^2 *
// (1 - n . n_f) (n the query's normal, n_f the face's): where a closer face is turned away, the
// match goes to a nearby one that faces the same way, so curved parts (the sides of a limb, a
// knee, the chest) pull each other into place along the surface, not only across it.
//
// The system (#k by #k, 3 right-hand sides) is solved exactly with a supernodal sparse Cholesky
// factorisation (sparse_cholesky.hpp; ~4x faster than Eigen's SimplicialLDLT on these systems); its
// pattern (the 2-ring of K) never changes, so the ordering and symbolic analysis are done once,
// and each step writes its values into that pattern in place.
// (Conjugate gradients preconditioned with the last step's factorisation were tried: to 0.0002 mm
// they cost as much as factorising, and stopped looser they change results by up to 0.9 mm.)
// Deterministic (the matching is parallel but every query is independent).
#pragma once
#include <cstdint>
#include <vector>

#include "bodymodel/raycast.hpp"
#include "bodymodel/types.hpp"

namespace bodymodel {

struct SurfaceFitOptions {
  // Smoothing length per stage, fraction of the start shape's bounding-box diagonal, decreasing.
  // Measured on the shared population (bench/ACCURACY.md): five stages down to 0.018 (about 34 mm
  // on a body) gave 11.87 mm mean error, seven down to 0.009 11.32 mm with the same folds.
  std::vector<double> smoothing = {0.08, 0.05, 0.035, 0.025, 0.018, 0.013, 0.009};
  // Match distance bound, and scale of the robust weight, per stage (fraction of the diagonal); one
  // value per stage, or one for all. One for all: a bound that shrinks with the smoothing leaves the
  // parts the coarse stages did not bring close unmatched for good (an armpit 20 mm off, the sides
  // of a man's arms and torso), and down-weights what is matched there to almost nothing. Measured
  // on 10 scans each (bench/ACCURACY.md), mean / p95 / max mm, the shrinking schedule -> 0.016:
  // mh000 template 9.66 / 27.39 / 68.17 -> 9.43 / 26.27 / 68.05; a man's scan (mh021) as template
  // 11.24 / 29.04 / 65.22 -> 10.83 / 27.29 / 65.31 (armpits 15.3 -> 11.7); in the same time.
  std::vector<double> max_distance = {0.016};
  // Scale of the matches' normal term per stage (fraction of the diagonal; one per stage, one for
  // all, or none: max_distance's). It shrinks with the smoothing: at 0.016 throughout the term
  // widens every search (~20% more matching time) for 0.1 mm.
  std::vector<double> normal_scale = {0.021, 0.016, 0.0105, 0.008, 0.0063, 0.005, 0.004};
  int iterations_per_stage = 2;       // match -> solve steps per stage (>= 1)
  double max_normal_angle_deg = 60.0;
  // Weight of the normal term of the matching (above), per squared normal_scale; 0 = the closest
  // compatible point. Measured (bench/ACCURACY.md): 4 lowers mean / p95 / max on 10 scans of the
  // shared population (9.84 / 27.74 / 68.99 -> 9.66 / 27.39 / 68.17 mm), with a man's scan as the
  // template (12.17 / 30.46 / 66.81 -> 12.00 / 30.03 / 66.20) and on posed bodies alike.
  double normal_weight = 4.0;
  double reverse_weight = 1.0;        // w_r: scan -> template term against the template -> scan one
  // scan vertices used for it; 0 = a quarter as many as template vertices (as accurate as one per
  // template vertex on the shared population, 11.23 vs 11.23 mm, and cheaper), spread evenly over
  // the scan's area along a Z-order curve (even_area_samples, mesh_operators.hpp): a scan dense on
  // the face and hands or written in a structured vertex order is sampled as evenly as any other
  int reverse_samples = 0;
  double landmark_weight = 3e-3;      // beta at the first stage (internal frame; 1e-2: 0.06 mm worse)
  double landmark_decay = 2.0;        // beta_s = landmark_weight * (l_s / l_0)^landmark_decay
  bool reject_boundary = true;        // no matches on faces touching a boundary (holes' rims)
  int threads = 0;                    // 0 = all OpenMP threads
};

struct SurfaceFitResult {
  Points vertices;                    // #k by 3 fitted template
  Eigen::VectorXd weights;            // #k template -> scan data weight of the last step (0 = unmatched)
  Eigen::VectorXd distance;           // #k distance to the matched scan point of the last step (NaN unmatched)
  double matched_fraction = 0.0;      // template vertices matched at the last step
  double reverse_matched_fraction = 0.0;  // sampled scan vertices matched at the last step
  int steps = 0;                      // match -> solve steps done
  double seconds_match = 0.0, seconds_factorize = 0.0, seconds_solve = 0.0;
};

// What the fit reads of the scan besides its scene, the same for every fit onto that scan: made
// once per scan and given to each fit (the coarse and the detailed level: refine.py), or made by
// fit_surface itself when none is given. On a 1M-vertex scan it takes ~0.8 s (two threads).
struct ScanSurface {
  Faces faces;                    // the scan's faces, coincident vertices made one (coincident_vertices_merged)
  std::vector<std::uint8_t> rim;  // faces of that surface touching a boundary (faces_touching_boundary)
  Points vertex_normals;          // its mean-weighted unit vertex normals (zero rows where undefined)
  Eigen::VectorXd vertex_areas;   // its lumped vertex areas, 0 where the normal is undefined (never sampled)
  std::vector<int> z_order;       // z_ordered_vertices(vertices, vertex_areas): the samples' curve
};
ScanSurface scan_surface(const RayScene& scan, int threads = 0);

// S #k by 3 (finite), F #f by 3 (indices into S). Landmarks: landmark_faces (#L) face indices into F,
// landmark_bary #L by 3 barycentric coordinates on those faces, landmark_targets #L by 3 on the scan
// (L may be 0). Throws InvalidInput naming the problem, NumericalError when a solve fails.
SurfaceFitResult fit_surface(const RayScene& scan, const PointsRef& S, const FacesRef& F,
                             const Eigen::VectorXi& landmark_faces, const PointsRef& landmark_bary,
                             const PointsRef& landmark_targets, const SurfaceFitOptions& options = {});
// The same with the scan's surface made beforehand (scan_surface(scan)); one made for another scan
// is refused (InvalidInput).
SurfaceFitResult fit_surface(const RayScene& scan, const ScanSurface& surface, const PointsRef& S, const FacesRef& F,
                             const Eigen::VectorXi& landmark_faces, const PointsRef& landmark_bary,
                             const PointsRef& landmark_targets, const SurfaceFitOptions& options = {});

// Faces that touch a boundary edge (an edge used by exactly one face) as a #F flag: one ring of
// faces around every hole. Shared by the matching rules of the refinements.
std::vector<std::uint8_t> faces_touching_boundary(const Faces& F);

}  // namespace bodymodel
