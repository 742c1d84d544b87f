// Array types shared by the whole native core.
// Every (k,3) array is row-major so that numpy (k,3) C-contiguous float64/int32
// arrays map onto it without a copy.
#pragma once
#include <Eigen/Core>
#include <cstdint>

namespace bodymodel {

using Points = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;   // #V by 3
using Faces = Eigen::Matrix<int, Eigen::Dynamic, 3, Eigen::RowMajor>;      // #F by 3 (triangles)
using PointsRef = Eigen::Ref<const Points>;
using FacesRef = Eigen::Ref<const Faces>;
using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

}  // namespace bodymodel
