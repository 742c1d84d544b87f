// libFuzzer target: the PCA (fit, project, reconstruct) of arbitrary data matrices, and the
// (generalized) Procrustes alignment of arbitrary shapes. Input format: fuzz_arrays.hpp.
#include <cstddef>
#include <cstdint>

#include "bodymodel/errors.hpp"
#include "bodymodel/pca.hpp"
#include "bodymodel/procrustes.hpp"
#include "fuzz_arrays.hpp"

using namespace bodymodel;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  fuzz::FuzzArrays in(data, size);
  const int rows = in.count(8), cols = in.count(36);
  RowMatrix X(rows, cols);
  for (int i = 0; i < rows; ++i)
    for (int j = 0; j < cols; ++j) X(i, j) = in.value();
  const int n_components = in.count(10) - 1;  // -1 = all
  const PcaMethod method = in.flag() ? PcaMethod::Svd : PcaMethod::Gram;
  try {
    const PcaModel m = pca_fit(X, n_components, method);
    const RowMatrix B = pca_project(m.mean, m.components, X);
    pca_reconstruct(m.mean, m.components, B);
  } catch (const InvalidInput&) {
  } catch (const NumericalError&) {
  }

  const int n_shapes = in.count(5);
  const Points stacked = in.points(40);
  ProcrustesOptions po;
  po.mode = in.flag() ? ProcrustesMode::Similarity : ProcrustesMode::Rigid;
  po.max_iterations = in.count(60) - 5;
  po.tolerance = in.value();
  const bool with_scale = in.flag();
  const Points target = in.flag() ? in.points(40) : in.points_exactly(static_cast<int>(stacked.rows()));
  try {
    generalized_procrustes(stacked, n_shapes, po);
  } catch (const InvalidInput&) {
  } catch (const NumericalError&) {
  }
  try {
    Eigen::Matrix3d R;
    Eigen::RowVector3d t;
    double s = 0.0;
    procrustes_align(stacked, target, with_scale, R, t, s);
  } catch (const InvalidInput&) {
  } catch (const NumericalError&) {
  }
  return 0;
}
