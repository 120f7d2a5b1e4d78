#include "policy/dense_kernel.h"

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#include <atomic>

#include "Eigen/Core"

namespace rpl::policy {
namespace {
std::atomic<bool> enabled{true};
}  // namespace

void SetDenseKernelEnabled(bool on) { enabled.store(on, std::memory_order_relaxed); }

#if defined(__AVX512F__)
namespace {

// Columns per tile: 2 * 12 accumulators + 2 weight vectors + 1 broadcast fit the 32 registers.
constexpr int kCols = 12;

// One tile: rows [0, 32) of W (leading dimension ldw) times columns [0, NR) of X.
template <int NR, bool kRelu>
inline void Tile(const float* __restrict w, int64_t ldw, const float* __restrict x, int64_t ldx,
                 int64_t k, const float* __restrict b, float* __restrict z, int64_t ldz) {
  __m512 acc0[NR];
  __m512 acc1[NR];
  for (int j = 0; j < NR; ++j) {
    acc0[j] = _mm512_setzero_ps();
    acc1[j] = _mm512_setzero_ps();
  }
  for (int64_t p = 0; p < k; ++p) {
    const __m512 w0 = _mm512_loadu_ps(w + p * ldw);
    const __m512 w1 = _mm512_loadu_ps(w + p * ldw + 16);
#pragma GCC unroll 16
    for (int j = 0; j < NR; ++j) {
      const __m512 xv = _mm512_set1_ps(x[j * ldx + p]);
      acc0[j] = _mm512_fmadd_ps(w0, xv, acc0[j]);
      acc1[j] = _mm512_fmadd_ps(w1, xv, acc1[j]);
    }
  }
  const __m512 b0 = _mm512_loadu_ps(b);
  const __m512 b1 = _mm512_loadu_ps(b + 16);
  const __m512 zero = _mm512_setzero_ps();
  for (int j = 0; j < NR; ++j) {
    __m512 z0 = _mm512_add_ps(acc0[j], b0);
    __m512 z1 = _mm512_add_ps(acc1[j], b1);
    if (kRelu) {
      z0 = _mm512_max_ps(z0, zero);
      z1 = _mm512_max_ps(z1, zero);
    }
    _mm512_storeu_ps(z + j * ldz, z0);
    _mm512_storeu_ps(z + j * ldz + 16, z1);
  }
}

// All row tiles of NR columns starting at column j.
template <int NR, bool kRelu>
inline void Panel(const float* w, int64_t m, int64_t k, const float* x, int64_t ldx,
                  const float* b, float* z, int64_t ldz) {
  for (int64_t t = 0; t < m; t += 32) Tile<NR, kRelu>(w + t, m, x, ldx, k, b + t, z + t, ldz);
}

template <bool kRelu>
void Forward(const float* w, int64_t m, int64_t k, const float* x, int64_t ldx, int64_t n,
             const float* b, float* z, int64_t ldz) {
  const int64_t full = n / kCols;
  // Panels are independent; with OpenMP (RPL_OPENMP) they are shared out like Eigen's products.
#if defined(_OPENMP)
  const int threads = Eigen::nbThreads();
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1 && full >= 16)
#endif
  for (int64_t q = 0; q < full; ++q) {
    const int64_t j = q * kCols;
    Panel<kCols, kRelu>(w, m, k, x + j * ldx, ldx, b, z + j * ldz, ldz);
  }
  const int64_t j = full * kCols;
  const float* xr = x + j * ldx;
  float* zr = z + j * ldz;
  switch (n - j) {
    case 0: break;
    case 1: Panel<1, kRelu>(w, m, k, xr, ldx, b, zr, ldz); break;
    case 2: Panel<2, kRelu>(w, m, k, xr, ldx, b, zr, ldz); break;
    case 3: Panel<3, kRelu>(w, m, k, xr, ldx, b, zr, ldz); break;
    case 4: Panel<4, kRelu>(w, m, k, xr, ldx, b, zr, ldz); break;
    case 5: Panel<5, kRelu>(w, m, k, xr, ldx, b, zr, ldz); break;
    case 6: Panel<6, kRelu>(w, m, k, xr, ldx, b, zr, ldz); break;
    case 7: Panel<7, kRelu>(w, m, k, xr, ldx, b, zr, ldz); break;
    case 8: Panel<8, kRelu>(w, m, k, xr, ldx, b, zr, ldz); break;
    case 9: Panel<9, kRelu>(w, m, k, xr, ldx, b, zr, ldz); break;
    case 10: Panel<10, kRelu>(w, m, k, xr, ldx, b, zr, ldz); break;
    case 11: Panel<11, kRelu>(w, m, k, xr, ldx, b, zr, ldz); break;
  }
}

}  // namespace

bool DenseKernelAvailable() { return enabled.load(std::memory_order_relaxed); }

bool DenseForward(const float* w, int64_t m, int64_t k, const float* x, int64_t ldx, int64_t n,
                  const float* b, bool relu, float* z, int64_t ldz) {
  if (!DenseKernelAvailable()) return false;
  if (m <= 0 || m % kDenseKernelRows != 0 || k < 0 || n < 0 || ldx < k || ldz < m) return false;
  if (relu) {
    Forward<true>(w, m, k, x, ldx, n, b, z, ldz);
  } else {
    Forward<false>(w, m, k, x, ldx, n, b, z, ldz);
  }
  return true;
}

#else  // !__AVX512F__

bool DenseKernelAvailable() { return false; }

bool DenseForward(const float*, int64_t, int64_t, const float*, int64_t, int64_t, const float*,
                  bool, float*, int64_t) {
  return false;
}

#endif

}  // namespace rpl::policy
