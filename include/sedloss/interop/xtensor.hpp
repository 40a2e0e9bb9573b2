#pragma once
/// \file xtensor.hpp
/// Opt-in xtensor glue: sed_loss_scale on xtensor containers, adaptors, views and expressions.
/// Include this header only when you use xtensor; the core never does.
///
/// Contiguous row-major inputs with a data interface (xarray, xtensor, adapt, contiguous views)
/// are viewed without a copy; other expressions are evaluated into a temporary first. Gradient
/// outputs must be contiguous row-major containers. All shapes must equal pred's.

#include <algorithm>
#include <type_traits>
#include <xtensor/xarray.hpp>
#include <xtensor/xeval.hpp>
#include <xtensor/xexpression.hpp>
#include <xtensor/xutils.hpp>

#include "sedloss/error.hpp"
#include "sedloss/losses/sed_loss.hpp"
#include "sedloss/view.hpp"

namespace sedloss::xtensor {

namespace detail {

template <class E>
bool is_contiguous_row_major(const E& e) {
  return e.is_contiguous() && (e.dimension() <= 1 || e.layout() == xt::layout_type::row_major);
}

template <class E, class F>
void check_shape(const char* name, const E& e, const F& pred) {
  const bool same = e.dimension() == pred.dimension() &&
                    std::equal(e.shape().begin(), e.shape().end(), pred.shape().begin());
  SEDLOSS_CHECK(same, "sedloss::xtensor: argument '"
                          << name << "' has shape of size " << e.size() << " and " << e.dimension()
                          << " dimensions, differing from 'pred' (" << pred.size() << " elements, "
                          << pred.dimension() << " dimensions)");
}

/// View of e's elements in row-major order; evaluates into `storage` when e has no contiguous
/// row-major data.
template <class E, class Scalar>
span<const Scalar> input_view(const E& e, xt::xarray<Scalar>& storage) {
  if constexpr (xt::has_data_interface<E>::value) {
    if (is_contiguous_row_major(e))
      return {e.data() + e.data_offset(), static_cast<std::size_t>(e.size())};
  }
  storage = e;
  return {storage.data(), storage.size()};
}

template <class E>
auto output_view(const char* name, E& e) {
  static_assert(xt::has_data_interface<E>::value,
                "sedloss::xtensor: gradient outputs need a data interface (container or adaptor)");
  SEDLOSS_CHECK(is_contiguous_row_major(e),
                "sedloss::xtensor: argument '" << name << "' is not contiguous row-major");
  using Scalar = std::remove_reference_t<decltype(*e.data())>;
  return span<Scalar>(e.data() + e.data_offset(), static_cast<std::size_t>(e.size()));
}

}  // namespace detail

/// sed_loss_scale (see sedloss/losses/sed_loss.hpp) on xtensor expressions; value only.
template <class Pred, class Gt, class LogSigma>
scale_breakdown sed_loss_scale(const xt::xexpression<Pred>& pred, const xt::xexpression<Gt>& gt,
                               const xt::xexpression<LogSigma>& log_sigma,
                               const sed_loss_options& options = {}) {
  using Scalar = std::decay_t<typename Pred::value_type>;
  static_assert(std::is_same_v<Scalar, float> || std::is_same_v<Scalar, double>,
                "sedloss::xtensor: value_type must be float or double");
  static_assert(std::is_same_v<Scalar, std::decay_t<typename Gt::value_type>> &&
                    std::is_same_v<Scalar, std::decay_t<typename LogSigma::value_type>>,
                "sedloss::xtensor: pred, gt and log_sigma must have the same value_type");
  const auto& p = pred.derived_cast();
  detail::check_shape("gt", gt.derived_cast(), p);
  detail::check_shape("log_sigma", log_sigma.derived_cast(), p);
  xt::xarray<Scalar> pt, gtt, st;
  return sedloss::sed_loss_scale<Scalar>(detail::input_view(p, pt),
                                         detail::input_view(gt.derived_cast(), gtt),
                                         detail::input_view(log_sigma.derived_cast(), st), options);
}

/// As above, also writing both gradients (times grad_scale) into caller-allocated containers of
/// pred's shape.
template <class Pred, class Gt, class LogSigma, class GradPred, class GradLogSigma>
scale_breakdown sed_loss_scale(const xt::xexpression<Pred>& pred, const xt::xexpression<Gt>& gt,
                               const xt::xexpression<LogSigma>& log_sigma,
                               const sed_loss_options& options,
                               xt::xexpression<GradPred>& grad_pred,
                               xt::xexpression<GradLogSigma>& grad_log_sigma,
                               double grad_scale = 1.0) {
  using Scalar = std::decay_t<typename Pred::value_type>;
  static_assert(std::is_same_v<Scalar, float> || std::is_same_v<Scalar, double>,
                "sedloss::xtensor: value_type must be float or double");
  const auto& p = pred.derived_cast();
  detail::check_shape("gt", gt.derived_cast(), p);
  detail::check_shape("log_sigma", log_sigma.derived_cast(), p);
  detail::check_shape("grad_pred", grad_pred.derived_cast(), p);
  detail::check_shape("grad_log_sigma", grad_log_sigma.derived_cast(), p);
  xt::xarray<Scalar> pt, gtt, st;
  span<Scalar> gp = detail::output_view("grad_pred", grad_pred.derived_cast());
  span<Scalar> gs = detail::output_view("grad_log_sigma", grad_log_sigma.derived_cast());
  return sedloss::sed_loss_scale<Scalar>(
      detail::input_view(p, pt), detail::input_view(gt.derived_cast(), gtt),
      detail::input_view(log_sigma.derived_cast(), st), options, gp, gs, {}, grad_scale);
}

}  // namespace sedloss::xtensor
