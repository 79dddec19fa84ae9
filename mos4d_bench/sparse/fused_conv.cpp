// gather_mm: out[o] = sum_k src[table[o, k']] @ w[k], k ascending, k' = reverse ? K-1-k : k
// (the forward, and the input gradient over the transposed table with W^T). Each output row is
// accumulated in registers or a private buffer and written once: no atomics, and the result
// does not depend on the thread count. Thin layers compute every slot (gather_mm_dense); the
// others list a block's present pairs per offset first, so that W[k] stays in cache for the
// block (gather_mm).

#include "fused_conv.h"

namespace mos4d {

// acc[rows[r]] += src[r] @ wk for r < n, R rows at a time (the lists are padded to a multiple
// of R); wk is ci x co with co = NV vectors.
template <typename T, int NV>
void rows_times_w(const T* const* src, const int32_t* rows, int n, const T* wk, int ci, T* acc) {
  using V = typename Vec<T>::type;
  constexpr int L = Vec<T>::lanes, CO = NV * L, R = at_once(NV);
  for (int p = 0; p < n; p += R) {
    V a[R][NV];
    for (int r = 0; r < R; ++r)
      for (int v = 0; v < NV; ++v) a[r][v] = load(acc + int64_t(rows[p + r]) * CO + v * L);
    for (int c = 0; c < ci; ++c) {
      V w[NV];
      for (int v = 0; v < NV; ++v) w[v] = load(wk + int64_t(c) * CO + v * L);
      for (int r = 0; r < R; ++r) {
        const T xv = src[p + r][c];
        for (int v = 0; v < NV; ++v) a[r][v] += xv * w[v];
      }
    }
    for (int r = 0; r < R; ++r)
      for (int v = 0; v < NV; ++v) store(acc + int64_t(rows[p + r]) * CO + v * L, a[r][v]);
  }
}

// Any other width: plain loops the compiler vectorises as it can.
template <typename T>
void rows_times_w_any(const T* const* src, const int32_t* rows, int n, const T* wk, int ci, int co, T* acc) {
  for (int p = 0; p < n; ++p) {
    T* a = acc + int64_t(rows[p]) * co;
    for (int c = 0; c < ci; ++c) {
      const T xv = src[p][c];
      const T* wr = wk + int64_t(c) * co;
#pragma omp simd
      for (int j = 0; j < co; ++j) a[j] += xv * wr[j];
    }
  }
}

// Thin layers (few channels): R rows at a time straight into registers, every slot of the
// table computed, an absent input read as a row of zeros. Wasted multiply-adds on the absent
// slots cost less here than listing the present ones; the sums are the same, in the same order.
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
      const T* wk = w + int64_t(k) * ci * CO;
      for (int c = 0; c < ci; ++c) {
        V wv[NV];
        for (int v = 0; v < NV; ++v) wv[v] = load(wk + int64_t(c) * CO + v * L);
        for (int r = 0; r < R; ++r) {
          const T xv = p[r][c];
          for (int v = 0; v < NV; ++v) a[r][v] += xv * wv[v];
        }
      }
    }
    for (int r = 0; r < nr; ++r)
      for (int v = 0; v < NV; ++v) store(out + (o0 + r) * CO + v * L, a[r][v]);
  }
}

// NV > 0: co = NV vectors; NV == 0: any co.
template <typename T, int NV>
void gather_mm(const T* src, int64_t n_src, int ci, const T* w, int co, const int32_t* table,
               int64_t n_out, int K, bool reverse, T* out, int threads) {
  if constexpr (NV > 0) {
    if (ci * NV <= DENSE_LIMIT) return gather_mm_dense<T, NV>(src, n_src, ci, w, table, n_out, K, reverse, out, threads);
  }
  constexpr int R = NV > 0 ? at_once(NV) : 1;
  constexpr int64_t LIST = BLOCK + R;
  const int64_t blocks = (n_out + BLOCK - 1) / BLOCK;
#pragma omp parallel num_threads(threads)
  {
    std::vector<T> acc((BLOCK + 1) * co), zeros(ci, T(0));  // row BLOCK: where padding rows go
    std::vector<int32_t> rows(KGROUP * LIST);
    std::vector<const T*> from(KGROUP * LIST);
    int cnt[KGROUP];
#pragma omp for schedule(dynamic, 4)
    for (int64_t b = 0; b < blocks; ++b) {
      const int64_t o0 = b * BLOCK, nb = std::min(BLOCK, n_out - o0);
      std::fill(acc.begin(), acc.begin() + nb * co, T(0));
      for (int k0 = 0; k0 < K; k0 += KGROUP) {
        const int kn = std::min(KGROUP, K - k0);
        // the block's pairs of KGROUP offsets, listed per offset in one pass over its table rows
        // (branch-free: a third to a half of the slots are present)
        for (int kk = 0; kk < kn; ++kk) cnt[kk] = 0;
        for (int64_t r = 0; r < nb; ++r) {
          const int32_t* trow = table + (o0 + r) * K;
          for (int kk = 0; kk < kn; ++kk) {
            const uint32_t i = uint32_t(trow[reverse ? K - 1 - k0 - kk : k0 + kk]);
            const bool present = i < uint64_t(n_src);
            const int64_t at = kk * LIST + cnt[kk];
            rows[at] = int32_t(r);
            from[at] = pick(present, src + int64_t(i) * ci, src);
            cnt[kk] += present;
          }
        }
        for (int kk = 0; kk < kn; ++kk) {
          int n = cnt[kk];
          if (n == 0) continue;
          int32_t* rk = rows.data() + kk * LIST;
          const T** fk = from.data() + kk * LIST;
          const T* wk = w + int64_t(k0 + kk) * ci * co;
          if constexpr (NV > 0) {
            for (; n % R; ++n) {
              rk[n] = int32_t(BLOCK);
              fk[n] = zeros.data();
            }
            rows_times_w<T, NV>(fk, rk, n, wk, ci, acc.data());
          } else {
            rows_times_w_any<T>(fk, rk, n, wk, ci, co, acc.data());
          }
        }
      }
      std::memcpy(out + o0 * co, acc.data(), sizeof(T) * nb * co);
    }
  }
}

template <typename T>
void gather_mm_any(const T* src, int64_t n_src, int ci, const T* w, int co, const int32_t* table,
                   int64_t n_out, int K, int reverse, T* out, int threads) {
  MOS4D_WIDTHS(gather_mm, src, n_src, ci, w, co, table, n_out, K, reverse != 0, out, threads)
}

}  // namespace mos4d

using mos4d::gather_mm_any;

extern "C" {

int mos4d_fused_abi() { return 1; }

void mos4d_gather_mm_f32(const float* src, int64_t n_src, int ci, const float* w, int co, const int32_t* table,
                         int64_t n_out, int K, int reverse, float* out, int threads) {
  gather_mm_any<float>(src, n_src, ci, w, co, table, n_out, K, reverse, out, threads);
}

void mos4d_gather_mm_f64(const double* src, int64_t n_src, int ci, const double* w, int co, const int32_t* table,
                         int64_t n_out, int K, int reverse, double* out, int threads) {
  gather_mm_any<double>(src, n_src, ci, w, co, table, n_out, K, reverse, out, threads);
}

}  // extern "C"
