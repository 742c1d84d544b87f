// libFuzzer target: the thin-plate spline (fit, then apply) on arbitrary control points, targets,
// kernel and smoothing. Input format: fuzz_arrays.hpp.
#include <cstddef>
#include <cstdint>

#include "bodymodel/errors.hpp"
#include "bodymodel/tps.hpp"
#include "fuzz_arrays.hpp"

using namespace bodymodel;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  fuzz::FuzzArrays in(data, size);
  TpsOptions options;
  options.kernel = in.flag() ? TpsKernel::R : TpsKernel::R2LogR2;
  options.smoothing = in.value();
  const Points src = in.points(16);
  const Points dst = in.flag() ? in.points(16) : in.points_exactly(static_cast<int>(src.rows()));
  const Points query = in.points(8);
  try {
    const ThinPlateSpline tps = ThinPlateSpline::fit(src, dst, options);
    tps.apply(query);
    tps.apply(src);
  } catch (const InvalidInput&) {
  } catch (const NumericalError&) {
  }
  return 0;
}
