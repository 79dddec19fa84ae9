// Fused sparse convolution on a CPU: gather, multiply and accumulate per output row.
//
// Plain C++ with OpenMP and a C ABI, loaded through ctypes by fused_conv.py (which says why).
// Every array is row-major and contiguous; a table is (n_rows, K) int32 whose value n_src
// (or anything >= n_src) means "no source row at this offset".
//
// gather_mm:   out[o] = sum_k src[table[o, k']] @ w[k], k ascending, k' = reverse ? K-1-k : k.
//              Rows are taken BLOCK at a time, offset by offset, so that W[k] stays in cache
//              for the block; each output row is accumulated in a private buffer and written
//              once (no atomics; the result does not depend on the thread count).
// weight_grad: dw[k] = sum_o x[table[o, k]]^T g[o]: per chunk of output rows a partial dw,
//              the chunks summed in a fixed order (the count of chunks does not depend on
//              the thread count either, so neither does the result).

#include <omp.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <vector>

namespace {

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

template <typename T>
void gather_mm_any(const T* src, int64_t n_src, int ci, const T* w, int co, const int32_t* table,
                   int64_t n_out, int K, int reverse, T* out, int threads) {
  MOS4D_WIDTHS(gather_mm, src, n_src, ci, w, co, table, n_out, K, reverse != 0, out, threads)
}

template <typename T>
void weight_grad_any(const T* x, int64_t n_in, int ci, const T* g, int co, const int32_t* table,
                     int64_t n_out, int K, T* dw, int threads) {
  MOS4D_WIDTHS(weight_grad, x, n_in, ci, g, co, table, n_out, K, dw, threads)
}

}  // namespace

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

void mos4d_weight_grad_f32(const float* x, int64_t n_in, int ci, const float* g, int co, const int32_t* table,
                           int64_t n_out, int K, float* dw, int threads) {
  weight_grad_any<float>(x, n_in, ci, g, co, table, n_out, K, dw, threads);
}

void mos4d_weight_grad_f64(const double* x, int64_t n_in, int ci, const double* g, int co, const int32_t* table,
                           int64_t n_out, int K, double* dw, int threads) {
  weight_grad_any<double>(x, n_in, ci, g, co, table, n_out, K, dw, threads);
}

}  // extern "C"
