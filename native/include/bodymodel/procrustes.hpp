// Generalized Procrustes alignment of N shapes with the same k corresponding points.
//   aligned_i = s_i * shapes_i R_i^T + t_i     (rows are points; s_i = 1 in Rigid mode)
// Each step aligns every shape to the reference (Kabsch / Umeyama with a reflection guard,
// det R = +1), then the reference becomes the mean of the aligned shapes, centred at the origin.
// Units: in Similarity mode the reference is rescaled after each step to the MEAN CENTROID SIZE
// of the input shapes (centroid size = sqrt(sum |x - centroid|^2)), so aligned shapes stay in the
// data's units (mm). The first reference is shapes[0], centred. Stops when the reference moves by
// less than tolerance (relative, Frobenius) or after max_iterations.
#pragma once
#include <Eigen/Core>
#include <vector>

#include "bodymodel/types.hpp"

namespace bodymodel {

enum class ProcrustesMode { Rigid, Similarity };

struct ProcrustesOptions {
  ProcrustesMode mode = ProcrustesMode::Rigid;
  int max_iterations = 50;
  double tolerance = 1e-10;
};

struct ProcrustesResult {
  Points aligned;                           // N*k by 3: shape i is rows [i*k, (i+1)*k)
  std::vector<Eigen::Matrix3d> rotations;   // N, det +1
  Points translations;                      // N by 3
  Eigen::VectorXd scales;                   // N (all 1 in Rigid mode)
  Points reference;                         // #k by 3, centred
  int iterations = 0;
  bool converged = false;
  Eigen::Index points_per_shape() const { return reference.rows(); }
  // Shape i, aligned: #k by 3.
  PointsRef shape(Eigen::Index i) const {
    return aligned.middleRows(i * reference.rows(), reference.rows());
  }
};

// One similarity / rigid transform taking `source` onto `target` (weighted least squares,
// Kabsch / Umeyama, det R = +1): target ~ s * source R^T + t. weights: one per point, >= 0 with a
// positive sum, or empty for equal weights.
void procrustes_align(PointsRef source, PointsRef target, bool with_scale, Eigen::Matrix3d& R,
                      Eigen::RowVector3d& t, double& s, const Eigen::VectorXd& weights = Eigen::VectorXd());

// stacked: N shapes of k points each, stacked as N*k by 3 (shape i = rows [i*k, (i+1)*k)), which
// is numpy's (N,k,3) C-contiguous buffer, taken without a copy. k >= 3; every shape finite and
// not all its points on one line. Two passes over the data per iteration, no per-shape copies.
ProcrustesResult generalized_procrustes(PointsRef stacked, Eigen::Index n_shapes,
                                        const ProcrustesOptions& options = {});
// Convenience: the shapes as separate arrays (copied into one stacked array).
ProcrustesResult generalized_procrustes(const std::vector<Points>& shapes, const ProcrustesOptions& options = {});

}  // namespace bodymodel
