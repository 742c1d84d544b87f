// Graph steps of the add-on's skin weights (addon/bodymodel/core/skinning.py keeps the rules and
// a numpy fallback; these are the same rules, fast on a 100k-vertex template).
//
//   RowMatrix D = segment_distances(P, H, T);                   // (n,B) point-to-segment distances
//   Edges E = mesh_edges(F, n);                                 // (E,2): the undirected edges, sorted
//   Eigen::VectorXi c = graph_components(n, ea, eb);            // smallest vertex index per component
//   Eigen::VectorXi l = propagate_labels(labels, ea, eb);       // -1 filled from labelled neighbours
//   WeightsF W = diffuse_labels(labels, n_labels, ea, eb, k);   // one-hot labels diffused k times
//
// The graph is given by its undirected edges (ea[e], eb[e]), each listed once, vertex indices in
// [0, n). Everything is deterministic (the result does not depend on the thread count).
#pragma once
#include <Eigen/Core>

#include "bodymodel/types.hpp"

namespace bodymodel {

using IndexVector = Eigen::VectorXi;
using IndexVectorRef = Eigen::Ref<const Eigen::VectorXi>;
using WeightsF = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Edges = Eigen::Matrix<int, Eigen::Dynamic, 2, Eigen::RowMajor>;

// D(i, b) = distance of P.row(i) to the segment H.row(b) -> T.row(b) (a zero-length segment: to H).
// The same formula as skinning.segment_distances in numpy, but rounded differently (numpy's dot
// product goes through BLAS): it agrees to ~1e-13 of the coordinates, not bit for bit.
RowMatrix segment_distances(const PointsRef& P, const PointsRef& H, const PointsRef& T);

// The undirected edges (a, b), a < b, of the triangles F (indices in [0, n)), each once, sorted by
// (a, b); edges of a face with a repeated vertex that join a vertex to itself are left out.
Edges mesh_edges(const FacesRef& F, int n);

// Connected component of each of the n vertices, named by its smallest vertex index.
IndexVector graph_components(int n, const IndexVectorRef& ea, const IndexVectorRef& eb);

// labels (n,) with -1 = unknown: layer by layer (Jacobi), each unknown vertex with a labelled
// neighbour takes the smallest label among its labelled neighbours, until nothing changes or
// max_iterations layers. Vertices out of reach stay -1.
IndexVector propagate_labels(const IndexVectorRef& labels, const IndexVectorRef& ea, const IndexVectorRef& eb,
                             int max_iterations = 10000);

// W (n, n_labels) float32: starts one-hot (W[i, labels[i]] = 1) and takes `iterations` steps of
//   W_i <- 0.5 W_i + (0.5 / deg_i) sum_{j ~ i} W_j      (float32; vertices without edges keep theirs)
// each neighbour sum added in float32 in edge order (numpy's neighbour order in skinning.py: the
// edges where the vertex is ea, then those where it is eb). Work is skipped only where it would
// give the same bits: per row and group of 4 labels, only what changed around it in the last step
// is recomputed (a group that is all 0 or all 1 around a row stays exactly so), and rows are
// visited in breadth-first order. Denormals are flushed to zero. The result does not depend on
// the thread count (threads <= 0: all OpenMP threads).
WeightsF diffuse_labels(const IndexVectorRef& labels, int n_labels, const IndexVectorRef& ea,
                        const IndexVectorRef& eb, int iterations, int threads = 0);

}  // namespace bodymodel
