// gather_mm: out[o] = sum_k src[table[o, k']] @ w[k], k ascending, k' = reverse ? K-1-k : k
// (the forward, and the input gradient over the transposed table with W^T). Each output row is
// accumulated in registers or a private buffer and written once: no atomics, and the result
// does not depend on the thread count. The one-channel first layer computes every slot of its
// table (gather_mm_dense); the others go over the table's pair lists (see fused_conv.h),
// offset by offset within a block of rows, so that W[k] stays in cache for the block
// (gather_mm).
//
// list_count, list_fill: the pair lists of a table.

#include "fused_conv.h"

namespace mos4d {

// The one-channel first layer (gather_dense): R rows at a time straight into registers, every
// slot of the table computed, an absent input read as a row of zeros. Wasted multiply-adds on
// the absent slots cost less here than listing the present ones; the sums are the same, in the
// same order.
template <typename T, int NV>
void gather_mm_dense(const T* src, int64_t n_src, int ci, const T* w, const int32_t* table,
                     int64_t n_out, int K, bool reverse, T* out, int threads) {
  using V = typename Vec<T>::type;
  constexpr int L = Vec<T>::lanes, CO = NV * L, R = at_once(NV);
  const int64_t groups = (n_out + R - 1) / R;
  std::vector<T> zeros(ci, T(0));
#pragma omp parallel for num_threads(threads) schedule(dynamic, 64)
  for (int64_t gi = 0; gi < groups; ++gi) {
    const int64_t o0 = gi * R;
    const int nr = int(std::min<int64_t>(R, n_out - o0));
    V a[R][NV] = {};
    const T* p[R];
    for (int k = 0; k < K; ++k) {
      const int64_t col = reverse ? K - 1 - k : k;
      for (int r = 0; r < R; ++r) {  // a group past the end repeats its last row, absent
        const uint32_t i = uint32_t(table[std::min<int64_t>(o0 + r, n_out - 1) * K + col]);
        p[r] = pick(i < uint64_t(n_src) && r < nr, src + int64_t(i) * ci, zeros.data());
      }
      mul_add_rows<T, NV, R>(p, w + int64_t(k) * ci * CO, ci, a);
    }
    for (int r = 0; r < nr; ++r)
      for (int v = 0; v < NV; ++v) store(out + (o0 + r) * CO + v * L, a[r][v]);
  }
}

// NV > 0: co = NV vectors; NV == 0: any co.
template <typename T, int NV>
void gather_mm(const T* src, int ci, const T* w, int co, const Lists& lists, int64_t n_out, bool reverse, T* out,
               int threads) {
  const int64_t blocks = (n_out + BLOCK - 1) / BLOCK;
#pragma omp parallel num_threads(threads)
  {
    std::vector<T> acc((BLOCK + 1) * co);  // row BLOCK: where padding rows go
#pragma omp for schedule(dynamic, 4)
    for (int64_t b = 0; b < blocks; ++b) {
      const int64_t o0 = b * BLOCK, nb = std::min(BLOCK, n_out - o0);
      std::fill(acc.begin(), acc.begin() + nb * co, T(0));
      for_each_pairs(lists, b, reverse, [&](int k, int64_t at, int n) {
        rows_times_w<T, NV>(Rows<T, int32_t>{src, lists.idx + at, ci}, lists.row + at, n, w + int64_t(k) * ci * co,
                            ci, co, acc.data());
      });
      std::memcpy(out + o0 * co, acc.data(), sizeof(T) * nb * co);
    }
  }
}

// The widths gather_dense() admits: one input channel into one vector.
template <typename T>
void gather_dense_any(const T* src, int64_t n_src, int ci, const T* w, int co, const int32_t* table, int64_t n_out,
                      int K, int reverse, T* out, int threads) {
  if (gather_dense<T>(ci, co)) gather_mm_dense<T, 1>(src, n_src, ci, w, table, n_out, K, reverse != 0, out, threads);
}

template <typename T>
void gather_lists_any(const T* src, int ci, const T* w, int co, const int64_t* start, const int32_t* idx,
                      const uint8_t* row, int64_t n_out, int K, int reverse, T* out, int threads) {
  const Lists lists{start, idx, row, K};
  with_vectors(vectors<T>(co), [&](auto nv) {
    gather_mm<T, decltype(nv)::value>(src, ci, w, co, lists, n_out, reverse != 0, out, threads);
  });
}

// start[b*K + c + 1] = the present slots of column c in block b; then start = their prefix sums
// (start[0] = 0). Returns the total.
int64_t list_count(const int32_t* table, int64_t n_rows, int K, int64_t n_src, int64_t* start, int threads) {
  const int64_t blocks = (n_rows + BLOCK - 1) / BLOCK;
#pragma omp parallel for num_threads(threads) schedule(dynamic, 16)
  for (int64_t b = 0; b < blocks; ++b) {
    std::vector<int64_t> cnt(K, 0);
    const int64_t r1 = std::min(n_rows, (b + 1) * BLOCK);
    for (int64_t r = b * BLOCK; r < r1; ++r) {
      const int32_t* trow = table + r * K;
      for (int c = 0; c < K; ++c) cnt[c] += uint32_t(trow[c]) < uint64_t(n_src);
    }
    std::copy(cnt.begin(), cnt.end(), start + b * K + 1);
  }
  start[0] = 0;
  for (int64_t e = 1; e <= blocks * K; ++e) start[e] += start[e - 1];
  return start[blocks * K];
}

// The lists themselves (idx, row: start[blocks*K] entries each): a block's slots listed per
// column into a private buffer (branch-free, an absent slot overwritten by the next), then copied.
void list_fill(const int32_t* table, int64_t n_rows, int K, int64_t n_src, const int64_t* start, int32_t* idx,
               uint8_t* row, int threads) {
  const int64_t blocks = (n_rows + BLOCK - 1) / BLOCK;
#pragma omp parallel num_threads(threads)
  {
    std::vector<int32_t> bidx(int64_t(K) * BLOCK);
    std::vector<uint8_t> brow(int64_t(K) * BLOCK);
    std::vector<int> cnt(K);
#pragma omp for schedule(dynamic, 16)
    for (int64_t b = 0; b < blocks; ++b) {
      const int64_t r0 = b * BLOCK, nb = std::min(BLOCK, n_rows - r0);
      std::fill(cnt.begin(), cnt.end(), 0);
      for (int64_t r = 0; r < nb; ++r) {
        const int32_t* trow = table + (r0 + r) * K;
        for (int c = 0; c < K; ++c) {
          const int32_t i = trow[c];
          const int64_t at = int64_t(c) * BLOCK + cnt[c];
          bidx[at] = i;
          brow[at] = uint8_t(r);
          cnt[c] += uint32_t(i) < uint64_t(n_src);
        }
      }
      for (int c = 0; c < K; ++c) {
        const int64_t at = start[b * K + c];
        std::memcpy(idx + at, bidx.data() + int64_t(c) * BLOCK, sizeof(int32_t) * cnt[c]);
        std::memcpy(row + at, brow.data() + int64_t(c) * BLOCK, cnt[c]);
      }
    }
  }
}

}  // namespace mos4d

using mos4d::gather_dense_any;
using mos4d::gather_lists_any;

extern "C" {

int mos4d_fused_abi() { return 2; }

int64_t mos4d_list_block() { return mos4d::BLOCK; }

int mos4d_gather_is_dense_f32(int ci, int co) { return mos4d::gather_dense<float>(ci, co); }
int mos4d_gather_is_dense_f64(int ci, int co) { return mos4d::gather_dense<double>(ci, co); }

void mos4d_gather_dense_f32(const float* src, int64_t n_src, int ci, const float* w, int co, const int32_t* table,
                            int64_t n_out, int K, int reverse, float* out, int threads) {
  gather_dense_any<float>(src, n_src, ci, w, co, table, n_out, K, reverse, out, threads);
}

void mos4d_gather_dense_f64(const double* src, int64_t n_src, int ci, const double* w, int co, const int32_t* table,
                            int64_t n_out, int K, int reverse, double* out, int threads) {
  gather_dense_any<double>(src, n_src, ci, w, co, table, n_out, K, reverse, out, threads);
}

void mos4d_gather_lists_f32(const float* src, int ci, const float* w, int co, const int64_t* start, const int32_t* idx,
                            const uint8_t* row, int64_t n_out, int K, int reverse, float* out, int threads) {
  gather_lists_any<float>(src, ci, w, co, start, idx, row, n_out, K, reverse, out, threads);
}

void mos4d_gather_lists_f64(const double* src, int ci, const double* w, int co, const int64_t* start,
                            const int32_t* idx, const uint8_t* row, int64_t n_out, int K, int reverse, double* out,
                            int threads) {
  gather_lists_any<double>(src, ci, w, co, start, idx, row, n_out, K, reverse, out, threads);
}

int64_t mos4d_list_count(const int32_t* table, int64_t n_rows, int K, int64_t n_src, int64_t* start, int threads) {
  return mos4d::list_count(table, n_rows, K, n_src, start, threads);
}

void mos4d_list_fill(const int32_t* table, int64_t n_rows, int K, int64_t n_src, const int64_t* start, int32_t* idx,
                     uint8_t* row, int threads) {
  mos4d::list_fill(table, n_rows, K, n_src, start, idx, row, threads);
}

}  // extern "C"
