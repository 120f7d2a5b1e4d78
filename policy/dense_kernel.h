// A single-precision dense-layer kernel for the networks' hot path: Z = act(W X + b) for a
// column-major W (m x k) and column-major batches X (k x n), Z (m x n), with the bias and the
// ReLU fused into the store. The learner spends most of an update valuing sampled actions with
// the target critic (3 x 256 hidden units on 131,200 columns); Eigen 3.4's general SGEMM reaches
// about 150 GFLOP/s on one AVX-512 core of the reference machine, this register-tiled kernel
// about 225 (docs/benchmarks.md, "The dense kernel").
//
// Each output tile of 32 rows x NR columns lives in 2 * NR AVX-512 registers for the whole
// reduction over k, summed in the order p = 0, 1, ..., k - 1 with fused multiply-adds, so the
// result of one column never depends on the other columns of the batch (a vehicle's action does
// not depend on which other vehicles share its batch). W is read in place: a tile's slice of
// column p is 128 contiguous bytes, and the whole of W (256 KB for 256 x 256) stays in L2.
#ifndef RPL_POLICY_DENSE_KERNEL_H_
#define RPL_POLICY_DENSE_KERNEL_H_

#include <cstdint>

namespace rpl::policy {

// True when this build has the kernel (compiled for AVX-512F) and it is enabled; otherwise
// DenseForward always returns false and callers use Eigen.
bool DenseKernelAvailable();

// Enables (the default) or disables the kernel for the whole process, so that a benchmark can
// time the same work on Eigen's products in the same run (`rpl bench learner` reports both).
// Thread-safe; a change applies to products that start after it.
void SetDenseKernelEnabled(bool enabled);

// Rows per tile: DenseForward handles m that is a multiple of this.
inline constexpr int kDenseKernelRows = 32;

// Z[:, j] = act(W X[:, j] + b) for j < n, act = ReLU if `relu`, identity otherwise. W is m x k
// with leading dimension m, X is k x n with leading dimension ldx >= k, Z is m x n with leading
// dimension ldz >= m; b has m entries. Z must not overlap W, X or b. Returns false (and writes
// nothing) when the kernel is not available or m is not a multiple of kDenseKernelRows.
bool DenseForward(const float* w, int64_t m, int64_t k, const float* x, int64_t ldx, int64_t n,
                  const float* b, bool relu, float* z, int64_t ldz);

}  // namespace rpl::policy

#endif  // RPL_POLICY_DENSE_KERNEL_H_
