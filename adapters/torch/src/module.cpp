/// \file module.cpp
/// The SEDLoss module: the multi-scale total Σ_k c_k·loss_k (paper §3.4) over the scales of
/// one prediction, each scale through SEDLossScaleFunction.

#include <ostream>
#include <string>

#include "detail.hpp"

namespace sedloss::torch {

using at::Tensor;

SEDLossImpl::SEDLossImpl(SEDLossOptions options_) : options(std::move(options_)) { reset(); }

void SEDLossImpl::reset() { (void)detail::make_scale_config(options); }

void SEDLossImpl::pretty_print(std::ostream& stream) const {
  stream << "sedloss::torch::SEDLoss(loss_type=" << options.loss_type()
         << ", n_bins=" << options.n_bins() << ", bin_scale=" << options.bin_scale()
         << ", inliers=" << options.inliers() << ", k=" << options.k() << ")";
}

SEDLossOutput SEDLossImpl::forward(const std::vector<Tensor>& disp_scales,
                                   const std::vector<Tensor>& log_sigma_scales, const Tensor& gt,
                                   const Tensor& mask) {
  // Parsed per call (a few string compares and m powers): edits of `options` always apply.
  const detail::scale_config config = detail::make_scale_config(options);
  const bool uses_sigma = config.core.type != sedloss::loss_type::smooth_l1;
  const std::size_t count = disp_scales.size();
  TORCH_CHECK(count >= 1, "SEDLoss: disp_scales is empty, need at least one scale");
  TORCH_CHECK(log_sigma_scales.size() == count || (!uses_sigma && log_sigma_scales.empty()),
              "SEDLoss: log_sigma_scales has ", log_sigma_scales.size(),
              " tensors, disp_scales has ", count,
              uses_sigma ? "" : " (it may be empty for smooth_l1)");
  // One weight per scale, as sedloss::sed_loss_multi_scale demands.
  TORCH_CHECK(options.weights().size() == count, "SEDLoss: options.weights has ",
              options.weights().size(), " values, disp_scales has ", count,
              " scales; pass one weight per scale");
  detail::check_floating("SEDLoss", "gt", gt);
  const Tensor valid = detail::prepare_mask("SEDLoss", mask, "gt", gt);
  for (std::size_t k = 0; k < count; ++k) {
    const std::string d_name = "disp_scales[" + std::to_string(k) + "]";
    detail::check_floating("SEDLoss", d_name, disp_scales[k]);
    detail::check_like("SEDLoss", d_name, disp_scales[k], "gt", gt);
    if (uses_sigma) {
      const std::string s_name = "log_sigma_scales[" + std::to_string(k) + "]";
      detail::check_floating("SEDLoss", s_name, log_sigma_scales[k]);
      detail::check_like("SEDLoss", s_name, log_sigma_scales[k], "gt", gt);
    }
  }
  SEDLossOutput out;
  out.scales.reserve(count);
  for (std::size_t k = 0; k < count; ++k) {
    ScaleOutput r;
    try {
      r = detail::run_scale(disp_scales[k], uses_sigma ? log_sigma_scales[k] : Tensor(), gt, valid,
                            config);
    } catch (const c10::Error& e) {
      TORCH_CHECK(false, "SEDLoss: scale ", k, " (disp_scales[", k,
                  "]): ", e.what_without_backtrace());
    }
    const Tensor weighted = r.loss * options.weights()[k];
    out.total = k == 0 ? weighted : out.total + weighted;
    out.scales.push_back(std::move(r.stats));
  }
  return out;
}

}  // namespace sedloss::torch
