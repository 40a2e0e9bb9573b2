#pragma once
/// \file disparity_errors.hpp
/// EPE, D1 and bad-k over the valid pixels (definitions in tools/README.md, paper §4.1).
///   EPE = mean ε,  D1 = #{ε > 3 and ε/|gt| > 0.05} / n,  thres-k = #{ε > k} / n.
/// No valid pixel: every value is NaN (count = 0).

#include <cstddef>
#include <limits>
#include <vector>

#include "sedloss/metrics/common.hpp"

namespace sedloss::metrics {

/// The disparity metrics of a set of valid pixels.
struct disparity_errors {
  std::size_t count = 0;           ///< number of valid pixels n
  double epe = 0.0;                ///< mean ε
  double d1 = 0.0;                 ///< D1 fraction (not %)
  std::vector<double> thresholds;  ///< the k of bad-k
  std::vector<double> bad;         ///< fraction with ε > k, one per threshold
};

/// Disparity metrics from gathered samples.
inline disparity_errors compute_disparity_errors(const sample_set& s,
                                                 const std::vector<double>& bad_thresholds = {
                                                     1.0, 2.0, 3.0}) {
  disparity_errors r;
  r.count = s.size();
  r.thresholds = bad_thresholds;
  r.bad.assign(bad_thresholds.size(), 0.0);
  if (r.count == 0) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    r.epe = r.d1 = nan;
    for (double& b : r.bad) b = nan;
    return r;
  }
  double sum = 0.0;
  std::size_t outliers = 0;
  std::vector<std::size_t> above(bad_thresholds.size(), 0);
  for (std::size_t i = 0; i < r.count; ++i) {
    const double e = s.error[i];
    sum += e;
    outliers += is_d1_outlier(e, s.gt[i]) ? 1 : 0;
    for (std::size_t k = 0; k < bad_thresholds.size(); ++k)
      above[k] += e > bad_thresholds[k] ? 1 : 0;
  }
  const auto n = static_cast<double>(r.count);
  r.epe = sum / n;
  r.d1 = static_cast<double>(outliers) / n;
  for (std::size_t k = 0; k < above.size(); ++k) r.bad[k] = static_cast<double>(above[k]) / n;
  return r;
}

/// Disparity metrics of one image: EPE, D1 and bad-k for `options.bad_thresholds`.
/// \param mask optional; nonzero = valid, else the rule 0 < gt < options.max_disp.
template <class Scalar>
disparity_errors compute_disparity_errors(span<const Scalar> pred, span<const Scalar> gt,
                                          const metric_options& options = {}, mask_view mask = {}) {
  return compute_disparity_errors(
      gather(pred, gt, span<const Scalar>{}, uncertainty_kind::none, options, mask),
      options.bad_thresholds);
}

/// End-point error: mean |d̂ − d| over the valid pixels (NaN if none).
template <class Scalar>
double epe(span<const Scalar> pred, span<const Scalar> gt, const metric_options& options = {},
           mask_view mask = {}) {
  return compute_disparity_errors(pred, gt, options, mask).epe;
}

/// D1 fraction (KITTI 2015 rule: ε > 3 and ε/|gt| > 5 %) over the valid pixels (NaN if none).
template <class Scalar>
double d1(span<const Scalar> pred, span<const Scalar> gt, const metric_options& options = {},
          mask_view mask = {}) {
  return compute_disparity_errors(pred, gt, options, mask).d1;
}

/// bad-k: fraction of valid pixels with ε > k (NaN if none).
template <class Scalar>
double bad_fraction(span<const Scalar> pred, span<const Scalar> gt, double k,
                    const metric_options& options = {}, mask_view mask = {}) {
  metric_options o = options;
  o.bad_thresholds = {k};
  return compute_disparity_errors(pred, gt, o, mask).bad[0];
}

}  // namespace sedloss::metrics
