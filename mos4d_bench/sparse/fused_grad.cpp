// weight_grad: dw[k] = sum_o x[table[o, k]]^T g[o]. A partial dw per chunk of output rows,
// the chunks summed in a fixed order; the count of chunks does not depend on the thread count,
// so neither does the result.

#include "fused_conv.h"

namespace mos4d {

// part[c, :] += sum_p xs[p][c] * gs[p][:] over n pairs (part: ci x co).
template <typename T, int NV>
void outer_sum(const T* const* xs, const T* const* gs, int n, int ci, int co, T* part) {
  if constexpr (NV == 0) {
    for (int p = 0; p < n; ++p)
      for (int c = 0; c < ci; ++c) {
        const T xv = xs[p][c];
        T* d = part + int64_t(c) * co;
#pragma omp simd
        for (int j = 0; j < co; ++j) d[j] += xv * gs[p][j];
      }
  } else {
    using V = typename Vec<T>::type;
    constexpr int L = Vec<T>::lanes, CO = NV * L, CR = at_once(NV);
    int c = 0;
    for (; c + CR <= ci; c += CR) {
      V a[CR][NV];
      for (int r = 0; r < CR; ++r)
        for (int v = 0; v < NV; ++v) a[r][v] = load(part + int64_t(c + r) * CO + v * L);
      for (int p = 0; p < n; ++p) {
        V g[NV];
        for (int v = 0; v < NV; ++v) g[v] = load(gs[p] + v * L);
        for (int r = 0; r < CR; ++r) {
          const T xv = xs[p][c + r];
          for (int v = 0; v < NV; ++v) a[r][v] += xv * g[v];
        }
      }
      for (int r = 0; r < CR; ++r)
        for (int v = 0; v < NV; ++v) store(part + int64_t(c + r) * CO + v * L, a[r][v]);
    }
    for (; c < ci; ++c) {  // two chains over the pairs, summed at the end
      V a[2][NV] = {};
      int p = 0;
      for (; p + 2 <= n; p += 2)
        for (int h = 0; h < 2; ++h)
          for (int v = 0; v < NV; ++v) a[h][v] += xs[p + h][c] * load(gs[p + h] + v * L);
      for (; p < n; ++p)
        for (int v = 0; v < NV; ++v) a[0][v] += xs[p][c] * load(gs[p] + v * L);
      for (int v = 0; v < NV; ++v)
        store(part + int64_t(c) * CO + v * L, load(part + int64_t(c) * CO + v * L) + (a[0][v] + a[1][v]));
    }
  }
}

// Thin layers: dw[k] of CI x NV vectors in registers over a panel of rows, every slot of the
// table visited (an absent input is a row of zeros), U partial sums over alternate rows
// (added at the end of the panel) so that a one-channel layer is not one dependent chain.
template <typename T, int CI, int NV>
void weight_grad_dense(const T* x, int64_t n_in, const T* g, const int32_t* table, int64_t n_out, int K,
                       T* parts, int64_t chunks, int threads) {
  using V = typename Vec<T>::type;
  constexpr int L = Vec<T>::lanes, CO = NV * L, U = CI * NV >= 4 ? 1 : 4 / (CI * NV);
  constexpr int64_t PANEL = 64;  // rows: the panel's table stays in L1 across its offsets
  const int64_t size = int64_t(K) * CI * CO;
  const T zeros[CI] = {};
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1)
  for (int64_t ch = 0; ch < chunks; ++ch) {
    T* part = parts + ch * size;
    const int64_t lo = n_out * ch / chunks, hi = n_out * (ch + 1) / chunks;
    for (int64_t o0 = lo; o0 < hi; o0 += PANEL) {
      const int64_t nb = std::min(PANEL, hi - o0);
      for (int k = 0; k < K; ++k) {
        V a[U][CI][NV] = {};
        for (int64_t r0 = 0; r0 < nb; r0 += U)
          for (int u = 0; u < U; ++u) {  // rows past the panel: its last row, absent
            const int64_t o = o0 + std::min<int64_t>(r0 + u, nb - 1);
            const uint32_t i = uint32_t(table[o * K + k]);
            const T* xr = pick(i < uint64_t(n_in) && r0 + u < nb, x + int64_t(i) * CI, zeros);
            const T* gr = g + o * CO;
            for (int c = 0; c < CI; ++c)
              for (int v = 0; v < NV; ++v) a[u][c][v] += xr[c] * load(gr + v * L);
          }
        T* d = part + int64_t(k) * CI * CO;
        for (int c = 0; c < CI; ++c)
          for (int v = 0; v < NV; ++v) {
            V sum = a[0][c][v];
            for (int u = 1; u < U; ++u) sum += a[u][c][v];
            store(d + c * CO + v * L, load(d + c * CO + v * L) + sum);
          }
      }
    }
  }
}

template <typename T, int NV>
void weight_grad(const T* x, int64_t n_in, int ci, const T* g, int co, const int32_t* table,
                 int64_t n_out, int K, T* dw, int threads) {
  const int64_t size = int64_t(K) * ci * co;
  const int64_t chunks = std::max<int64_t>(1, std::min(MAX_CHUNKS, (n_out + CHUNK_ROWS - 1) / CHUNK_ROWS));
  std::vector<T> parts(chunks * size, T(0));
  bool dense = false;
  if constexpr (NV == 1) {
    dense = ci == 1 || ci == 8;
    if (ci == 1) weight_grad_dense<T, 1, 1>(x, n_in, g, table, n_out, K, parts.data(), chunks, threads);
    if (ci == 8) weight_grad_dense<T, 8, 1>(x, n_in, g, table, n_out, K, parts.data(), chunks, threads);
  }
#pragma omp parallel num_threads(threads)
  {
    std::vector<const T*> xs(KGROUP * WBLOCK), gs(KGROUP * WBLOCK);
    int cnt[KGROUP];
#pragma omp for schedule(dynamic, 1)
    for (int64_t ch = 0; ch < (dense ? 0 : chunks); ++ch) {
      T* part = parts.data() + ch * size;
      const int64_t lo = n_out * ch / chunks, hi = n_out * (ch + 1) / chunks;
      for (int64_t o0 = lo; o0 < hi; o0 += WBLOCK) {
        const int64_t nb = std::min(WBLOCK, hi - o0);
        for (int k0 = 0; k0 < K; k0 += KGROUP) {
          const int kn = std::min(KGROUP, K - k0);
          for (int kk = 0; kk < kn; ++kk) cnt[kk] = 0;
          for (int64_t r = 0; r < nb; ++r) {
            const int32_t* trow = table + (o0 + r) * K + k0;
            for (int kk = 0; kk < kn; ++kk) {
              const uint32_t i = uint32_t(trow[kk]);
              const bool present = i < uint64_t(n_in);
              const int64_t at = kk * WBLOCK + cnt[kk];
              xs[at] = pick(present, x + int64_t(i) * ci, x);
              gs[at] = g + (o0 + r) * co;
              cnt[kk] += present;
            }
          }
          for (int kk = 0; kk < kn; ++kk)
            if (cnt[kk])
              outer_sum<T, NV>(xs.data() + kk * WBLOCK, gs.data() + kk * WBLOCK, cnt[kk], ci, co,
                               part + int64_t(k0 + kk) * ci * co);
        }
      }
    }
#pragma omp for schedule(static)
    for (int64_t e = 0; e < size; ++e) {
      T s = parts[e];
      for (int64_t ch = 1; ch < chunks; ++ch) s += parts[ch * size + e];
      dw[e] = s;
    }
  }
}

template <typename T>
void weight_grad_any(const T* x, int64_t n_in, int ci, const T* g, int co, const int32_t* table,
                     int64_t n_out, int K, T* dw, int threads) {
  MOS4D_WIDTHS(weight_grad, x, n_in, ci, g, co, table, n_out, K, dw, threads)
}

}  // namespace mos4d

using mos4d::weight_grad_any;

extern "C" {

void mos4d_weight_grad_f32(const float* x, int64_t n_in, int ci, const float* g, int co, const int32_t* table,
                           int64_t n_out, int K, float* dw, int threads) {
  weight_grad_any<float>(x, n_in, ci, g, co, table, n_out, K, dw, threads);
}

void mos4d_weight_grad_f64(const double* x, int64_t n_in, int ci, const double* g, int co, const int32_t* table,
                           int64_t n_out, int K, double* dw, int threads) {
  weight_grad_any<double>(x, n_in, ci, g, co, table, n_out, K, dw, threads);
}

}  // extern "C"
