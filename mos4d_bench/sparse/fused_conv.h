// Shared by the fused sparse convolution's kernels (fused_conv.cpp, fused_grad.cpp): plain C++
// with OpenMP and a C ABI, loaded through ctypes by fused_conv.py (which says why).
//
// Every array is row-major and contiguous; a table is (n_rows, K) int32 whose value n_src
// (or anything >= n_src) means "no source row at this offset".
//
// Pair lists (list_count and list_fill in fused_conv.cpp build them, fused_conv.py caches them
// on the kernel map): a table's present slots per block of BLOCK rows and per column, rows
// ascending. Column c of block b is entries [start[b*K + c], start[b*K + c + 1]) of idx (the
// source row, the table's value) and row (the row within the block). Listed once per map, they
// serve its forward and backward on every layer that shares it, and are read in a third of the
// table's bytes.

#pragma once

#include <omp.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <type_traits>
#include <vector>

namespace mos4d {

constexpr int64_t BLOCK = 128;        // rows per block of a pair list (row fits a uint8_t)
constexpr int64_t WBLOCK = 256;       // output rows per panel of weight_grad
constexpr int64_t CHUNK_ROWS = 2048;  // rows per partial dw (at most MAX_CHUNKS)
constexpr int64_t MAX_CHUNKS = 16;
constexpr int KGROUP = 16;            // offsets whose pairs weight_grad lists in one pass over a panel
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

// Asks for a table row ahead of its use, where a table is read in an order the hardware
// prefetcher does not follow (a panel's column groups, or many rows' columns at once); the
// table of a full-resolution layer (~120 MB) comes from memory.
inline void prefetch_row(const int32_t* row, int K) {
  for (int j = 0; j < K; j += 16) __builtin_prefetch(row + j);
  __builtin_prefetch(row + K - 1);
}

// Rows (of the output) or channels (of dw) accumulated at once: R * NV accumulators plus
// NV for a row of W within the 16 vector registers.
constexpr int at_once(int nv) { return nv <= 1 ? 8 : nv == 2 ? 4 : nv == 3 ? 3 : nv <= 5 ? 2 : 1; }

// Row p of a list of rows: base + idx[p] * stride (a gathered row, or a row of the current
// block). Lists hold small indices, not pointers: fewer bytes to write and read.
template <typename T, typename I>
struct Rows {
  const T* base;
  const I* idx;
  int64_t stride;
  const T* operator[](int p) const { return base + int64_t(idx[p]) * stride; }
};

// a[r] += s[r] @ wk for R rows in registers (wk: ci x co, co = NV vectors): W's row c loaded
// once for the R rows. The one register kernel of the forward and the input gradient, listed
// pairs (rows_group) and every slot (gather_mm_dense) alike, so that both sum the same way.
template <typename T, int NV, int R>
__attribute__((always_inline)) inline void mul_add_rows(const T* const (&s)[R], const T* wk, int ci,
                                                        typename Vec<T>::type (&a)[R][NV]) {
  using V = typename Vec<T>::type;
  constexpr int L = Vec<T>::lanes, CO = NV * L;
  for (int c = 0; c < ci; ++c) {
    V w[NV];
    for (int v = 0; v < NV; ++v) w[v] = load(wk + int64_t(c) * CO + v * L);
    for (int r = 0; r < R; ++r) {
      const T xv = s[r][c];
      for (int v = 0; v < NV; ++v) a[r][v] += xv * w[v];
    }
  }
}

// acc[rows[p..p+R)] += src[p..p+R) @ wk in registers; wk is ci x co, co = NV vectors.
template <typename T, int NV, int R>
__attribute__((always_inline)) inline void rows_group(const Rows<T, int32_t>& src, const uint8_t* rows, int p,
                                                      const T* wk, int ci, T* acc) {
  using V = typename Vec<T>::type;
  constexpr int L = Vec<T>::lanes, CO = NV * L;
  V a[R][NV];
  const T* s[R];
  for (int r = 0; r < R; ++r) {
    s[r] = src[p + r];
    for (int v = 0; v < NV; ++v) a[r][v] = load(acc + int64_t(rows[p + r]) * CO + v * L);
  }
  mul_add_rows<T, NV, R>(s, wk, ci, a);
  for (int r = 0; r < R; ++r)
    for (int v = 0; v < NV; ++v) store(acc + int64_t(rows[p + r]) * CO + v * L, a[r][v]);
}

// acc[rows[p]] += src[p] @ wk for p < n (wk: ci x co), one offset's pairs of a block; acc has
// a spare row BLOCK. NV > 0: co = NV vectors, at_once(NV) rows at a time; the tail is padded
// to a full group with src's row 0 into the spare row, since one row alone is a chain of
// multiply-adds that GCC may split into a multiply and an add on some CPUs (avoid_fma_chains),
// and every row must be summed the same way, on any path. NV == 0: any co, plain loops the
// compiler vectorises as it can. Shared by the forward and the input gradient.
template <typename T, int NV>
void rows_times_w(const Rows<T, int32_t>& src, const uint8_t* rows, int n, const T* wk, int ci, int co, T* acc) {
  if constexpr (NV == 0) {
    for (int p = 0; p < n; ++p) {
      T* a = acc + int64_t(rows[p]) * co;
      const T* s = src[p];
      for (int c = 0; c < ci; ++c) {
        const T xv = s[c];
        const T* wr = wk + int64_t(c) * co;
#pragma omp simd
        for (int j = 0; j < co; ++j) a[j] += xv * wr[j];
      }
    }
  } else {
    constexpr int R = at_once(NV);
    int p = 0;
    for (; p + R <= n; p += R) rows_group<T, NV, R>(src, rows, p, wk, ci, acc);
    if (p < n) {
      int32_t idx[R];
      uint8_t row[R];
      for (int r = 0; r < R; ++r) {
        idx[r] = p + r < n ? src.idx[p + r] : 0;
        row[r] = p + r < n ? rows[p + r] : uint8_t(BLOCK);
      }
      rows_group<T, NV, R>(Rows<T, int32_t>{src.base, idx, src.stride}, row, 0, wk, ci, acc);
    }
  }
}

// The pairs of block b at column c of a table's pair lists.
struct Lists {
  const int64_t* start;
  const int32_t* idx;
  const uint8_t* row;
  int K;
  int64_t begin(int64_t b, int c) const { return start[b * K + c]; }
  int count(int64_t b, int c) const { return int(start[b * K + c + 1] - start[b * K + c]); }
};

// fn(k, at, n) for every offset k of block b that has pairs, k ascending: the n pairs are entries
// [at, at + n) of lists.idx and lists.row, listed at column K-1-k when reverse (a symmetric
// map read from the input side). The walk of the forward and of the backward.
template <typename F>
inline void for_each_pairs(const Lists& lists, int64_t b, bool reverse, F&& fn) {
  for (int k = 0; k < lists.K; ++k) {
    const int col = reverse ? lists.K - 1 - k : k;
    const int n = lists.count(b, col);
    if (n) fn(k, lists.begin(b, col), n);
  }
}

// fn(std::integral_constant<int, NV>) for the widths compiled as whole vectors (8-96 float
// channels), NV = 0 for any other (the generic loops): the one list of them.
template <typename F>
inline decltype(auto) with_vectors(int nv, F&& fn) {
  switch (nv) {
    case 1: return fn(std::integral_constant<int, 1>{});
    case 2: return fn(std::integral_constant<int, 2>{});
    case 3: return fn(std::integral_constant<int, 3>{});
    case 4: return fn(std::integral_constant<int, 4>{});
    case 6: return fn(std::integral_constant<int, 6>{});
    case 8: return fn(std::integral_constant<int, 8>{});
    case 12: return fn(std::integral_constant<int, 12>{});
    default: return fn(std::integral_constant<int, 0>{});
  }
}

// The compiled variant for a width of `width` channels: its whole vectors, or 0.
template <typename T>
inline int vectors(int width) {
  const int nv = width % Vec<T>::lanes ? 0 : width / Vec<T>::lanes;
  return with_vectors(nv, [](auto v) { return int(decltype(v)::value); });
}

// gather_mm may compute every slot of the table instead of listing its pairs (fused_conv.py:
// where the map has no pair lists yet): one input channel into one vector of outputs, the
// one-channel first layer, whose 125-offset map no other layer shares. Listing costs ~2 ns a
// slot, once per map; layers with 8 channels or more already gain on the one pass over the
// pairs that follows.
template <typename T>
inline bool gather_dense(int ci, int co) { return ci == 1 && vectors<T>(co) == 1; }

}  // namespace mos4d
