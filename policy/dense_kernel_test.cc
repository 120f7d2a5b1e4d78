#include "policy/dense_kernel.h"

#include <random>

#include "Eigen/Core"
#include "gtest/gtest.h"

namespace rpl::policy {
namespace {

using Matrix = Eigen::MatrixXf;

Matrix RandomMatrix(int64_t rows, int64_t cols, std::mt19937* rng) {
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  Matrix m(rows, cols);
  for (int64_t i = 0; i < m.size(); ++i) m.data()[i] = u(*rng);
  return m;
}

// The kernel against Eigen's product, in double to take Eigen's own rounding out of it.
TEST(DenseKernelTest, MatchesTheEigenProductForEveryShapeAndEpilogue) {
  if (!DenseKernelAvailable()) GTEST_SKIP() << "this build has no AVX-512 dense kernel";
  std::mt19937 rng(7);
  for (int64_t m : {32, 64, 256}) {
    for (int64_t k : {1, 6, 10, 37, 256}) {
      for (int64_t n : {0, 1, 5, 11, 12, 13, 24, 200, 1025}) {
        for (bool relu : {false, true}) {
          const Matrix w = RandomMatrix(m, k, &rng);
          // X and Z inside larger matrices: leading dimensions above the row counts.
          const Matrix x_full = RandomMatrix(k + 3, n, &rng);
          const Eigen::VectorXf b = RandomMatrix(m, 1, &rng);
          Matrix z_full = Matrix::Constant(m + 5, n, 1234.5f);
          ASSERT_TRUE(DenseForward(w.data(), m, k, x_full.data(), k + 3, n, b.data(), relu,
                                   z_full.data(), m + 5));
          Eigen::MatrixXd want =
              (w.cast<double>() * x_full.topRows(k).cast<double>()).colwise() + b.cast<double>();
          if (relu) want = want.cwiseMax(0.0);
          const double tol = 1e-5 * static_cast<double>(k);
          for (int64_t j = 0; j < n; ++j) {
            for (int64_t i = 0; i < m; ++i) {
              ASSERT_NEAR(z_full(i, j), want(i, j), tol)
                  << "m " << m << " k " << k << " n " << n << " relu " << relu << " at " << i
                  << "," << j;
            }
            for (int64_t i = m; i < m + 5; ++i) ASSERT_EQ(z_full(i, j), 1234.5f);  // padding kept
          }
        }
      }
    }
  }
}

// A column's result is the same bits whatever else is in the batch and wherever it sits in it
// (a vehicle's action does not depend on which other vehicles share its forward pass).
TEST(DenseKernelTest, AColumnDoesNotDependOnItsBatch) {
  if (!DenseKernelAvailable()) GTEST_SKIP() << "this build has no AVX-512 dense kernel";
  std::mt19937 rng(11);
  const Matrix w = RandomMatrix(256, 256, &rng);
  const Eigen::VectorXf b = RandomMatrix(256, 1, &rng);
  const Matrix x = RandomMatrix(256, 29, &rng);
  Matrix all(256, 29);
  ASSERT_TRUE(DenseForward(w.data(), 256, 256, x.data(), 256, 29, b.data(), true, all.data(), 256));
  for (int64_t j = 0; j < 29; ++j) {
    Matrix one(256, 1);
    ASSERT_TRUE(DenseForward(w.data(), 256, 256, x.col(j).data(), 256, 1, b.data(), true,
                             one.data(), 256));
    for (int64_t i = 0; i < 256; ++i) ASSERT_EQ(one(i, 0), all(i, j)) << "column " << j;
  }
}

TEST(DenseKernelTest, DeclinesShapesItDoesNotHandle) {
  const Matrix w = Matrix::Ones(5, 4);
  const Matrix x = Matrix::Ones(4, 3);
  const Eigen::VectorXf b = Eigen::VectorXf::Zero(5);
  Matrix z = Matrix::Constant(5, 3, 7.0f);
  EXPECT_FALSE(DenseForward(w.data(), 5, 4, x.data(), 4, 3, b.data(), true, z.data(), 5));
  EXPECT_EQ(z, Matrix::Constant(5, 3, 7.0f));  // nothing written
  const Matrix w32 = Matrix::Ones(32, 4);
  Matrix z32(32, 3);
  EXPECT_FALSE(DenseForward(w32.data(), 32, 4, x.data(), 3, 3, b.data(), true, z32.data(), 32))
      << "ldx below k";
}

}  // namespace
}  // namespace rpl::policy
