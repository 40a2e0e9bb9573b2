#pragma once
/// \file eigen.hpp
/// Opt-in Eigen glue: sed_loss_scale on Eigen dense arrays, matrices, maps and expressions.
/// Include this header only when you use Eigen (target Eigen3::Eigen); the core never does.
///
/// Contiguous inputs with direct access (Array, Matrix, Map, contiguous blocks) are viewed
/// without a copy; other expressions and strided blocks are evaluated into a temporary first.
/// Gradient outputs must be writable and contiguous. All arguments must have the same shape and,
/// for 2-D shapes, the same storage order, so that element i means the same pixel everywhere.

#include <Eigen/Core>
#include <type_traits>

#include "sedloss/error.hpp"
#include "sedloss/losses/sed_loss.hpp"
#include "sedloss/view.hpp"

namespace sedloss::eigen {

namespace detail {

template <class Derived>
constexpr bool has_direct_access = (int(Derived::Flags) & Eigen::DirectAccessBit) != 0;

/// True when the elements of `a` are one dense run in memory.
template <class Derived>
bool is_contiguous(const Eigen::DenseBase<Derived>& a) {
  const auto& d = a.derived();
  if (d.size() <= 1) return true;
  if (d.innerStride() != 1) return false;
  return d.innerSize() == 1 || d.outerSize() == 1 || d.outerStride() == d.innerSize();
}

template <class Derived>
void check_layout(const char* name, const Eigen::DenseBase<Derived>& a, Eigen::Index rows,
                  Eigen::Index cols, bool row_major) {
  SEDLOSS_CHECK(a.rows() == rows && a.cols() == cols,
                "sedloss::eigen: argument '" << name << "' is " << a.rows() << "x" << a.cols()
                                             << ", 'pred' is " << rows << "x" << cols);
  const bool is_2d = rows > 1 && cols > 1;
  SEDLOSS_CHECK(
      !is_2d || bool(Derived::IsRowMajor) == row_major,
      "sedloss::eigen: argument '" << name << "' has a different storage order than 'pred'");
}

/// View of a contiguous direct-access object, or of `storage` holding its evaluation (other
/// expressions, strided blocks).
template <class Derived, class Plain>
span<const typename Derived::Scalar> input_view(const Eigen::DenseBase<Derived>& a,
                                                Plain& storage) {
  if constexpr (has_direct_access<Derived>) {
    if (is_contiguous(a)) return {a.derived().data(), static_cast<std::size_t>(a.size())};
  }
  storage = a.derived();
  return {storage.data(), static_cast<std::size_t>(storage.size())};
}

template <class Derived>
span<typename Derived::Scalar> output_view(const char* name, Eigen::DenseBase<Derived>& a) {
  static_assert(has_direct_access<Derived>,
                "sedloss::eigen: gradient outputs need direct access (Array, Matrix, Map)");
  SEDLOSS_CHECK(is_contiguous(a), "sedloss::eigen: argument '"
                                      << name << "' is not contiguous (inner stride "
                                      << a.derived().innerStride() << ", outer stride "
                                      << a.derived().outerStride() << ")");
  return {a.derived().data(), static_cast<std::size_t>(a.size())};
}

template <class Derived>
using plain_t = typename Derived::PlainObject;

}  // namespace detail

/// sed_loss_scale (see sedloss/losses/sed_loss.hpp) on Eigen objects, value and breakdown only.
template <class Pred, class Gt, class LogSigma>
scale_breakdown sed_loss_scale(const Eigen::DenseBase<Pred>& pred, const Eigen::DenseBase<Gt>& gt,
                               const Eigen::DenseBase<LogSigma>& log_sigma,
                               const sed_loss_options& options = {}) {
  using Scalar = typename Pred::Scalar;
  static_assert(std::is_same_v<Scalar, float> || std::is_same_v<Scalar, double>,
                "sedloss::eigen: Scalar must be float or double");
  static_assert(std::is_same_v<Scalar, typename Gt::Scalar> &&
                    std::is_same_v<Scalar, typename LogSigma::Scalar>,
                "sedloss::eigen: pred, gt and log_sigma must have the same Scalar");
  const bool row_major = bool(Pred::IsRowMajor);
  detail::check_layout("gt", gt, pred.rows(), pred.cols(), row_major);
  detail::check_layout("log_sigma", log_sigma, pred.rows(), pred.cols(), row_major);
  detail::plain_t<Pred> pred_tmp;
  detail::plain_t<Gt> gt_tmp;
  detail::plain_t<LogSigma> sigma_tmp;
  return sedloss::sed_loss_scale<Scalar>(detail::input_view(pred, pred_tmp),
                                         detail::input_view(gt, gt_tmp),
                                         detail::input_view(log_sigma, sigma_tmp), options);
}

/// As above, also writing ∂loss/∂pred and ∂loss/∂log_sigma (times grad_scale) into
/// caller-allocated objects of the same shape.
template <class Pred, class Gt, class LogSigma, class GradPred, class GradLogSigma>
scale_breakdown sed_loss_scale(const Eigen::DenseBase<Pred>& pred, const Eigen::DenseBase<Gt>& gt,
                               const Eigen::DenseBase<LogSigma>& log_sigma,
                               const sed_loss_options& options,
                               Eigen::DenseBase<GradPred>& grad_pred,
                               Eigen::DenseBase<GradLogSigma>& grad_log_sigma,
                               double grad_scale = 1.0) {
  using Scalar = typename Pred::Scalar;
  static_assert(std::is_same_v<Scalar, float> || std::is_same_v<Scalar, double>,
                "sedloss::eigen: Scalar must be float or double");
  static_assert(std::is_same_v<Scalar, typename Gt::Scalar> &&
                    std::is_same_v<Scalar, typename LogSigma::Scalar> &&
                    std::is_same_v<Scalar, typename GradPred::Scalar> &&
                    std::is_same_v<Scalar, typename GradLogSigma::Scalar>,
                "sedloss::eigen: all arguments must have the same Scalar");
  const bool row_major = bool(Pred::IsRowMajor);
  detail::check_layout("gt", gt, pred.rows(), pred.cols(), row_major);
  detail::check_layout("log_sigma", log_sigma, pred.rows(), pred.cols(), row_major);
  detail::check_layout("grad_pred", grad_pred, pred.rows(), pred.cols(), row_major);
  detail::check_layout("grad_log_sigma", grad_log_sigma, pred.rows(), pred.cols(), row_major);
  detail::plain_t<Pred> pred_tmp;
  detail::plain_t<Gt> gt_tmp;
  detail::plain_t<LogSigma> sigma_tmp;
  return sedloss::sed_loss_scale<Scalar>(
      detail::input_view(pred, pred_tmp), detail::input_view(gt, gt_tmp),
      detail::input_view(log_sigma, sigma_tmp), options,
      detail::output_view("grad_pred", grad_pred),
      detail::output_view("grad_log_sigma", grad_log_sigma), {}, grad_scale);
}

}  // namespace sedloss::eigen
