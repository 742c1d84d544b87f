// Arrays decoded from a libFuzzer input, read front to back (native/fuzz/make_seeds.py writes
// seeds in the same format, so the seed corpus holds real meshes the fuzzer mutates from).
//
//   count(max)          1 byte  -> 0..max
//   value()             1 tag byte, then
//                         tag < 0xF0: 2 bytes, int16 little-endian / 64   (a coordinate, +-512)
//                         0xF0..0xF7: no bytes, a special: 0, NaN, +inf, -inf, 1e300, -1e300,
//                                     1e-300, the smallest denormal
//                         0xF8..0xFF: 8 bytes, raw IEEE double (anything at all)
//   index(n)            1 tag byte, then
//                         tag < 0xF0: 2 bytes, uint16 little-endian mod n  (in range; 0 if n = 0)
//                         else:       4 bytes, raw int32                   (out of range, negative)
//   points(max_rows)    count(max_rows) rows of 3 value()s          -> #n by 3
//   faces(n, max_rows)  count(max_rows) rows of 3 index(n)s         -> #k by 3
// An exhausted input reads as zero bytes, so every input decodes to something.
//
// Each target catches exactly the two exceptions the core's contract allows (InvalidInput,
// NumericalError: bodymodel/errors.hpp); anything else escaping is a finding, like a crash.
#pragma once
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>

#include "bodymodel/types.hpp"

namespace bodymodel::fuzz {

class FuzzArrays {
 public:
  FuzzArrays(const std::uint8_t* data, std::size_t size) : data_(data), size_(size) {}

  std::uint8_t byte() { return pos_ < size_ ? data_[pos_++] : 0; }

  int count(int max) { return static_cast<int>(byte()) % (max + 1); }

  bool flag() { return byte() & 1; }

  double value() {
    const std::uint8_t tag = byte();
    if (tag < 0xF0) {
      const std::uint16_t raw = static_cast<std::uint16_t>(byte() | (byte() << 8));
      std::int16_t v;
      std::memcpy(&v, &raw, sizeof v);
      return v / 64.0;
    }
    if (tag < 0xF8) {
      static const double special[8] = {0.0,     std::numeric_limits<double>::quiet_NaN(),
                                        std::numeric_limits<double>::infinity(),
                                        -std::numeric_limits<double>::infinity(),
                                        1e300,   -1e300, 1e-300, std::numeric_limits<double>::denorm_min()};
      return special[tag - 0xF0];
    }
    std::uint64_t bits = 0;
    for (int i = 0; i < 8; ++i) bits |= static_cast<std::uint64_t>(byte()) << (8 * i);
    double v;
    std::memcpy(&v, &bits, sizeof v);
    return v;
  }

  int index(int n) {
    const std::uint8_t tag = byte();
    if (tag < 0xF0) {
      const int raw = byte() | (byte() << 8);
      return n > 0 ? raw % n : 0;
    }
    std::uint32_t bits = 0;
    for (int i = 0; i < 4; ++i) bits |= static_cast<std::uint32_t>(byte()) << (8 * i);
    std::int32_t v;
    std::memcpy(&v, &bits, sizeof v);
    return v;
  }

  Points points(int max_rows) { return points_exactly(count(max_rows)); }

  Points points_exactly(int rows) {
    Points P(rows, 3);
    for (int i = 0; i < rows; ++i)
      for (int j = 0; j < 3; ++j) P(i, j) = value();
    return P;
  }

  Faces faces(int n_vertices, int max_rows) {
    const int rows = count(max_rows);
    Faces F(rows, 3);
    for (int i = 0; i < rows; ++i)
      for (int j = 0; j < 3; ++j) F(i, j) = index(n_vertices);
    return F;
  }

 private:
  const std::uint8_t* data_;
  std::size_t size_;
  std::size_t pos_ = 0;
};

}  // namespace bodymodel::fuzz
