// Principal component analysis of N samples of dimension D (paper eq. 10-14), for N << D.
//   mean = 1/N sum x_i,  S = 1/N sum (x_i - mean)(x_i - mean)^T   (1/N, as in eq. 11)
// S (D by D) is never formed: Gram = eigen-decomposition of the N by N matrix Xc Xc^T
// (multithreaded product), Svd = thin BDCSVD of the centred N by D data.
// Components are orthonormal rows sorted by decreasing variance; t = min(n_components, N-1),
// less the components whose variance is ~0 (numerical rank). Each component's sign is fixed so
// that its entry of largest magnitude is positive (Gram and Svd then agree).
#pragma once
#include <Eigen/Core>

#include "bodymodel/types.hpp"

namespace bodymodel {

enum class PcaMethod { Gram, Svd };

struct PcaModel {
  Eigen::RowVectorXd mean;  // D
  RowMatrix components;     // t by D, orthonormal rows
  Eigen::VectorXd variances;  // t, decreasing, 1/N normalisation
  double total_variance = 0.0;  // sum of all variances = |Xc|_F^2 / N
};

// X: N by D (N >= 2, finite), n_components >= 1.
PcaModel pca_fit(const Eigen::Ref<const RowMatrix>& X, int n_components, PcaMethod method = PcaMethod::Gram);

// (X - mean) components^T : M by t.
RowMatrix pca_project(const Eigen::Ref<const Eigen::RowVectorXd>& mean, const Eigen::Ref<const RowMatrix>& components,
                      const Eigen::Ref<const RowMatrix>& X);
// mean + B components : M by D.
RowMatrix pca_reconstruct(const Eigen::Ref<const Eigen::RowVectorXd>& mean,
                          const Eigen::Ref<const RowMatrix>& components, const Eigen::Ref<const RowMatrix>& B);

}  // namespace bodymodel
