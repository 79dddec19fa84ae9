// The backward of out[o] = sum_k x[table[o, k]] @ w[k].
//
// conv_backward: both gradients in one pass over the input rows i, from the pair lists of the
// table seen from the input side (the output row o that reads i at each offset; a symmetric
// map's own lists, offsets reversed). Each listed g[o] feeds gx[i] += g[o] @ w[k]^T and
// dw[k] += x[i]^T g[o] while it is in cache: one gather of g per pair instead of a gather of
// g (input gradient) and one of x (weight gradient) in two passes, each costing about a
// forward.
//
// weight_grad: dw alone, over the output rows of the table (a layer whose input needs no
// gradient: the first, one channel into 8, whose 125-offset map has no pair lists).
//
// dw: a partial sum per chunk of rows, the chunks summed in a fixed order; the count of chunks
// does not depend on the thread count, so neither does the result.

#include "fused_conv.h"

namespace mos4d {

// part[c, :] += sum_p xs[p][c] * gs[p][:] over n pairs (part: ci x co), xs and gs any lists
// of rows (Rows, or arrays of pointers).
template <typename T, int NV, typename XS, typename GS>
void outer_sum_of(const XS& xs, const GS& gs, int n, int ci, int co, T* part) {
  if constexpr (NV == 0) {
    for (int p = 0; p < n; ++p) {
      const T *xr = xs[p], *gr = gs[p];
      for (int c = 0; c < ci; ++c) {
        const T xv = xr[c];
        T* d = part + int64_t(c) * co;
#pragma omp simd
        for (int j = 0; j < co; ++j) d[j] += xv * gr[j];
      }
    }
  } else {
    using V = typename Vec<T>::type;
    // CR channels x TV vectors of part at a time: wide rows in tiles of 3 or 4 vectors, so
    // that a tile's loads of g are shared by CR channels (one channel of 8 vectors loads as
    // much as it multiplies)
    constexpr int L = Vec<T>::lanes, CO = NV * L, TV = NV <= 4 ? NV : NV == 6 ? 3 : 4, CR = at_once(TV);
    int c = 0;
    for (; c + CR <= ci; c += CR)
      for (int t = 0; t < NV; t += TV) {
        V a[CR][TV];
        for (int r = 0; r < CR; ++r)
          for (int v = 0; v < TV; ++v) a[r][v] = load(part + int64_t(c + r) * CO + (t + v) * L);
        for (int p = 0; p < n; ++p) {
          const T *xr = xs[p] + c, *gr = gs[p] + t * L;
          V g[TV];
          for (int v = 0; v < TV; ++v) g[v] = load(gr + v * L);
          for (int r = 0; r < CR; ++r) {
            const T xv = xr[r];
            for (int v = 0; v < TV; ++v) a[r][v] += xv * g[v];
          }
        }
        for (int r = 0; r < CR; ++r)
          for (int v = 0; v < TV; ++v) store(part + int64_t(c + r) * CO + (t + v) * L, a[r][v]);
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

// The same, n <= WBLOCK. Where the pairs are gone over more than once (more channels than at
// once, or more than one tile), their rows are looked up once first.
template <typename T, int NV, typename XS, typename GS>
void outer_sum(const XS& xs, const GS& gs, int n, int ci, int co, T* part) {
  constexpr int TV = NV <= 4 ? NV : NV == 6 ? 3 : 4;
  if (NV > TV || ci > at_once(TV)) {
    const T *xp[WBLOCK], *gp[WBLOCK];
    for (int p = 0; p < n; ++p) {
      xp[p] = xs[p];
      gp[p] = gs[p];
    }
    outer_sum_of<T, NV>(xp, gp, n, ci, co, part);
  } else {
    outer_sum_of<T, NV>(xs, gs, n, ci, co, part);
  }
}

// Thin layers: every slot of the table visited, row by row (an absent input is a row of
// zeros): g[o] stays in registers for the row and dw (K x CI x CO, a few KiB) in L1. The table
// is read in its own order; down columns, a panel's rows are as many cache lines, which
// cost more than the loads and stores of dw.
template <typename T, int CI, int NV>
void weight_grad_dense(const T* x, int64_t n_in, const T* g, const int32_t* table, int64_t n_out, int K,
                       T* parts, int64_t chunks, int threads) {
  using V = typename Vec<T>::type;
  constexpr int L = Vec<T>::lanes, CO = NV * L;
  const int64_t size = int64_t(K) * CI * CO;
  const T zeros[CI] = {};
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1)
  for (int64_t ch = 0; ch < chunks; ++ch) {
    T* part = parts + ch * size;
    for (int64_t o = n_out * ch / chunks; o < n_out * (ch + 1) / chunks; ++o) {
      V gv[NV];
      for (int v = 0; v < NV; ++v) gv[v] = load(g + o * CO + v * L);
      const int32_t* trow = table + o * K;
      for (int k = 0; k < K; ++k) {
        const uint32_t i = uint32_t(trow[k]);
        const T* xr = pick(i < uint64_t(n_in), x + int64_t(i) * CI, zeros);
        T* d = part + int64_t(k) * CI * CO;
        for (int c = 0; c < CI; ++c)
          for (int v = 0; v < NV; ++v) store(d + c * CO + v * L, load(d + c * CO + v * L) + xr[c] * gv[v]);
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
    std::vector<int32_t> from(KGROUP * WBLOCK), rows(KGROUP * WBLOCK);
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
            if (k0 == 0 && o0 + WBLOCK + r < n_out) prefetch_row(trow + WBLOCK * K, K);
            for (int kk = 0; kk < kn; ++kk) {
              const int32_t i = trow[kk];
              const int64_t at = kk * WBLOCK + cnt[kk];
              from[at] = i;
              rows[at] = int32_t(r);
              cnt[kk] += uint32_t(i) < uint64_t(n_in);
            }
          }
          for (int kk = 0; kk < kn; ++kk)
            if (cnt[kk])
              outer_sum<T, NV>(Rows<T, int32_t>{x, from.data() + kk * WBLOCK, ci},
                               Rows<T, int32_t>{g + o0 * co, rows.data() + kk * WBLOCK, co}, cnt[kk], ci, co,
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

// The compiled variant of a kernel for a width: both gradients need one each, for different
// widths (gx has ci channels, dw's rows co), so they are picked at run time, once per call.
template <typename T>
using RowsFn = void (*)(const Rows<T, int32_t>&, const uint8_t*, int, const T*, int, int, T*);
template <typename T>
using OuterFn = void (*)(const Rows<T, uint8_t>&, const Rows<T, int32_t>&, int, int, int, T*);

template <typename T>
RowsFn<T> rows_kernel(int width) {
  return with_vectors(vectors<T>(width), [](auto nv) -> RowsFn<T> { return rows_times_w<T, decltype(nv)::value>; });
}

template <typename T>
OuterFn<T> outer_kernel(int width) {
  return with_vectors(vectors<T>(width), [](auto nv) -> OuterFn<T> {
    return outer_sum<T, decltype(nv)::value, Rows<T, uint8_t>, Rows<T, int32_t>>;
  });
}

// lists: the pair lists (fused_conv.h) of the table from the input side, (n_in, K): column k'
// of row i is the output row that reads input i at offset k (k' = K-1-k when reverse: a
// symmetric map's own table). wt: w transposed per offset (K x co x ci). Writes gx (n_in x ci)
// and dw (K x ci x co).
template <typename T>
void conv_backward(const T* x, int64_t n_in, int ci, const T* g, int co, const T* wt, const Lists& lists,
                   bool reverse, T* gx, T* dw, int threads) {
  const int K = lists.K;
  const RowsFn<T> rows_fn = rows_kernel<T>(ci);
  const OuterFn<T> outer_fn = outer_kernel<T>(co);
  const int64_t size = int64_t(K) * ci * co, blocks = (n_in + BLOCK - 1) / BLOCK;
  const int64_t chunks = std::max<int64_t>(1, std::min(MAX_CHUNKS, (n_in + CHUNK_ROWS - 1) / CHUNK_ROWS));
  std::vector<T> parts(chunks * size, T(0));
#pragma omp parallel num_threads(threads)
  {
    std::vector<T> acc((BLOCK + 1) * ci);  // row BLOCK: where padding rows go
#pragma omp for schedule(dynamic, 1)
    for (int64_t ch = 0; ch < chunks; ++ch) {
      T* part = parts.data() + ch * size;
      const int64_t b0 = blocks * ch / chunks, b1 = blocks * (ch + 1) / chunks;
      for (int64_t b = b0; b < b1; ++b) {
        const int64_t i0 = b * BLOCK, nb = std::min(BLOCK, n_in - i0);
        std::fill(acc.begin(), acc.begin() + nb * ci, T(0));
        for_each_pairs(lists, b, reverse, [&](int k, int64_t at, int n) {
          const Rows<T, int32_t> gs{g, lists.idx + at, co};
          outer_fn(Rows<T, uint8_t>{x + i0 * ci, lists.row + at, ci}, gs, n, ci, co, part + int64_t(k) * ci * co);
          rows_fn(gs, lists.row + at, n, wt + int64_t(k) * co * ci, co, ci, acc.data());
        });
        std::memcpy(gx + i0 * ci, acc.data(), sizeof(T) * nb * ci);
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
  with_vectors(vectors<T>(co), [&](auto nv) {
    weight_grad<T, decltype(nv)::value>(x, n_in, ci, g, co, table, n_out, K, dw, threads);
  });
}

}  // namespace mos4d

using mos4d::conv_backward;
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

void mos4d_conv_backward_f32(const float* x, int64_t n_in, int ci, const float* g, int co, const float* wt,
                             const int64_t* start, const int32_t* idx, const uint8_t* row, int K, int reverse,
                             float* gx, float* dw, int threads) {
  conv_backward<float>(x, n_in, ci, g, co, wt, mos4d::Lists{start, idx, row, K}, reverse != 0, gx, dw, threads);
}

void mos4d_conv_backward_f64(const double* x, int64_t n_in, int ci, const double* g, int co, const double* wt,
                             const int64_t* start, const int32_t* idx, const uint8_t* row, int K, int reverse,
                             double* gx, double* dw, int threads) {
  conv_backward<double>(x, n_in, ci, g, co, wt, mos4d::Lists{start, idx, row, K}, reverse != 0, gx, dw, threads);
}

}  // extern "C"
