// Catmull-Clark subdivision of a quad (or mixed) cage as sparse linear operators (OpenSubdiv Far),
// and the least-squares cage fit that inverts it.
//
//   Cage cage{n_vertices, face_vertices, face_counts};     // polygons as a flat index list
//   SubdivisionSurface sd = SubdivisionSurface::build(cage, {level = 2});
//   Points refined = sd.refine(C);           // == S * C, S = sd.refine_operator() (#R by #C sparse)
//   Points limit   = sd.limit_positions(C);  // == Lp * C: the limit surface at the refined vertices
//   Points normals = sd.limit_normals(C);    // unit (Du C) x (Dv C), oriented like the faces
//   CageFit fit(sd.refine_operator(), cage_laplacian(cage), mu);   // factorised once
//   Points C2 = fit.solve(X);                // argmin |S C2 - X|^2 + mu |Lap (C2 - prior)|^2
//
// Subdivision rules (Sdc options), chosen to match Blender's Subdivision Surface modifier
// defaults (3.x/4.x: Catmull-Clark, "Boundary Smooth: All", "Use Creases" with no creases set,
// "UV Smooth: Keep Boundaries" which only affects UVs):
//   scheme                   Sdc::SCHEME_CATMARK
//   VtxBoundaryInterpolation VTX_BOUNDARY_EDGE_ONLY   (Blender "All": boundary edges smooth,
//                                                      corners not pinned; "Keep Corners" would
//                                                      be VTX_BOUNDARY_EDGE_AND_CORNER)
//   FVarLinearInterpolation  FVAR_LINEAR_BOUNDARIES   (no face-varying data used here)
//   CreasingMethod           CREASE_UNIFORM, no sharpness (Blender sends none without creases)
//   TriangleSubdivision      TRI_SUB_CATMARK          (Blender's default for triangles)
// Blender with "Use Limit Surface" OFF shows the level-L refined vertices = refine(); with it ON
// it shows their limit positions = limit_positions(). tests/blender checks both against Blender.
//
// Refined vertex order: OpenSubdiv's level-L order with vertex children first, so refined vertex
// i < #C (the first #C rows of S) is the child of cage vertex i, at every level.
#pragma once
#include <Eigen/Core>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <vector>

#include "bodymodel/types.hpp"

namespace bodymodel {

using SparseMatrix = Eigen::SparseMatrix<double, Eigen::RowMajor>;  // rows = outputs, cols = cage
using Quads = Eigen::Matrix<int, Eigen::Dynamic, 4, Eigen::RowMajor>;  // #Q by 4

// A polygon cage: face f has face_counts[f] corners, listed in face_vertices (flat, in order).
// Faces must have >= 3 corners; indices in [0, n_vertices); a consistent winding is expected.
struct Cage {
  int n_vertices = 0;
  std::vector<int> face_vertices;
  std::vector<int> face_counts;
};

enum class BoundaryRule {
  EdgeOnly,       // smooth boundary, corners not pinned (Blender "All", its default)
  EdgeAndCorner,  // corners (valence-2 boundary vertices) kept sharp (Blender "Keep Corners")
};

struct SubdivisionOptions {
  int level = 2;                                  // uniform refinement level, 1..3
  BoundaryRule boundary = BoundaryRule::EdgeOnly;
  bool limit = true;                              // also build the limit position/tangent operators
};

class SubdivisionSurface {
 public:
  // Throws InvalidInput for a bad cage (index out of range, face with < 3 corners, level out of
  // range, topology OpenSubdiv rejects, e.g. a non-manifold edge) with a sentence naming it.
  static SubdivisionSurface build(const Cage& cage, const SubdivisionOptions& options = {});

  int level() const { return level_; }
  int n_cage_vertices() const { return n_cage_; }
  int n_refined_vertices() const { return static_cast<int>(S_.rows()); }
  BoundaryRule boundary() const { return boundary_; }
  bool has_limit() const { return Lp_.rows() > 0; }

  // #R by #C: refined = S * cage. Every row sums to 1 (affine invariance).
  const SparseMatrix& refine_operator() const { return S_; }
  // #R by #C: limit positions of the refined vertices; first and second limit tangents
  // (rows sum to 0). Empty when built with limit = false.
  const SparseMatrix& limit_operator() const { return Lp_; }
  const SparseMatrix& limit_du_operator() const { return Du_; }
  const SparseMatrix& limit_dv_operator() const { return Dv_; }

  // #Q by 4 refined quads (Catmull-Clark output is all quads), same winding as the cage faces.
  const Quads& refined_quads() const { return quads_; }
  // #2Q by 3: each quad (a b c d) split into (a b c) and (a c d).
  Faces refined_triangles() const;

  // cage #C by 3 -> #R by 3. Throw InvalidInput when cage has the wrong number of rows.
  Points refine(const PointsRef& cage) const;
  Points limit_positions(const PointsRef& cage) const;
  // Unit limit normals (Du C) x (Dv C) at the refined vertices, each oriented like the refined
  // quads around it (outward for an outward-wound cage); (0,0,0) where the tangents vanish.
  Points limit_normals(const PointsRef& cage) const;

 private:
  int level_ = 0;
  int n_cage_ = 0;
  BoundaryRule boundary_ = BoundaryRule::EdgeOnly;
  SparseMatrix S_, Lp_, Du_, Dv_;
  Quads quads_;
};

// One-shot helpers.
SparseMatrix subdivision_matrix(const Cage& cage, int level,
                                BoundaryRule boundary = BoundaryRule::EdgeOnly);

// #C by #C uniform graph Laplacian of the cage's edges: (L c)_i = c_i - mean of its neighbours.
// Isolated vertices get a zero row.
SparseMatrix cage_laplacian(const Cage& cage);

// Sparse least-squares cage fit, factorised once and solved for many targets:
//   argmin_C |S C - X|^2 + mu |Lap (C - P)|^2      (P = prior, zero unless given)
// Normal equations (S^T S + mu Lap^T Lap) C = S^T X + mu Lap^T Lap P, factorised with
// SimplicialLDLT in the constructor. S #R by #C with #R >= #C; mu >= 0 (mu = 0 needs S of full
// column rank: true for any uniform Catmull-Clark refinement). Throws InvalidInput on bad
// shapes, NumericalError when the factorisation fails (rank deficient).
class CageFit {
 public:
  CageFit(const SparseMatrix& S, const SparseMatrix& laplacian, double mu);
  Points solve(const PointsRef& targets) const;                       // X #R by 3
  Points solve(const PointsRef& targets, const PointsRef& prior) const;  // P #C by 3
  int n_cage_vertices() const { return static_cast<int>(St_.rows()); }
  int n_targets() const { return static_cast<int>(St_.cols()); }
  double mu() const { return mu_; }

 private:
  Eigen::SparseMatrix<double> St_;     // S^T, column-major (#C by #R)
  Eigen::SparseMatrix<double> LtL_;    // Lap^T Lap
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt_;
  double mu_ = 0.0;
};

}  // namespace bodymodel
