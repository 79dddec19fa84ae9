// Shared by the fused sparse convolution's kernels (fused_conv.cpp, fused_grad.cpp): plain C++
// with OpenMP and a C ABI, loaded through ctypes by fused_conv.py (which says why).
//
// Every array is row-major and contiguous; a table is (n_rows, K) int32 whose value n_src
// (or anything >= n_src) means "no source row at this offset".

#pragma once

#include <omp.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <vector>

namespace mos4d {

constexpr int64_t BLOCK = 128;        // output rows per task of gather_mm
constexpr int64_t WBLOCK = 256;       // output rows per panel of weight_grad
constexpr int64_t CHUNK_ROWS = 2048;  // output rows per partial dw (at most MAX_CHUNKS)
constexpr int64_t MAX_CHUNKS = 16;
constexpr int DENSE_LIMIT = 8;        // input channels x output vectors up to which gather_mm goes dense
constexpr int KGROUP = 16;            // offsets whose pairs are listed in one pass over a block's table
constexpr int VBYTES = 32;            // one AVX register; two SSE ones where there is no AVX

template <typename T>
struct Vec {
  typedef T type __attribute__((vector_size(VBYTES)));
  static constexpr int lanes = VBYTES / int(sizeof(T));
};

template <typename T>
inline typename Vec<T>::type load(const T* p) {
  typename Vec<T>::type v;
  std::memcpy(&v, p, sizeof(v));
  return v;
}

template <typename T>
inline void store(T* p, typename Vec<T>::type v) { std::memcpy(p, &v, sizeof(v)); }

// a when yes, else b, without a branch (whether a slot is present is not predictable).
template <typename T>
inline const T* pick(bool yes, const T* a, const T* b) {
  const uintptr_t mask = uintptr_t(0) - uintptr_t(yes);
  return reinterpret_cast<const T*>((reinterpret_cast<uintptr_t>(a) & mask) | (reinterpret_cast<uintptr_t>(b) & ~mask));
}

// Rows (of the output) or channels (of dw) accumulated at once: R * NV accumulators plus
// NV for a row of W within the 16 vector registers.
constexpr int at_once(int nv) { return nv <= 1 ? 8 : nv == 2 ? 4 : nv == 3 ? 3 : nv <= 5 ? 2 : 1; }

// Widths compiled as whole vectors (8-96 float channels); any other goes the generic way.
#define MOS4D_WIDTHS(F, ...)                                   \
  switch (co % Vec<T>::lanes ? 0 : co / Vec<T>::lanes) {       \
    case 1: F<T, 1>(__VA_ARGS__); break;                       \
    case 2: F<T, 2>(__VA_ARGS__); break;                       \
    case 3: F<T, 3>(__VA_ARGS__); break;                       \
    case 4: F<T, 4>(__VA_ARGS__); break;                       \
    case 6: F<T, 6>(__VA_ARGS__); break;                       \
    case 8: F<T, 8>(__VA_ARGS__); break;                       \
    case 12: F<T, 12>(__VA_ARGS__); break;                     \
    default: F<T, 0>(__VA_ARGS__); break;                      \
  }

}  // namespace mos4d
