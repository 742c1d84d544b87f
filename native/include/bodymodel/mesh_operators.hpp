// Discrete differential operators on a triangle mesh, shared by the surface fit and its benchmark.
//
//   Eigen::VectorXd a = lumped_vertex_areas(V, F);     // one third of each adjacent face's area
//   Sparse L = cotangent_laplacian(V, F);              // L = D - W, positive semi-definite
//   Sparse K = thin_plate_energy(V, F);                // L' M^-1 L: x' K x is the thin-plate (bending) energy
//   auto s = even_area_samples(V, a, 3000);           // ~3000 vertices spread evenly over the surface
//
// Each half-cotangent of the Laplacian is clamped to [0, 1e3], so that an obtuse or degenerate
// triangle never gives a negative (non-smoothing) weight, and the lumped mass M has a floor (a vertex
// no face uses, or one of only degenerate faces, keeps K finite).
#pragma once
#include <Eigen/SparseCore>

#include <vector>

#include "bodymodel/types.hpp"

namespace bodymodel {

// Lumped vertex areas of (V, F): each face's area split equally among its three corners (#V).
Eigen::VectorXd lumped_vertex_areas(const PointsRef& V, const FacesRef& F);

// Cotangent Laplacian (#V by #V, symmetric, rows summing to zero), half-cotangents clamped to [0, 1e3].
Eigen::SparseMatrix<double> cotangent_laplacian(const PointsRef& V, const FacesRef& F);

// The thin-plate operator K = L' M^-1 L of (V, F): L the clamped cotangent Laplacian, M the lumped
// areas with a floor of 1e-6 of the mean vertex area. Symmetric positive semi-definite, on the 2-ring.
Eigen::SparseMatrix<double> thin_plate_energy(const PointsRef& V, const FacesRef& F);

// F with every vertex index replaced by the smallest index of a vertex at exactly the same
// position: the surface's own connectivity where a file repeats its vertices (a triangle soup, the
// seams of a texture atlas), so that rims are only where the surface ends. F itself when no
// position repeats. Vertices that are no longer used keep their rows in V.
Faces coincident_vertices_merged(const PointsRef& V, const FacesRef& F);

// A sample of the vertices spread evenly over the surface: `count` equal steps of area along a
// Morton (Z-order) curve through the points (systematic sampling with probability proportional to
// area[j]), so that a sample stands for the same area wherever the mesh is dense or sparse, and
// consecutive samples are neighbours in space. The answer does not depend on the vertex order,
// except among points in one cell of the curve (2^-21 of the bounding box per axis; ordered by
// index there). Vertices with area <= 0 (or not finite) are never taken; one whose area spans
// several steps is taken once, carrying them all. count <= 0 or no usable vertex: empty.
struct AreaSample {
  int vertex;
  double area;  // the area this sample stands for (the steps it covers); the samples' sum = sum(area)
};
std::vector<AreaSample> even_area_samples(const PointsRef& V, const Eigen::VectorXd& area, Eigen::Index count);
// Its two halves, for a surface sampled more than once (the fit's levels): the vertices it may take
// (area > 0 and finite, at a finite position) in the order of the curve through their bounding box,
// and the equal steps of area along such an order. even_area_samples(V, area, count) is
// even_area_samples_along(z_ordered_vertices(V, area), area, count).
std::vector<int> z_ordered_vertices(const PointsRef& V, const Eigen::VectorXd& area);
std::vector<AreaSample> even_area_samples_along(const std::vector<int>& order, const Eigen::VectorXd& area,
                                                Eigen::Index count);

}  // namespace bodymodel
