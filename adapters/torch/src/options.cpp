/// \file options.cpp
/// SEDLossOptions → the core's sed_loss_options: the string options are parsed by the core's
/// option_names.hpp, the numeric ones checked by its option checks (bins.hpp,
/// soft_histogram.hpp, inliers.hpp); their messages are passed on with the adapter's option
/// names in front.

#include <cmath>
#include <limits>

#include "detail.hpp"
#include "sedloss/losses/option_names.hpp"

namespace sedloss::torch::detail {

namespace {

/// Runs one of the core's option checks or parsers (option_names.hpp); its message is prefixed
/// with the adapter options that feed the checked struct (the core names its own fields, e.g.
/// bin_options 'count' = n_bins), none for the parsers, which name the option themselves.
template <class Check>
void core_check(const char* adapter_options, Check&& check) {
  try {
    check();
  } catch (const sedloss::invalid_argument& e) {
    if (adapter_options == nullptr) TORCH_CHECK(false, "SEDLossOptions: ", e.what());
    TORCH_CHECK(false, "SEDLossOptions (", adapter_options, "): ", e.what());
  }
}

template <class Check>
void core_check(Check&& check) {
  core_check(nullptr, check);
}

}  // namespace

scale_config make_scale_config(const SEDLossOptions& options) {
  scale_config c;
  sedloss::sed_loss_options& o = c.core;
  core_check([&] {
    o.type = sedloss::parse_loss_type(options.loss_type());
    o.bins.schedule = sedloss::parse_bin_schedule(options.bin_scale());
    o.inliers.rule = sedloss::parse_inlier_rule(options.inliers());
    o.nll = sedloss::parse_likelihood(options.likelihood());
  });
  TORCH_CHECK(options.n_bins() >= std::numeric_limits<int>::min() &&
                  options.n_bins() <= std::numeric_limits<int>::max(),
              "SEDLossOptions: n_bins is ", options.n_bins(), ", outside the range of int");
  o.bins.count = static_cast<int>(options.n_bins());
  o.bins.alpha_max = options.alpha_max();
  o.bins.float32_centres = options.float32_centres();
  core_check("n_bins, alpha_max", [&] { sedloss::check_bin_options(o.bins); });
  o.histogram.lambda1 = options.lambda1();
  o.histogram.lambda2 = options.lambda2();
  core_check("lambda1, lambda2", [&] { sedloss::check_soft_histogram_options(o.histogram); });
  o.inliers.k = options.k();
  core_check("k", [&] { sedloss::check_inlier_options(o.inliers); });
  // The core checks max_disp and the scale weights inside sed_loss_scale and
  // sed_loss_multi_scale; the ATen path runs neither, so both are checked here once.
  TORCH_CHECK(!std::isnan(options.max_disp()), "SEDLossOptions: max_disp is NaN");
  o.max_disp = options.max_disp();
  for (std::size_t k = 0; k < options.weights().size(); ++k)
    TORCH_CHECK(std::isfinite(options.weights()[k]), "SEDLossOptions: weights[", k, "] is ",
                options.weights()[k], ", need a finite value");
  o.detach_centres = options.detach_centres();
  o.evaluation = options.exact_histograms() ? sedloss::histogram_evaluation::exact
                                            : sedloss::histogram_evaluation::automatic;
  c.reducer = options.reducer();
  o.reduce = c.reducer.get();
  o.lambda_auc = options.lambda_auc();
  TORCH_CHECK(options.auc_points() >= 2 && options.auc_points() <= 1000000,
              "SEDLossOptions: auc_points is ", options.auc_points(), ", need 2 … 10^6");
  o.auc.points = static_cast<int>(options.auc_points());
  o.auc.temperature = options.auc_temperature();
  core_check([&] { sedloss::detail::check_auc_term(o); });
  c.alpha = sedloss::bin_coefficients(o.bins);
  c.force_aten = options.force_aten();
  return c;
}

}  // namespace sedloss::torch::detail
