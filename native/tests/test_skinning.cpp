// Skin-weight graph steps: components, label fill, diffusion on small graphs with known answers.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "bodymodel/errors.hpp"
#include "bodymodel/skinning.hpp"

using namespace bodymodel;

namespace {

Eigen::VectorXi vec(std::vector<int> v) { return Eigen::Map<Eigen::VectorXi>(v.data(), static_cast<Eigen::Index>(v.size())); }

// A path 0-1-2-...-(n-1).
void path(int n, Eigen::VectorXi& ea, Eigen::VectorXi& eb) {
  ea.resize(n - 1);
  eb.resize(n - 1);
  for (int i = 0; i + 1 < n; ++i) {
    ea[i] = i;
    eb[i] = i + 1;
  }
}

// The dense reference of diffuse_labels (every row every step, float32, edge order).
WeightsF dense_diffusion(const Eigen::VectorXi& labels, int B, const Eigen::VectorXi& ea, const Eigen::VectorXi& eb,
                         int iterations) {
  const int n = static_cast<int>(labels.size());
  std::vector<std::vector<int>> nbr(n);
  for (int e = 0; e < ea.size(); ++e) nbr[ea[e]].push_back(eb[e]);
  for (int e = 0; e < ea.size(); ++e) nbr[eb[e]].push_back(ea[e]);
  WeightsF W = WeightsF::Zero(n, B);
  for (int i = 0; i < n; ++i) W(i, labels[i]) = 1.0f;
  for (int it = 0; it < iterations; ++it) {
    WeightsF next = W;
    for (int i = 0; i < n; ++i) {
      if (nbr[i].empty()) continue;
      const float s = 0.5f / static_cast<float>(nbr[i].size());
      for (int b = 0; b < B; ++b) {
        float acc = 0.0f;
        for (const int j : nbr[i]) acc += W(j, b);
        const float prod = acc * s;
        float v = 0.5f * W(i, b) + prod;
        if (std::fabs(v) < 1.17549435e-38f) v = 0.0f;
        next(i, b) = v;
      }
    }
    W = next;
  }
  return W;
}

}  // namespace

TEST(GraphComponents, NamedByTheirSmallestVertex) {
  // {0,3,5} {1,4} {2} {6,7}
  const Eigen::VectorXi ea = vec({5, 4, 3, 7}), eb = vec({3, 1, 0, 6});
  const Eigen::VectorXi c = graph_components(8, ea, eb);
  EXPECT_EQ(c, vec({0, 1, 2, 0, 1, 0, 6, 6}));
  EXPECT_EQ(graph_components(3, Eigen::VectorXi(), Eigen::VectorXi()), vec({0, 1, 2}));
  EXPECT_THROW(graph_components(3, vec({0}), vec({3})), InvalidInput);
  EXPECT_THROW(graph_components(3, vec({0, 1}), vec({1})), InvalidInput);
}

TEST(PropagateLabels, OneLayerPerSweepSmallestLabelWins) {
  Eigen::VectorXi ea, eb;
  path(7, ea, eb);
  // 4 - - - - - 2: the middle vertex is reached by both in the same sweep and takes the smaller
  const Eigen::VectorXi l = propagate_labels(vec({4, -1, -1, -1, -1, -1, 2}), ea, eb);
  EXPECT_EQ(l, vec({4, 4, 4, 2, 2, 2, 2}));
  // at most one sweep: only the neighbours of the labelled ends
  EXPECT_EQ(propagate_labels(vec({4, -1, -1, -1, -1, -1, 2}), ea, eb, 1), vec({4, 4, -1, -1, -1, 2, 2}));
  // an island without labels stays unknown
  EXPECT_EQ(propagate_labels(vec({1, -1, -1}), vec({0}), vec({1})), vec({1, 1, -1}));
}

TEST(DiffuseLabels, TwoStepsOnAPathByHand) {
  Eigen::VectorXi ea, eb;
  path(4, ea, eb);
  const WeightsF W1 = diffuse_labels(vec({0, 0, 1, 1}), 2, ea, eb, 1);
  // vertex 1: 1/2 (1, 0) + 1/4 ((1, 0) + (0, 1)) = (3/4, 1/4); vertex 0: 1/2 + 1/2 (1, 0) = (1, 0)
  EXPECT_FLOAT_EQ(W1(0, 0), 1.0f);
  EXPECT_FLOAT_EQ(W1(1, 0), 0.75f);
  EXPECT_FLOAT_EQ(W1(1, 1), 0.25f);
  EXPECT_FLOAT_EQ(W1(2, 1), 0.75f);
  const WeightsF W2 = diffuse_labels(vec({0, 0, 1, 1}), 2, ea, eb, 2);
  EXPECT_FLOAT_EQ(W2(0, 0), 0.875f);    // 1/2 + 1/2 * 3/4
  EXPECT_FLOAT_EQ(W2(1, 0), 0.6875f);   // 3/8 + 1/4 (1 + 1/4)
}

TEST(DiffuseLabels, SkippingSettledRowsIsBitIdenticalToTheDenseSteps) {
  // a 40 x 40 grid graph with four label quadrants, an isolated vertex and 60 steps
  const int m = 40, n = m * m + 1;
  std::vector<int> a, b;
  for (int y = 0; y < m; ++y)
    for (int x = 0; x < m; ++x) {
      const int i = y * m + x;
      if (x + 1 < m) a.push_back(i), b.push_back(i + 1);
      if (y + 1 < m) a.push_back(i), b.push_back(i + m);
      if (x + 1 < m && y + 1 < m) a.push_back(i), b.push_back(i + m + 1);
    }
  Eigen::VectorXi labels(n);
  for (int y = 0; y < m; ++y)
    for (int x = 0; x < m; ++x) labels[y * m + x] = (x < m / 3 ? 0 : 1) + (y < m / 2 ? 0 : 2);
  labels[n - 1] = 3;
  const Eigen::VectorXi ea = vec(a), eb = vec(b);
  for (const int steps : {1, 5, 60}) {
    const WeightsF ref = dense_diffusion(labels, 4, ea, eb, steps);
    for (const int threads : {1, 2, 3}) {
      const WeightsF W = diffuse_labels(labels, 4, ea, eb, steps, threads);
      ASSERT_EQ(W.rows(), n);
      EXPECT_TRUE((W.array() == ref.array()).all()) << "steps " << steps << ", threads " << threads;
    }
  }
  const WeightsF W = diffuse_labels(labels, 4, ea, eb, 60);
  EXPECT_FLOAT_EQ(W(n - 1, 3), 1.0f);  // no edge: kept
  EXPECT_GT(W(0, 0), 0.9f);            // a corner far from the boundaries keeps most of its own
  EXPECT_NEAR(W.row(m * m / 2 + m / 3).sum(), 1.0f, 1e-6f);
}

TEST(DiffuseLabels, RejectsLabelsOutOfRange) {
  EXPECT_THROW(diffuse_labels(vec({0, 2}), 2, vec({0}), vec({1}), 3), InvalidInput);
  EXPECT_THROW(diffuse_labels(vec({0, -1}), 2, vec({0}), vec({1}), 3), InvalidInput);
  EXPECT_THROW(diffuse_labels(vec({0, 1}), 0, vec({0}), vec({1}), 3), InvalidInput);
  const WeightsF W = diffuse_labels(vec({0, 1}), 2, vec({0}), vec({1}), 0);  // no step: one-hot
  EXPECT_EQ(W(0, 0), 1.0f);
  EXPECT_EQ(W(1, 1), 1.0f);
}
