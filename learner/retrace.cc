#include "learner/retrace.h"

#include <string>

#include "absl/strings/str_cat.h"

namespace rpl::learner {
namespace {

std::string ShapeString(const Eigen::ArrayXXd& a) { return absl::StrCat(a.rows(), "x", a.cols()); }

absl::Status CheckShape(const char* name, const Eigen::ArrayXXd& a, Eigen::Index rows,
                        Eigen::Index cols) {
  if (a.rows() == rows && a.cols() == cols) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat("RetraceTargets: ", name, " is ", ShapeString(a),
                                                 ", expected ", rows, "x", cols,
                                                 " (B = r.rows(), T = r.cols())"));
}

absl::Status ValidateInputs(const Eigen::ArrayXXd& q_t, const Eigen::ArrayXXd& v_t,
                            const Eigen::ArrayXXd& r, const Eigen::ArrayXXd& d,
                            const Eigen::ArrayXXd& log_rho) {
  const Eigen::Index b = r.rows(), t = r.cols();
  if (t < 1) {
    return absl::InvalidArgumentError(absl::StrCat("RetraceTargets: r is ", ShapeString(r),
                                                   ", needs at least one step (T >= 1)"));
  }
  if (auto s = CheckShape("q_t", q_t, b, t - 1); !s.ok()) return s;
  if (auto s = CheckShape("v_t", v_t, b, t); !s.ok()) return s;
  if (auto s = CheckShape("d", d, b, t); !s.ok()) return s;
  if (auto s = CheckShape("log_rho", log_rho, b, t - 1); !s.ok()) return s;
  return absl::OkStatus();
}

// The backward recursion; `c` is B x (T-1), shapes already validated.
Eigen::ArrayXXd Recurse(const Eigen::ArrayXXd& q_t, const Eigen::ArrayXXd& v_t,
                        const Eigen::ArrayXXd& r, const Eigen::ArrayXXd& d,
                        const Eigen::ArrayXXd& c) {
  const Eigen::Index t = r.cols();
  Eigen::ArrayXXd g(r.rows(), t);
  // Column-major: each column (one step of every sequence) is contiguous and vectorises.
  g.col(t - 1) = r.col(t - 1) + d.col(t - 1) * v_t.col(t - 1);
  for (Eigen::Index i = t - 2; i >= 0; --i) {
    // Step i + 1 lives in column i of q_t, v_t and c.
    g.col(i) = r.col(i) + d.col(i) * (v_t.col(i) + c.col(i) * (g.col(i + 1) - q_t.col(i)));
  }
  return g;
}

}  // namespace

Eigen::ArrayXXd RetraceTraceCoefficients(const Eigen::ArrayXXd& log_rho,
                                         const Eigen::ArrayXXd& lambda) {
  // min(1, exp(x)) = exp(min(0, x)): never overflows, and exp(-inf) = 0.
  Eigen::ArrayXXd c = log_rho.min(0.0).exp();
  if (lambda.size() == 1) {
    c *= lambda(0, 0);
  } else {
    c *= lambda;
  }
  return c;
}

absl::StatusOr<Eigen::ArrayXXd> RetraceTargets(const Eigen::ArrayXXd& q_t,
                                               const Eigen::ArrayXXd& v_t, const Eigen::ArrayXXd& r,
                                               const Eigen::ArrayXXd& d,
                                               const Eigen::ArrayXXd& log_rho,
                                               const Eigen::ArrayXXd& lambda) {
  if (auto s = ValidateInputs(q_t, v_t, r, d, log_rho); !s.ok()) return s;
  const bool broadcast = lambda.rows() == 1 && lambda.cols() == 1;
  if (!broadcast && (lambda.rows() != log_rho.rows() || lambda.cols() != log_rho.cols())) {
    return absl::InvalidArgumentError(absl::StrCat("RetraceTargets: lambda is ",
                                                   ShapeString(lambda), ", expected ",
                                                   log_rho.rows(), "x", log_rho.cols(), " or 1x1"));
  }
  // Written so that NaN fails too.
  if (lambda.size() > 0 && !((lambda >= 0.0).all() && (lambda <= 1.0).all())) {
    return absl::InvalidArgumentError(
        absl::StrCat("RetraceTargets: lambda must lie in [0, 1]; got values in [",
                     lambda.minCoeff(), ", ", lambda.maxCoeff(), "]"));
  }
  return Recurse(q_t, v_t, r, d, RetraceTraceCoefficients(log_rho, lambda));
}

absl::StatusOr<Eigen::ArrayXXd> RetraceTargets(const Eigen::ArrayXXd& q_t,
                                               const Eigen::ArrayXXd& v_t, const Eigen::ArrayXXd& r,
                                               const Eigen::ArrayXXd& d,
                                               const Eigen::ArrayXXd& log_rho, double lambda) {
  return RetraceTargets(q_t, v_t, r, d, log_rho, Eigen::ArrayXXd::Constant(1, 1, lambda));
}

absl::StatusOr<RetraceLossResult> RetraceLoss(const Eigen::ArrayXXd& q_tm1,
                                              const Eigen::ArrayXXd& targets) {
  if (q_tm1.rows() != targets.rows() || q_tm1.cols() != targets.cols()) {
    return absl::InvalidArgumentError(absl::StrCat("RetraceLoss: q_tm1 is ", ShapeString(q_tm1),
                                                   " but targets is ", ShapeString(targets)));
  }
  RetraceLossResult result;
  result.grad_q_tm1 = q_tm1 - targets;
  result.loss = 0.5 * result.grad_q_tm1.square();
  return result;
}

}  // namespace rpl::learner
