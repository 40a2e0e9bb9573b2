/// \file options.cpp
/// SEDLossOptions → the core's sed_loss_options: the string options are parsed here, the
/// numeric ones are checked by the core's own option checks (bins.hpp, soft_histogram.hpp,
/// inliers.hpp), whose messages are passed on with the adapter's option names in front.

#include <cmath>
#include <limits>

#include "detail.hpp"

namespace sedloss::torch::detail {

namespace {

sedloss::loss_type parse_loss_type(const std::string& type) {
  if (type == "UC" || type == "uc") return sedloss::loss_type::uc;
  if (type == "KG" || type == "kg") return sedloss::loss_type::kg;
  TORCH_CHECK(type == "smooth_l1",
              "SEDLossOptions: loss_type must be \"UC\", \"KG\" or \"smooth_l1\", got \"", type,
              "\"");
  return sedloss::loss_type::smooth_l1;
}

sedloss::bin_schedule parse_bin_scale(const std::string& scale) {
  TORCH_CHECK(scale == "log" || scale == "line" || scale == "linear",
              "SEDLossOptions: bin_scale must be \"log\" or \"line\", got \"", scale, "\"");
  return scale == "log" ? sedloss::bin_schedule::log : sedloss::bin_schedule::linear;
}

sedloss::inlier_rule parse_inliers(const std::string& rule) {
  if (rule == "none") return sedloss::inlier_rule::none;
  if (rule == "hard") return sedloss::inlier_rule::fixed;
  if (rule == "soft") return sedloss::inlier_rule::adaptive;
  TORCH_CHECK(rule == "soft_one_sided",
              "SEDLossOptions: inliers must be \"none\", \"hard\", \"soft\" or "
              "\"soft_one_sided\", got \"",
              rule, "\"");
  return sedloss::inlier_rule::adaptive_one_sided;
}

sedloss::likelihood parse_likelihood(const std::string& nll) {
  TORCH_CHECK(nll == "laplace" || nll == "gaussian",
              "SEDLossOptions: likelihood must be \"laplace\" or \"gaussian\", got \"", nll, "\"");
  return nll == "laplace" ? sedloss::likelihood::laplace : sedloss::likelihood::gaussian;
}

/// Runs one of the core's option checks; its message is prefixed with the adapter options that
/// feed the checked struct (the core names its own fields, e.g. bin_options 'count' = n_bins).
template <class Check>
void core_check(const char* adapter_options, Check&& check) {
  try {
    check();
  } catch (const sedloss::invalid_argument& e) {
    TORCH_CHECK(false, "SEDLossOptions (", adapter_options, "): ", e.what());
  }
}

}  // namespace

scale_config make_scale_config(const SEDLossOptions& options) {
  scale_config c;
  sedloss::sed_loss_options& o = c.core;
  o.type = parse_loss_type(options.loss_type());
  o.bins.schedule = parse_bin_scale(options.bin_scale());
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
  o.inliers.rule = parse_inliers(options.inliers());
  o.inliers.k = options.k();
  core_check("k", [&] { sedloss::check_inlier_options(o.inliers); });
  o.nll = parse_likelihood(options.likelihood());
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
  c.alpha = sedloss::bin_coefficients(o.bins);
  c.force_aten = options.force_aten();
  return c;
}

}  // namespace sedloss::torch::detail
