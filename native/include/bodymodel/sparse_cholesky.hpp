// Sparse Cholesky factorisation, supernodal and multifrontal: A = P' L L' P for a symmetric positive
// definite A, with the work done in dense blocks.
//
//   SupernodalCholesky chol;
//   chol.analyze(A);               // once per pattern: ordering, elimination tree, supernodes
//   chol.analyze_shared(A);        // the same, reusing this process's analysis of an identical pattern
//   if (!chol.factorize(A)) ...    // any values on that pattern (false: A is not positive definite)
//   RowMatrix X = chol.solve(B);   // B #n by any number of right-hand sides
//
// Why: Eigen's SimplicialLDLT factors one column at a time with scattered sparse updates; on the
// surface fit's systems (a thin-plate energy on a 12.5k-vertex body mesh: 0.8 M entries in L) it
// runs at ~0.5 GFlop/s. Here columns whose structure is nested (a supernode) are factored together
// as one dense front, and each front's Schur complement goes to its parent's front (extend-add), so
// almost all the arithmetic is Eigen's blocked dense Cholesky, triangular solve and rank update.
//
// The ordering is Eigen's AMD (the same fill as SimplicialLDLT's), followed by a postorder of its
// elimination tree (the same fill again, but the columns of each supernode and of each subtree are
// consecutive). Supernodes are the fundamental ones (column j + 1 joins j when j's parent is j + 1
// and their structures nest exactly), then relaxed: a child supernode is merged into its parent when
// the zeros this stores explicitly are few (see relaxed_amalgamation in the source).
//
// Cholesky, not LDL': A must be positive definite, not only semi-definite (the non-rigid ICP's
// affine-per-vertex systems can be singular on a flat template, and keep Eigen's LDL'; the surface
// fit's always hold a positive pull to the start shape on every vertex).
// A must be stored with both triangles (a symmetric pattern and symmetric values); only the entries
// on or below the diagonal of the permuted matrix are read. Deterministic.
#pragma once
#include <Eigen/SparseCore>
#include <vector>

#include "bodymodel/types.hpp"

namespace bodymodel {

class SupernodalCholesky {
 public:
  using Sparse = Eigen::SparseMatrix<double>;  // column-major, as assembled by the fits

  // Ordering and symbolic factorisation of A's pattern (square, compressed, both triangles stored).
  // Throws InvalidInput when A is not square or its pattern is not symmetric.
  void analyze(const Sparse& A);
  // analyze(A), but a pattern analysed by analyze_shared before (in this process, by any thread: the
  // surface fit's system depends only on the template's faces, the same for every scan of a run) is
  // copied from a cache of the last kAnalysesKept patterns instead (identical result; the patterns
  // are compared entry by entry). Returns true when the analysis came from the cache.
  bool analyze_shared(const Sparse& A);
  static constexpr int kAnalysesKept = 4;
  // Numeric factorisation of A, which must have the analysed pattern (same nonzeros, same order).
  // Returns false when A is not (numerically) positive definite.
  bool factorize(const Sparse& A);
  // X = A^-1 B, B #n by any number of columns. Only after a successful factorize.
  RowMatrix solve(const Eigen::Ref<const RowMatrix>& B) const;

  Eigen::Index rows() const { return n_; }
  Eigen::Index supernodes() const { return static_cast<Eigen::Index>(first_col_.size()) - 1; }
  Eigen::Index factor_entries() const;  // entries of L stored (the dense panels' lower parts)

 private:
  Eigen::Index n_ = 0, a_nonzeros_ = 0;
  bool factored_ = false;
  std::vector<int> old_of_new_;                 // P: row new of P A P' is row old_of_new_[new] of A
  std::vector<int> first_col_;                  // supernode s holds columns first_col_[s] .. first_col_[s+1]-1
  std::vector<int> row_start_, rows_;           // rows_[row_start_[s] ..]: s's rows (its columns first), sorted
  std::vector<int> parent_;                     // parent supernode (-1 at a root)
  std::vector<int> child_start_, children_;     // children_[child_start_[s] ..]: s's child supernodes
  std::vector<int> rel_start_, rel_;            // rel_[rel_start_[c] ..]: where child c's update rows sit in its parent's front
  std::vector<int> amap_start_;                 // A's entries of supernode s: amap_src_/amap_dst_[amap_start_[s] ..]
  std::vector<Eigen::Index> amap_src_, amap_dst_;  // value index in A -> index in s's front (column-major)
  std::vector<Eigen::Index> panel_start_;       // L's panel of s: m x nc column-major at values_[panel_start_[s]]
  std::vector<double> values_;
};

}  // namespace bodymodel
