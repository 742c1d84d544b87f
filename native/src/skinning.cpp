// Skin-weight steps: distances, mesh edges, components, label propagation, label diffusion. See skinning.hpp.
#include "bodymodel/skinning.hpp"

#include <omp.h>

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <sstream>
#include <vector>

#include "bodymodel/errors.hpp"

namespace bodymodel {
namespace {

void check_edges(int n, const IndexVectorRef& ea, const IndexVectorRef& eb) {
  if (n < 0) throw InvalidInput("the vertex count must be >= 0.");
  if (ea.size() != eb.size()) {
    std::ostringstream os;
    os << "the edge lists differ in length (" << ea.size() << " and " << eb.size() << "); give both ends of every edge.";
    throw InvalidInput(os.str());
  }
  for (Eigen::Index e = 0; e < ea.size(); ++e) {
    if (ea[e] < 0 || ea[e] >= n || eb[e] < 0 || eb[e] >= n) {
      std::ostringstream os;
      os << "edge " << e << " joins vertices " << ea[e] << " and " << eb[e] << " but there are " << n << " vertices.";
      throw InvalidInput(os.str());
    }
  }
}

// Neighbour lists in numpy's order for skinning.py: src = [ea, eb], dst = [eb, ea], stably sorted by
// src, i.e. per vertex first the edges where it is ea (in edge order), then those where it is eb.
struct Adjacency {
  std::vector<int> start;  // n + 1
  std::vector<int> nbr;
  Adjacency(int n, const IndexVectorRef& ea, const IndexVectorRef& eb) : start(static_cast<size_t>(n) + 1, 0) {
    const Eigen::Index m = ea.size();
    for (Eigen::Index e = 0; e < m; ++e) {
      ++start[static_cast<size_t>(ea[e]) + 1];
      ++start[static_cast<size_t>(eb[e]) + 1];
    }
    for (int i = 0; i < n; ++i) start[i + 1] += start[i];
    nbr.resize(static_cast<size_t>(2 * m));
    std::vector<int> fill(start.begin(), start.end() - 1);
    for (Eigen::Index e = 0; e < m; ++e) nbr[static_cast<size_t>(fill[ea[e]]++)] = eb[e];
    for (Eigen::Index e = 0; e < m; ++e) nbr[static_cast<size_t>(fill[eb[e]]++)] = ea[e];
  }
  Adjacency() = default;
  int degree(int i) const { return start[i + 1] - start[i]; }
};

// Breadth-first order of the vertices (each component from its smallest vertex): neighbours get
// nearby indices, so the rows a step reads together lie together in memory.
std::vector<int> bfs_order(const Adjacency& adj, int n) {
  std::vector<int> order;
  order.reserve(static_cast<size_t>(n));
  std::vector<char> seen(static_cast<size_t>(n), 0);
  for (int r = 0; r < n; ++r) {
    if (seen[r]) continue;
    seen[r] = 1;
    size_t head = order.size();
    order.push_back(r);
    while (head < order.size()) {
      const int i = order[head++];
      for (int k = adj.start[i]; k < adj.start[i + 1]; ++k) {
        const int j = adj.nbr[k];
        if (!seen[j]) {
          seen[j] = 1;
          order.push_back(j);
        }
      }
    }
  }
  return order;
}

int find_root(std::vector<int>& parent, int x) {
  while (parent[x] != x) {
    parent[x] = parent[parent[x]];
    x = parent[x];
  }
  return x;
}

}  // namespace

RowMatrix segment_distances(const PointsRef& P, const PointsRef& H, const PointsRef& T) {
  if (H.rows() != T.rows()) throw InvalidInput("heads and tails must have one row per segment.");
  const Eigen::Index n = P.rows(), B = H.rows();
  RowMatrix D(n, B);
  for (Eigen::Index b = 0; b < B; ++b) {
    const Eigen::RowVector3d h = H.row(b), d = T.row(b) - H.row(b);
    double L2 = d.dot(d);
    if (L2 == 0.0) L2 = 1e-30;
    for (Eigen::Index i = 0; i < n; ++i) {
      const Eigen::RowVector3d p = P.row(i);
      const double t = std::min(1.0, std::max(0.0, (p - h).dot(d) / L2));
      D(i, b) = (p - (h + t * d)).norm();
    }
  }
  return D;
}

Edges mesh_edges(const FacesRef& F, int n) {
  if (n < 0) throw InvalidInput("the vertex count must be >= 0.");
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    for (int c = 0; c < 3; ++c) {
      if (F(f, c) < 0 || F(f, c) >= n) {
        std::ostringstream os;
        os << "face " << f << " refers to vertex " << F(f, c) << " but there are " << n << " vertices.";
        throw InvalidInput(os.str());
      }
    }
  }
  // Counting sort by the smaller end, then each (short) bucket sorted and made unique.
  std::vector<int> start(static_cast<size_t>(n) + 1, 0);
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int c = 0; c < 3; ++c) {
      const int a = F(f, c), b = F(f, (c + 1) % 3);
      if (a != b) ++start[static_cast<size_t>(std::min(a, b)) + 1];
    }
  for (int i = 0; i < n; ++i) start[i + 1] += start[i];
  std::vector<int> hi(static_cast<size_t>(start[n]));
  std::vector<int> fill(start.begin(), start.end() - 1);
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int c = 0; c < 3; ++c) {
      const int a = F(f, c), b = F(f, (c + 1) % 3);
      if (a != b) hi[static_cast<size_t>(fill[std::min(a, b)]++)] = std::max(a, b);
    }
  std::vector<int> end(static_cast<size_t>(n));  // end of bucket i's unique run
  size_t m = 0;
  for (int i = 0; i < n; ++i) {
    const auto first = hi.begin() + start[i], last = hi.begin() + start[i + 1];
    std::sort(first, last);
    end[i] = static_cast<int>(std::unique(first, last) - hi.begin());
    m += static_cast<size_t>(end[i] - start[i]);
  }
  Edges E(static_cast<Eigen::Index>(m), 2);
  Eigen::Index r = 0;
  for (int i = 0; i < n; ++i) {
    for (int k = start[i]; k < end[i]; ++k, ++r) {
      E(r, 0) = i;
      E(r, 1) = hi[static_cast<size_t>(k)];
    }
  }
  return E;
}

IndexVector graph_components(int n, const IndexVectorRef& ea, const IndexVectorRef& eb) {
  check_edges(n, ea, eb);
  std::vector<int> parent(static_cast<size_t>(n));
  std::iota(parent.begin(), parent.end(), 0);
  for (Eigen::Index e = 0; e < ea.size(); ++e) {
    const int a = find_root(parent, ea[e]), b = find_root(parent, eb[e]);
    // the smaller root stays the root: every root is the smallest index of its set
    if (a < b) parent[b] = a;
    else if (b < a) parent[a] = b;
  }
  IndexVector c(n);
  for (int i = 0; i < n; ++i) c[i] = find_root(parent, i);
  return c;
}

IndexVector propagate_labels(const IndexVectorRef& labels, const IndexVectorRef& ea, const IndexVectorRef& eb,
                             int max_iterations) {
  const int n = static_cast<int>(labels.size());
  check_edges(n, ea, eb);
  const Adjacency adj(n, ea, eb);
  IndexVector out = labels;
  for (int i = 0; i < n; ++i) out[i] = std::max(out[i], -1);
  // Layer 1: unknown vertices next to a known one. Later layers: unknown neighbours of the last
  // layer (a vertex that had a known neighbour earlier was filled then), so each layer is exactly
  // one Jacobi sweep of the rule.
  std::vector<int> layer, next, value;
  std::vector<char> queued(static_cast<size_t>(n), 0);
  for (int i = 0; i < n; ++i) {
    if (out[i] >= 0) continue;
    for (int k = adj.start[i]; k < adj.start[i + 1]; ++k) {
      if (out[adj.nbr[k]] >= 0) {
        layer.push_back(i);
        queued[i] = 1;
        break;
      }
    }
  }
  for (int it = 0; it < max_iterations && !layer.empty(); ++it) {
    value.assign(layer.size(), -1);
    for (size_t q = 0; q < layer.size(); ++q) {
      const int i = layer[q];
      int best = -1;
      for (int k = adj.start[i]; k < adj.start[i + 1]; ++k) {
        const int l = out[adj.nbr[k]];
        if (l >= 0 && (best < 0 || l < best)) best = l;
      }
      value[q] = best;
    }
    for (size_t q = 0; q < layer.size(); ++q) out[layer[q]] = value[q];
    next.clear();
    for (const int i : layer) {
      for (int k = adj.start[i]; k < adj.start[i + 1]; ++k) {
        const int j = adj.nbr[k];
        if (out[j] < 0 && !queued[j]) {
          queued[j] = 1;
          next.push_back(j);
        }
      }
    }
    layer.swap(next);
  }
  return out;
}

namespace {

typedef float v4 __attribute__((vector_size(16)));

// The diffusion on rows padded to G groups of 4 columns (one SIMD register each: lane by lane the
// same float32 operations as one column at a time, so the same bits). Columns are independent, and
// so are groups: a group of a row is recomputed only when that group changed, in the row or in a
// neighbour, in the previous step (otherwise it would get the same value from the same inputs).
// One State word per row has a bit per group: "changed in the last step".
template <typename State>
void diffuse_groups(const Adjacency& adj, const std::vector<float>& inv, std::vector<v4>& w, int G, int iterations,
                    int nt) {
  const int n = static_cast<int>(inv.size());
  const State all = G >= static_cast<int>(8 * sizeof(State)) ? State(~State(0)) : State((State(1) << G) - 1);
  // step 1: the groups that are non-zero somewhere around a row (a group that is zero in a row and
  // all its neighbours stays exactly zero); later steps: the groups that changed
  std::vector<State> st1(static_cast<size_t>(n)), st2(static_cast<size_t>(n), 0);
  for (int i = 0; i < n; ++i) {
    State m = 0;
    for (int g = 0; g < G; ++g) {
      const v4 a = w[static_cast<size_t>(i) * G + g];
      if (a[0] != 0.0f || a[1] != 0.0f || a[2] != 0.0f || a[3] != 0.0f) m = State(m | (State(1) << g));
    }
    st1[i] = m;
  }
  // Double buffers (Jacobi): a step reads `cur` and writes the groups it recomputes into `nxt`,
  // then they swap. A group differs between the two only if it changed in the previous step, and
  // such a group is always recomputed, so `nxt` never needs a copy of the others.
  std::vector<v4> w2 = w;
  v4* cur = w.data();
  v4* nxt = w2.data();
  State* sc = st1.data();
  State* sn = st2.data();
  const v4 half = {0.5f, 0.5f, 0.5f, 0.5f};
  const v4 tiny = {FLT_MIN, FLT_MIN, FLT_MIN, FLT_MIN};
  const v4 zero = {0.0f, 0.0f, 0.0f, 0.0f};
  for (int it = 0; it < iterations; ++it) {
    bool any = false;
#pragma omp parallel for num_threads(nt) schedule(static) reduction(|| : any) if (n > 16384)
    for (int i = 0; i < n; ++i) {
      const int k0 = adj.start[i], k1 = adj.start[i + 1];
      State u = sc[i];
      for (int k = k0; k < k1; ++k) u = State(u | sc[adj.nbr[k]]);
      u = State(u & all);
      State changed = 0;
      if (k1 > k0 && u) {
        const v4* own = cur + static_cast<size_t>(i) * G;
        v4* dst = nxt + static_cast<size_t>(i) * G;
        const float si = inv[i];
        const v4 s = {si, si, si, si};
        for (State m = u; m; m = State(m & (m - 1))) {
          const int g = __builtin_ctzll(static_cast<unsigned long long>(m));
          v4 acc = zero;
          for (int k = k0; k < k1; ++k) acc += cur[static_cast<size_t>(adj.nbr[k]) * G + g];
          const v4 prod = acc * s;  // rounded on its own, as numpy does (no fused multiply-add)
          v4 v = half * own[g] + prod;
          v = (v < tiny) ? zero : v;  // denormals flushed (an operation on one costs ~100x); v >= 0
          dst[g] = v;
          const v4 o = own[g];
          if (v[0] != o[0] || v[1] != o[1] || v[2] != o[2] || v[3] != o[3]) changed = State(changed | (State(1) << g));
        }
      }
      sn[i] = changed;
      any = any || changed;
    }
    std::swap(cur, nxt);
    std::swap(sc, sn);
    if (!any) break;  // a fixed point: every later step would change nothing
  }
  if (cur != w.data()) w.swap(w2);
}

}  // namespace

WeightsF diffuse_labels(const IndexVectorRef& labels, int n_labels, const IndexVectorRef& ea,
                        const IndexVectorRef& eb, int iterations, int threads) {
  const int n = static_cast<int>(labels.size());
  check_edges(n, ea, eb);
  if (n_labels <= 0) throw InvalidInput("n_labels must be >= 1.");
  for (int i = 0; i < n; ++i) {
    if (labels[i] < 0 || labels[i] >= n_labels) {
      std::ostringstream os;
      os << "vertex " << i << " has label " << labels[i] << "; every label must be in [0, " << n_labels << ").";
      throw InvalidInput(os.str());
    }
  }
  const int B = n_labels;
  if (n == 0 || ea.size() == 0 || iterations <= 0) {
    WeightsF W = WeightsF::Zero(n, B);
    for (int i = 0; i < n; ++i) W(i, labels[i]) = 1.0f;
    return W;
  }
  // The rows in breadth-first order (a vertex's neighbours keep their order, so every sum is
  // added in the same order as without it: the same bits, ~30 % faster on a scan's vertex order).
  const Adjacency orig(n, ea, eb);
  const std::vector<int> order = bfs_order(orig, n);  // new index -> vertex
  std::vector<int> rank(static_cast<size_t>(n));
  for (int r = 0; r < n; ++r) rank[order[r]] = r;
  Adjacency adj;
  adj.start.assign(static_cast<size_t>(n) + 1, 0);
  adj.nbr.resize(orig.nbr.size());
  for (int r = 0; r < n; ++r) {
    const int i = order[r];
    adj.start[r + 1] = adj.start[r] + orig.degree(i);
    for (int k = orig.start[i], q = adj.start[r]; k < orig.start[i + 1]; ++k, ++q) adj.nbr[q] = rank[orig.nbr[k]];
  }
  std::vector<float> inv(static_cast<size_t>(n));
  for (int r = 0; r < n; ++r) inv[r] = 0.5f / std::max(static_cast<float>(adj.degree(r)), 1.0f);
  const int nt = threads > 0 ? threads : omp_get_max_threads();
  const int G = (B + 3) / 4;
  std::vector<v4> w(static_cast<size_t>(n) * G, v4{0.0f, 0.0f, 0.0f, 0.0f});
  for (int r = 0; r < n; ++r) {
    const int l = labels[order[r]];
    w[static_cast<size_t>(r) * G + l / 4][l % 4] = 1.0f;
  }
  if (G <= 16) diffuse_groups<std::uint16_t>(adj, inv, w, G, iterations, nt);
  else if (G <= 64) diffuse_groups<std::uint64_t>(adj, inv, w, G, iterations, nt);
  else throw InvalidInput("diffuse_labels takes at most 256 labels.");
  WeightsF W(n, B);
  for (int r = 0; r < n; ++r)
    for (int b = 0; b < B; ++b) W(order[r], b) = w[static_cast<size_t>(r) * G + b / 4][b % 4];
  return W;
}

}  // namespace bodymodel
