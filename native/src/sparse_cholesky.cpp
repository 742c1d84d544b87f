// Supernodal multifrontal sparse Cholesky; see sparse_cholesky.hpp.
#include "bodymodel/sparse_cholesky.hpp"

#include <Eigen/Cholesky>
#include <Eigen/OrderingMethods>
#include <algorithm>
#include <list>
#include <memory>
#include <mutex>
#include <utility>

#include "bodymodel/errors.hpp"

namespace bodymodel {
namespace {

// The lower triangle of P A P' (CSC: column j's rows i >= j, sorted), each entry with the index of
// its value in A, and the elimination tree of that matrix.
struct PermutedLower {
  std::vector<int> start, row;
  std::vector<Eigen::Index> source;
  std::vector<int> row_start, row_cols;  // row k's entries left of the diagonal: its columns j < k
  std::vector<int> parent;
};

PermutedLower permuted_lower(const Eigen::SparseMatrix<double>& A, const std::vector<int>& old_of_new, bool sorted) {
  const int n = static_cast<int>(A.rows());
  std::vector<int> new_of_old(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) new_of_old[static_cast<size_t>(old_of_new[static_cast<size_t>(i)])] = i;
  PermutedLower p;
  p.start.assign(static_cast<size_t>(n) + 1, 0);
  const int* outer = A.outerIndexPtr();
  const int* inner = A.innerIndexPtr();
  for (int jo = 0; jo < n; ++jo)
    for (int q = outer[jo]; q < outer[jo + 1]; ++q) {
      const int i = new_of_old[static_cast<size_t>(inner[q])], j = new_of_old[static_cast<size_t>(jo)];
      if (i >= j) ++p.start[static_cast<size_t>(j) + 1];
    }
  for (int j = 0; j < n; ++j) p.start[static_cast<size_t>(j) + 1] += p.start[static_cast<size_t>(j)];
  std::vector<std::pair<int, Eigen::Index>> entries(static_cast<size_t>(p.start.back()));
  std::vector<int> fill(p.start.begin(), p.start.end() - 1);
  for (int jo = 0; jo < n; ++jo)
    for (int q = outer[jo]; q < outer[jo + 1]; ++q) {
      const int i = new_of_old[static_cast<size_t>(inner[q])], j = new_of_old[static_cast<size_t>(jo)];
      if (i >= j) entries[static_cast<size_t>(fill[static_cast<size_t>(j)]++)] = {i, q};
    }
  p.row.resize(entries.size());
  p.source.resize(entries.size());
  for (int j = 0; j < n; ++j) {
    if (sorted)
      std::sort(entries.begin() + p.start[static_cast<size_t>(j)], entries.begin() + p.start[static_cast<size_t>(j) + 1]);
    for (int q = p.start[static_cast<size_t>(j)]; q < p.start[static_cast<size_t>(j) + 1]; ++q) {
      p.row[static_cast<size_t>(q)] = entries[static_cast<size_t>(q)].first;
      p.source[static_cast<size_t>(q)] = entries[static_cast<size_t>(q)].second;
    }
  }
  // Elimination tree (Liu): row k's entries left of the diagonal, climbed with path compression.
  std::vector<int>& row_start = p.row_start;
  std::vector<int>& row_cols = p.row_cols;
  row_start.assign(static_cast<size_t>(n) + 1, 0);
  for (int j = 0; j < n; ++j)
    for (int q = p.start[static_cast<size_t>(j)]; q < p.start[static_cast<size_t>(j) + 1]; ++q)
      if (p.row[static_cast<size_t>(q)] > j) ++row_start[static_cast<size_t>(p.row[static_cast<size_t>(q)]) + 1];
  for (int i = 0; i < n; ++i) row_start[static_cast<size_t>(i) + 1] += row_start[static_cast<size_t>(i)];
  row_cols.resize(static_cast<size_t>(row_start.back()));
  std::vector<int> rfill(row_start.begin(), row_start.end() - 1);
  for (int j = 0; j < n; ++j)
    for (int q = p.start[static_cast<size_t>(j)]; q < p.start[static_cast<size_t>(j) + 1]; ++q) {
      const int i = p.row[static_cast<size_t>(q)];
      if (i > j) row_cols[static_cast<size_t>(rfill[static_cast<size_t>(i)]++)] = j;
    }
  p.parent.assign(static_cast<size_t>(n), -1);
  std::vector<int> ancestor(static_cast<size_t>(n), -1);
  for (int k = 0; k < n; ++k)
    for (int q = row_start[static_cast<size_t>(k)]; q < row_start[static_cast<size_t>(k) + 1]; ++q)
      for (int i = row_cols[static_cast<size_t>(q)]; i != -1 && i < k;) {
        const int next = ancestor[static_cast<size_t>(i)];
        ancestor[static_cast<size_t>(i)] = k;
        if (next == -1) p.parent[static_cast<size_t>(i)] = k;
        i = next;
      }
  return p;
}

// Off-diagonal entries per column of L (row subtrees: row k of L is the union of the etree paths
// from each of A's entries in row k up to k).
std::vector<int> column_counts(const PermutedLower& p) {
  const int n = static_cast<int>(p.parent.size());
  std::vector<int> count(static_cast<size_t>(n), 0), mark(static_cast<size_t>(n), -1);
  for (int k = 0; k < n; ++k) {
    mark[static_cast<size_t>(k)] = k;
    for (int q = p.row_start[static_cast<size_t>(k)]; q < p.row_start[static_cast<size_t>(k) + 1]; ++q)
      for (int t = p.row_cols[static_cast<size_t>(q)]; mark[static_cast<size_t>(t)] != k; t = p.parent[static_cast<size_t>(t)]) {
        ++count[static_cast<size_t>(t)];
        mark[static_cast<size_t>(t)] = k;
      }
  }
  return count;
}

// A postorder of the forest `parent` (children in increasing order): post[k] = the k-th node.
std::vector<int> postorder(const std::vector<int>& parent) {
  const int n = static_cast<int>(parent.size());
  std::vector<int> head(static_cast<size_t>(n), -1), next(static_cast<size_t>(n), -1), post, stack;
  for (int j = n - 1; j >= 0; --j)  // children lists, increasing
    if (parent[static_cast<size_t>(j)] != -1) {
      next[static_cast<size_t>(j)] = head[static_cast<size_t>(parent[static_cast<size_t>(j)])];
      head[static_cast<size_t>(parent[static_cast<size_t>(j)])] = j;
    }
  post.reserve(static_cast<size_t>(n));
  for (int root = 0; root < n; ++root) {
    if (parent[static_cast<size_t>(root)] != -1) continue;
    stack.push_back(root);
    while (!stack.empty()) {
      const int top = stack.back();
      const int child = head[static_cast<size_t>(top)];
      if (child == -1) {
        post.push_back(top);
        stack.pop_back();
      } else {
        head[static_cast<size_t>(top)] = next[static_cast<size_t>(child)];
        stack.push_back(child);
      }
    }
  }
  return post;
}

// Entries a supernode of nc columns and m rows stores (its panel's lower trapezoid).
double stored(double nc, double m) { return nc * m - nc * (nc - 1.0) / 2.0; }

// Relaxed amalgamation, CHOLMOD's rule: a child merged into its parent may store explicit zeros,
// up to 80 % of the merged supernode's entries while it has at most 16 columns, 10 % up to 48,
// 5 % beyond; up to 4 columns always. Fewer, larger fronts make the dense kernels efficient.
bool merge_is_cheap(int columns, double zero_fraction) {
  if (columns <= 4) return true;
  if (columns <= 16) return zero_fraction < 0.8;
  if (columns <= 48) return zero_fraction < 0.1;
  return zero_fraction < 0.05;
}

}  // namespace

void SupernodalCholesky::analyze(const Sparse& A) {
  factored_ = false;
  if (A.rows() != A.cols()) throw InvalidInput("Sparse Cholesky: the matrix is not square.");
  n_ = A.rows();
  a_nonzeros_ = A.nonZeros();
  const int n = static_cast<int>(n_);
  if (!A.isCompressed()) throw InvalidInput("Sparse Cholesky: the matrix must be compressed.");

  // ---- ordering: AMD, then a postorder of its elimination tree (same fill, consecutive subtrees)
  Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, int> amd;
  Eigen::AMDOrdering<int>()(A, amd);
  std::vector<int> order(amd.indices().data(), amd.indices().data() + n);  // new -> old
  {
    const PermutedLower first = permuted_lower(A, order, false);
    const std::vector<int> post = postorder(first.parent);
    std::vector<int> composed(static_cast<size_t>(n));
    for (int k = 0; k < n; ++k) composed[static_cast<size_t>(k)] = order[static_cast<size_t>(post[static_cast<size_t>(k)])];
    order = std::move(composed);
  }
  old_of_new_ = order;
  const PermutedLower C = permuted_lower(A, order, true);
  Eigen::Index on_diagonal = 0;
  for (int j = 0; j < n; ++j)
    for (int q = C.start[static_cast<size_t>(j)]; q < C.start[static_cast<size_t>(j) + 1]; ++q) on_diagonal += C.row[static_cast<size_t>(q)] == j;
  if (2 * static_cast<Eigen::Index>(C.row.size()) - on_diagonal != A.nonZeros())  // each off-diagonal entry twice
    throw InvalidInput("Sparse Cholesky: the matrix's pattern is not symmetric (store both triangles).");
  const std::vector<int> count = column_counts(C);

  // ---- fundamental supernodes, then relaxed amalgamation (child into parent when adjacent)
  std::vector<int> first{0};
  for (int j = 1; j < n; ++j)
    if (!(C.parent[static_cast<size_t>(j) - 1] == j && count[static_cast<size_t>(j) - 1] == count[static_cast<size_t>(j)] + 1))
      first.push_back(j);
  first.push_back(n);
  const int S0 = static_cast<int>(first.size()) - 1;
  std::vector<int> sn_of_col(static_cast<size_t>(n));
  for (int s = 0; s < S0; ++s)
    for (int j = first[static_cast<size_t>(s)]; j < first[static_cast<size_t>(s) + 1]; ++j) sn_of_col[static_cast<size_t>(j)] = s;
  // per fundamental supernode: columns, rows (its first column's count + 1), true entries, parent
  std::vector<int> nc(static_cast<size_t>(S0)), m(static_cast<size_t>(S0)), sparent(static_cast<size_t>(S0), -1);
  std::vector<double> truth(static_cast<size_t>(S0), 0.0);
  std::vector<int> start_col(first.begin(), first.end() - 1);
  std::vector<char> absorbed(static_cast<size_t>(S0), 0);  // merged into its parent (which now starts at its columns)
  for (int s = 0; s < S0; ++s) {
    const int c0 = first[static_cast<size_t>(s)], c1 = first[static_cast<size_t>(s) + 1];
    nc[static_cast<size_t>(s)] = c1 - c0;
    m[static_cast<size_t>(s)] = count[static_cast<size_t>(c0)] + 1;
    for (int j = c0; j < c1; ++j) truth[static_cast<size_t>(s)] += count[static_cast<size_t>(j)] + 1.0;
    const int pc = C.parent[static_cast<size_t>(c1) - 1];
    sparent[static_cast<size_t>(s)] = pc == -1 ? -1 : sn_of_col[static_cast<size_t>(pc)];
  }
  for (int s = 0; s < S0; ++s) {
    const int p = sparent[static_cast<size_t>(s)];
    if (p == -1 || start_col[static_cast<size_t>(p)] != start_col[static_cast<size_t>(s)] + nc[static_cast<size_t>(s)]) continue;
    const int cols = nc[static_cast<size_t>(s)] + nc[static_cast<size_t>(p)];
    const int rows = nc[static_cast<size_t>(s)] + m[static_cast<size_t>(p)];
    const double total = stored(cols, rows);
    const double zeros = total - truth[static_cast<size_t>(s)] - truth[static_cast<size_t>(p)];
    if (!merge_is_cheap(cols, zeros / total)) continue;
    start_col[static_cast<size_t>(p)] = start_col[static_cast<size_t>(s)];
    nc[static_cast<size_t>(p)] = cols;
    m[static_cast<size_t>(p)] = rows;
    truth[static_cast<size_t>(p)] += truth[static_cast<size_t>(s)];
    absorbed[static_cast<size_t>(s)] = 1;
  }
  first_col_.clear();
  for (int s = 0; s < S0; ++s)
    if (!absorbed[static_cast<size_t>(s)]) first_col_.push_back(start_col[static_cast<size_t>(s)]);
  first_col_.push_back(n);
  const int S = static_cast<int>(first_col_.size()) - 1;
  for (int s = 0; s < S; ++s)
    if (first_col_[static_cast<size_t>(s)] >= first_col_[static_cast<size_t>(s) + 1])
      throw NumericalError("Sparse Cholesky: the supernodes do not partition the columns.");
  for (int s = 0; s < S; ++s)
    for (int j = first_col_[static_cast<size_t>(s)]; j < first_col_[static_cast<size_t>(s) + 1]; ++j) sn_of_col[static_cast<size_t>(j)] = s;
  parent_.assign(static_cast<size_t>(S), -1);
  for (int s = 0; s < S; ++s) {
    const int pc = C.parent[static_cast<size_t>(first_col_[static_cast<size_t>(s) + 1]) - 1];
    parent_[static_cast<size_t>(s)] = pc == -1 ? -1 : sn_of_col[static_cast<size_t>(pc)];
  }
  child_start_.assign(static_cast<size_t>(S) + 1, 0);
  for (int s = 0; s < S; ++s)
    if (parent_[static_cast<size_t>(s)] != -1) ++child_start_[static_cast<size_t>(parent_[static_cast<size_t>(s)]) + 1];
  for (int s = 0; s < S; ++s) child_start_[static_cast<size_t>(s) + 1] += child_start_[static_cast<size_t>(s)];
  children_.assign(static_cast<size_t>(child_start_.back()), 0);
  {
    std::vector<int> fill(child_start_.begin(), child_start_.end() - 1);
    for (int s = 0; s < S; ++s)
      if (parent_[static_cast<size_t>(s)] != -1) children_[static_cast<size_t>(fill[static_cast<size_t>(parent_[static_cast<size_t>(s)])]++)] = s;
  }

  // ---- each supernode's rows: its columns, then the union of its columns' entries of A below it
  // and its children's update rows below it (every child's update rows lie in its columns or below)
  row_start_.assign(1, 0);
  rows_.clear();
  std::vector<int> mark(static_cast<size_t>(n), -1), below;
  for (int s = 0; s < S; ++s) {
    const int c0 = first_col_[static_cast<size_t>(s)], c1 = first_col_[static_cast<size_t>(s) + 1];
    below.clear();
    for (int j = c0; j < c1; ++j)
      for (int q = C.start[static_cast<size_t>(j)]; q < C.start[static_cast<size_t>(j) + 1]; ++q) {
        const int i = C.row[static_cast<size_t>(q)];
        if (i >= c1 && mark[static_cast<size_t>(i)] != s) {
          mark[static_cast<size_t>(i)] = s;
          below.push_back(i);
        }
      }
    for (int q = child_start_[static_cast<size_t>(s)]; q < child_start_[static_cast<size_t>(s) + 1]; ++q) {
      const int ch = children_[static_cast<size_t>(q)];
      const int chc = first_col_[static_cast<size_t>(ch) + 1] - first_col_[static_cast<size_t>(ch)];
      for (int r = row_start_[static_cast<size_t>(ch)] + chc; r < row_start_[static_cast<size_t>(ch) + 1]; ++r) {
        const int i = rows_[static_cast<size_t>(r)];
        if (i >= c1 && mark[static_cast<size_t>(i)] != s) {
          mark[static_cast<size_t>(i)] = s;
          below.push_back(i);
        }
      }
    }
    std::sort(below.begin(), below.end());
    for (int j = c0; j < c1; ++j) rows_.push_back(j);
    rows_.insert(rows_.end(), below.begin(), below.end());
    row_start_.push_back(static_cast<int>(rows_.size()));
  }

  // ---- where each child's update rows and each of A's entries land in a front
  std::vector<int> pos(static_cast<size_t>(n), -1);
  rel_start_.assign(static_cast<size_t>(S) + 1, 0);
  rel_.clear();
  amap_start_.assign(1, 0);
  amap_src_.clear();
  amap_dst_.clear();
  panel_start_.assign(1, 0);
  std::vector<std::vector<int>> rel_of(static_cast<size_t>(S));
  for (int s = 0; s < S; ++s) {
    const int c0 = first_col_[static_cast<size_t>(s)], c1 = first_col_[static_cast<size_t>(s) + 1];
    const int r0 = row_start_[static_cast<size_t>(s)], ms = row_start_[static_cast<size_t>(s) + 1] - r0;
    for (int r = 0; r < ms; ++r) pos[static_cast<size_t>(rows_[static_cast<size_t>(r0 + r)])] = r;
    for (int j = c0; j < c1; ++j)
      for (int q = C.start[static_cast<size_t>(j)]; q < C.start[static_cast<size_t>(j) + 1]; ++q) {
        amap_src_.push_back(C.source[static_cast<size_t>(q)]);
        amap_dst_.push_back(static_cast<Eigen::Index>(pos[static_cast<size_t>(C.row[static_cast<size_t>(q)])]) +
                            static_cast<Eigen::Index>(j - c0) * ms);
      }
    amap_start_.push_back(static_cast<int>(amap_src_.size()));
    for (int q = child_start_[static_cast<size_t>(s)]; q < child_start_[static_cast<size_t>(s) + 1]; ++q) {
      const int ch = children_[static_cast<size_t>(q)];
      const int chc = first_col_[static_cast<size_t>(ch) + 1] - first_col_[static_cast<size_t>(ch)];
      auto& rel = rel_of[static_cast<size_t>(ch)];
      for (int r = row_start_[static_cast<size_t>(ch)] + chc; r < row_start_[static_cast<size_t>(ch) + 1]; ++r) {
        const int at = pos[static_cast<size_t>(rows_[static_cast<size_t>(r)])];
        if (at < 0) throw NumericalError("Sparse Cholesky: a child's update row is missing from its parent.");
        rel.push_back(at);
      }
    }
    for (int r = 0; r < ms; ++r) pos[static_cast<size_t>(rows_[static_cast<size_t>(r0 + r)])] = -1;
    panel_start_.push_back(panel_start_.back() + static_cast<Eigen::Index>(ms) * (c1 - c0));
  }
  for (int s = 0; s < S; ++s) {
    rel_start_[static_cast<size_t>(s) + 1] = rel_start_[static_cast<size_t>(s)] + static_cast<int>(rel_of[static_cast<size_t>(s)].size());
    rel_.insert(rel_.end(), rel_of[static_cast<size_t>(s)].begin(), rel_of[static_cast<size_t>(s)].end());
  }
  values_.clear();  // sized by factorize (a shared analysis is kept without them)
}

namespace {
struct SharedAnalysis {
  Eigen::Index n;
  std::vector<int> outer, inner;  // the pattern
  std::shared_ptr<const SupernodalCholesky> analysis;
};
std::mutex shared_mutex;
std::list<SharedAnalysis> shared_analyses;  // most recently used first

bool same_pattern(const SharedAnalysis& e, const Eigen::SparseMatrix<double>& A) {
  const Eigen::Index n = A.cols(), nnz = A.nonZeros();
  return e.n == n && static_cast<Eigen::Index>(e.inner.size()) == nnz &&
         std::equal(e.outer.begin(), e.outer.end(), A.outerIndexPtr()) &&
         std::equal(e.inner.begin(), e.inner.end(), A.innerIndexPtr());
}
}  // namespace

bool SupernodalCholesky::analyze_shared(const Sparse& A) {
  if (A.isCompressed() && A.rows() == A.cols()) {
    std::lock_guard<std::mutex> lock(shared_mutex);
    for (auto it = shared_analyses.begin(); it != shared_analyses.end(); ++it)
      if (same_pattern(*it, A)) {
        *this = *it->analysis;
        shared_analyses.splice(shared_analyses.begin(), shared_analyses, it);
        return true;
      }
  }
  analyze(A);  // outside the lock (two threads may analyse one new pattern at once: both are right)
  SharedAnalysis e{n_, std::vector<int>(A.outerIndexPtr(), A.outerIndexPtr() + A.cols() + 1),
                   std::vector<int>(A.innerIndexPtr(), A.innerIndexPtr() + A.nonZeros()),
                   std::make_shared<const SupernodalCholesky>(*this)};
  std::lock_guard<std::mutex> lock(shared_mutex);
  shared_analyses.push_front(std::move(e));
  while (shared_analyses.size() > static_cast<size_t>(kAnalysesKept)) shared_analyses.pop_back();
  return false;
}

bool SupernodalCholesky::factorize(const Sparse& A) {
  factored_ = false;
  if (A.rows() != n_ || A.cols() != n_ || A.nonZeros() != a_nonzeros_)
    throw InvalidInput("Sparse Cholesky: the matrix does not have the analysed pattern.");
  const double* a = A.valuePtr();
  const int S = static_cast<int>(supernodes());
  values_.resize(static_cast<size_t>(panel_start_.back()));
  std::vector<Eigen::MatrixXd> update(static_cast<size_t>(S));
  Eigen::MatrixXd front;
  for (int s = 0; s < S; ++s) {
    const int nc = first_col_[static_cast<size_t>(s) + 1] - first_col_[static_cast<size_t>(s)];
    const int m = row_start_[static_cast<size_t>(s) + 1] - row_start_[static_cast<size_t>(s)];
    front.setZero(m, m);
    double* f = front.data();
    for (int q = amap_start_[static_cast<size_t>(s)]; q < amap_start_[static_cast<size_t>(s) + 1]; ++q)
      f[amap_dst_[static_cast<size_t>(q)]] += a[amap_src_[static_cast<size_t>(q)]];
    for (int q = child_start_[static_cast<size_t>(s)]; q < child_start_[static_cast<size_t>(s) + 1]; ++q) {
      const int ch = children_[static_cast<size_t>(q)];
      Eigen::MatrixXd& U = update[static_cast<size_t>(ch)];
      const int* rel = rel_.data() + rel_start_[static_cast<size_t>(ch)];
      const Eigen::Index mu = U.rows();
      for (Eigen::Index c = 0; c < mu; ++c) {
        double* fc = f + static_cast<Eigen::Index>(rel[c]) * m;
        const double* uc = U.data() + c * mu;
        for (Eigen::Index r = c; r < mu; ++r) fc[rel[r]] += uc[r];
      }
      U.resize(0, 0);
    }
    Eigen::Ref<Eigen::MatrixXd> f11(front.topLeftCorner(nc, nc));
    Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>> llt(f11);  // in place
    if (llt.info() != Eigen::Success) return false;
    if (m > nc) {
      auto f21 = front.bottomLeftCorner(m - nc, nc);
      front.topLeftCorner(nc, nc).triangularView<Eigen::Lower>().transpose().solveInPlace<Eigen::OnTheRight>(f21);
      auto f22 = front.bottomRightCorner(m - nc, m - nc);
      f22.selfadjointView<Eigen::Lower>().rankUpdate(f21, -1.0);
      update[static_cast<size_t>(s)] = f22;
    }
    std::copy(f, f + static_cast<Eigen::Index>(m) * nc, values_.data() + panel_start_[static_cast<size_t>(s)]);
  }
  factored_ = true;
  return true;
}

RowMatrix SupernodalCholesky::solve(const Eigen::Ref<const RowMatrix>& B) const {
  if (!factored_) throw NumericalError("Sparse Cholesky: solve called before a successful factorisation.");
  if (B.rows() != n_) throw InvalidInput("Sparse Cholesky: the right-hand side has the wrong number of rows.");
  const Eigen::Index k = B.cols();
  RowMatrix Y(n_, k);
  for (Eigen::Index i = 0; i < n_; ++i) Y.row(i) = B.row(old_of_new_[static_cast<size_t>(i)]);
  const int S = static_cast<int>(supernodes());
  RowMatrix T;
  for (int s = 0; s < S; ++s) {  // L y = b
    const int c0 = first_col_[static_cast<size_t>(s)], nc = first_col_[static_cast<size_t>(s) + 1] - c0;
    const int r0 = row_start_[static_cast<size_t>(s)], m = row_start_[static_cast<size_t>(s) + 1] - r0;
    const Eigen::Map<const Eigen::MatrixXd> P(values_.data() + panel_start_[static_cast<size_t>(s)], m, nc);
    auto ys = Y.middleRows(c0, nc);
    P.topRows(nc).triangularView<Eigen::Lower>().solveInPlace(ys);
    if (m > nc) {
      T.noalias() = P.bottomRows(m - nc) * ys;
      for (int t = 0; t < m - nc; ++t) Y.row(rows_[static_cast<size_t>(r0 + nc + t)]) -= T.row(t);
    }
  }
  for (int s = S - 1; s >= 0; --s) {  // L' x = y
    const int c0 = first_col_[static_cast<size_t>(s)], nc = first_col_[static_cast<size_t>(s) + 1] - c0;
    const int r0 = row_start_[static_cast<size_t>(s)], m = row_start_[static_cast<size_t>(s) + 1] - r0;
    const Eigen::Map<const Eigen::MatrixXd> P(values_.data() + panel_start_[static_cast<size_t>(s)], m, nc);
    auto ys = Y.middleRows(c0, nc);
    if (m > nc) {
      T.resize(m - nc, k);
      for (int t = 0; t < m - nc; ++t) T.row(t) = Y.row(rows_[static_cast<size_t>(r0 + nc + t)]);
      ys.noalias() -= P.bottomRows(m - nc).transpose() * T;
    }
    P.topRows(nc).triangularView<Eigen::Lower>().transpose().solveInPlace(ys);
  }
  RowMatrix X(n_, k);
  for (Eigen::Index i = 0; i < n_; ++i) X.row(old_of_new_[static_cast<size_t>(i)]) = Y.row(i);
  return X;
}

Eigen::Index SupernodalCholesky::factor_entries() const {
  Eigen::Index total = 0;
  for (Eigen::Index s = 0; s < supernodes(); ++s) {
    const Eigen::Index nc = first_col_[static_cast<size_t>(s) + 1] - first_col_[static_cast<size_t>(s)];
    const Eigen::Index m = row_start_[static_cast<size_t>(s) + 1] - row_start_[static_cast<size_t>(s)];
    total += nc * m - nc * (nc - 1) / 2;
  }
  return total;
}

}  // namespace bodymodel
