// Errors that cross the native boundary.
//   InvalidInput   : the caller's data is wrong (shape, non-finite, degenerate)  -> Python ValueError
//   NumericalError : the data was fine but a solve or a library failed           -> bodymodel.NativeError
// Native code never aborts: every failure is one of these two.
#pragma once
#include <stdexcept>
#include <string>

namespace bodymodel {

struct InvalidInput : std::invalid_argument {
  using std::invalid_argument::invalid_argument;
};

struct NumericalError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

}  // namespace bodymodel
