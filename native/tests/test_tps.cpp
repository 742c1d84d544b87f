// Thin-plate spline: closed-form cases (affine reproduction, interpolation, smoothing, bad input).
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <limits>
#include <random>
#include <string>

#include "bodymodel/errors.hpp"
#include "bodymodel/tps.hpp"

using namespace bodymodel;

namespace {

Points random_points(int n, std::mt19937& rng, double scale = 1.0, double offset = 0.0) {
  std::normal_distribution<double> g(0.0, 1.0);
  Points P(n, 3);
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) P(i, c) = offset + scale * g(rng);
  return P;
}

struct Affine {
  Eigen::Matrix3d L;
  Eigen::RowVector3d t;
  Points operator()(const Points& P) const {
    Points Q = P * L.transpose();
    Q.rowwise() += t;
    return Q;
  }
};

Affine random_affine(std::mt19937& rng, double tscale) {
  std::normal_distribution<double> g(0.0, 1.0);
  Affine a;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) a.L(i, j) = (i == j ? 1.0 : 0.0) + 0.5 * g(rng);
  for (int c = 0; c < 3; ++c) a.t(c) = tscale * g(rng);
  return a;
}

double rel_err(const Points& a, const Points& b) { return (a - b).cwiseAbs().maxCoeff() / std::max(1e-300, b.cwiseAbs().maxCoeff()); }

template <class F>
std::string message_of(F f) {
  try {
    f();
  } catch (const InvalidInput& e) {
    return e.what();
  }
  return "<no InvalidInput>";
}

const TpsKernel kKernels[] = {TpsKernel::R2LogR2, TpsKernel::R};

}  // namespace

TEST(Tps, ReproducesAffineMapsExactlyAtAllScales) {
  std::mt19937 rng(7);
  for (TpsKernel k : kKernels) {
    for (double scale : {1.0, 1e-3, 1e4}) {
      // Offsets far from the origin make the unnormalised system badly conditioned.
      const Points src = random_points(25, rng, scale, 3.0 * scale);
      const Affine a = random_affine(rng, scale);
      TpsOptions opt;
      opt.kernel = k;
      const ThinPlateSpline tps = ThinPlateSpline::fit(src, a(src), opt);
      const Points P = random_points(500, rng, 2.0 * scale, 3.0 * scale);
      EXPECT_LT(rel_err(tps.apply(P), a(P)), 1e-10) << "scale " << scale;
      // Non-affine weights vanish; the affine part in data units is the map itself.
      EXPECT_LT(tps.weights().cwiseAbs().maxCoeff() * std::pow(scale, k == TpsKernel::R ? 1.0 : 2.0) * 100.0,
                1e-9 * scale);
      EXPECT_LT((tps.affine().bottomRows(3) - a.L.transpose()).cwiseAbs().maxCoeff(), 1e-9);
      EXPECT_LT((tps.affine().row(0) - a.t).cwiseAbs().maxCoeff(), 1e-9 * scale * 10);
    }
  }
}

TEST(Tps, InterpolatesControlPointsWithoutSmoothing) {
  std::mt19937 rng(11);
  for (TpsKernel k : kKernels) {
    for (double scale : {1.0, 1e-3, 1e4}) {
      const Points src = random_points(25, rng, scale, 5.0 * scale);
      const Points dst = src + random_points(25, rng, 0.1 * scale);
      TpsOptions opt;
      opt.kernel = k;
      const ThinPlateSpline tps = ThinPlateSpline::fit(src, dst, opt);
      EXPECT_LE(rel_err(tps.apply(src), dst), 1e-9) << "scale " << scale;
      EXPECT_EQ(tps.size(), 25);
      EXPECT_EQ(tps.control_points(), src);
    }
  }
}

TEST(Tps, DataUnitCoefficientsMatchTheWarp) {
  std::mt19937 rng(5);
  for (TpsKernel k : kKernels) {
    const Points src = random_points(20, rng, 300.0, 1000.0);
    const Points dst = src + random_points(20, rng, 20.0);
    TpsOptions opt;
    opt.kernel = k;
    const ThinPlateSpline tps = ThinPlateSpline::fit(src, dst, opt);
    const Points P = random_points(50, rng, 300.0, 1000.0);
    Points f(P.rows(), 3);
    for (int i = 0; i < P.rows(); ++i) {
      Eigen::RowVector3d acc = tps.affine().row(0) + P.row(i) * tps.affine().bottomRows(3);
      for (int j = 0; j < src.rows(); ++j) {
        const double r = (P.row(i) - src.row(j)).norm();
        const double u = k == TpsKernel::R ? r : (r > 0 ? r * r * std::log(r * r) : 0.0);
        acc += tps.weights().row(j) * u;
      }
      f.row(i) = acc;
    }
    EXPECT_LT(rel_err(f, tps.apply(P)), 1e-9);
    // Side conditions P^T W = 0 hold in data units too.
    EXPECT_LT(std::abs(tps.weights().col(0).sum()), 1e-9 * tps.weights().cwiseAbs().maxCoeff() * 20);
  }
}

TEST(Tps, SmoothingReducesBendingAndStaysClose) {
  std::mt19937 rng(3);
  const Points src = random_points(30, rng, 100.0);
  const Points dst = src + random_points(30, rng, 5.0);
  for (TpsKernel k : kKernels) {
    TpsOptions exact;
    exact.kernel = k;
    const ThinPlateSpline t0 = ThinPlateSpline::fit(src, dst, exact);
    const double e0 = (t0.apply(src) - dst).norm();
    double prev_res = e0, prev_w = t0.weights().norm();
    // lambda in data units: K entries are ~1e5 (r2logr2) or ~1e2 (r) here.
    const double base = k == TpsKernel::R ? 10.0 : 1e4;
    for (double f : {1.0, 10.0, 100.0}) {
      TpsOptions opt;
      opt.kernel = k;
      opt.smoothing = base * f;
      const ThinPlateSpline t = ThinPlateSpline::fit(src, dst, opt);
      const double res = (t.apply(src) - dst).norm();
      const double w = t.weights().norm();
      EXPECT_GT(res, prev_res) << "no longer interpolates";
      EXPECT_LT(w, prev_w) << "bending weights shrink";
      prev_res = res;
      prev_w = w;
    }
    // Stays close: no worse than the best affine fit, whose residual is the upper limit.
    TpsOptions huge;
    huge.kernel = k;
    huge.smoothing = 1e12;
    const ThinPlateSpline ta = ThinPlateSpline::fit(src, dst, huge);
    const double affine_res = (ta.apply(src) - dst).norm();
    EXPECT_LE(prev_res, affine_res * (1 + 1e-6));
    EXPECT_LT(ta.weights().norm(), 1e-6 * t0.weights().norm());
    // A moderate lambda is strictly between interpolation and the affine fit.
    TpsOptions mid;
    mid.kernel = k;
    mid.smoothing = base;
    const double mid_res = (ThinPlateSpline::fit(src, dst, mid).apply(src) - dst).norm();
    EXPECT_GT(mid_res, 1e-6 * dst.norm());
    EXPECT_LT(mid_res, 0.9 * affine_res);
  }
}

TEST(Tps, SmoothingIsInDataUnits) {
  // The same configuration in mm and in m, lambda scaled by the kernel's units, gives the same warp.
  std::mt19937 rng(9);
  const Points src = random_points(15, rng, 100.0);
  const Points dst = src + random_points(15, rng, 5.0);
  TpsOptions mm;
  mm.kernel = TpsKernel::R;
  mm.smoothing = 50.0;
  TpsOptions m = mm;
  m.smoothing = 50.0 * 1e-3;
  const Points a = ThinPlateSpline::fit(src, dst, mm).apply(src);
  const Points b = ThinPlateSpline::fit(src * 1e-3, dst * 1e-3, m).apply(src * 1e-3) * 1e3;
  EXPECT_LT(rel_err(a, b), 1e-9);
}

TEST(Tps, RejectsBadInput) {
  std::mt19937 rng(1);
  const Points src = random_points(8, rng);
  const Points dst = random_points(8, rng);
  const Points four = src.topRows(4);
  EXPECT_NE(message_of([&] { ThinPlateSpline::fit(four, four); }).find("at least 5"), std::string::npos);
  EXPECT_NE(message_of([&] { ThinPlateSpline::fit(src, dst.topRows(7)); }).find("8 control points and 7"),
            std::string::npos);
  Points nan = src;
  nan(3, 1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_NE(message_of([&] { ThinPlateSpline::fit(nan, dst); }).find("control point 3"), std::string::npos);
  Points inf = dst;
  inf(6, 0) = std::numeric_limits<double>::infinity();
  EXPECT_NE(message_of([&] { ThinPlateSpline::fit(src, inf); }).find("target point 6"), std::string::npos);
  Points dup = src;
  dup.row(5) = dup.row(2);
  EXPECT_NE(message_of([&] { ThinPlateSpline::fit(dup, dst); }).find("control points 2 and 5 are identical"),
            std::string::npos);
  Points planar = src;
  planar.col(2).setConstant(4.0);
  EXPECT_NE(message_of([&] { ThinPlateSpline::fit(planar, dst); }).find("coplanar"), std::string::npos);
  Points line(8, 3);
  for (int i = 0; i < 8; ++i) line.row(i) = Eigen::RowVector3d(1, 2, 3) * i + Eigen::RowVector3d(5, 0, 1);
  EXPECT_NE(message_of([&] { ThinPlateSpline::fit(line, dst); }).find("collinear"), std::string::npos);
  for (double bad : {-1.0, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
    TpsOptions opt;
    opt.smoothing = bad;
    EXPECT_NE(message_of([&] { ThinPlateSpline::fit(src, dst, opt); }).find("smoothing"), std::string::npos);
  }
  const ThinPlateSpline tps = ThinPlateSpline::fit(src, dst);
  Points q = random_points(4, rng);
  q(2, 2) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_NE(message_of([&] { tps.apply(q); }).find("point 2"), std::string::npos);
}

TEST(Tps, FiveControlPointsAndEmptyApply) {
  Points src(5, 3);
  src << 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 1, 1;
  Points dst = src;
  dst(4, 0) += 0.3;
  for (TpsKernel k : kKernels) {
    TpsOptions opt;
    opt.kernel = k;
    const ThinPlateSpline tps = ThinPlateSpline::fit(src, dst, opt);
    EXPECT_LE(rel_err(tps.apply(src), dst), 1e-12);
    EXPECT_EQ(tps.apply(Points(0, 3)).rows(), 0);
  }
}
