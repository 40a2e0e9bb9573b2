#pragma once
/// \file disparity_errors.hpp
/// EPE, D1 and bad-k over the valid pixels (definitions in tools/README.md, paper §4.1).
///   EPE = mean ε,  D1 = #{ε > 3 and ε/|gt| > 0.05} / n,  thres-k = #{ε > k} / n.
/// No valid pixel: every value is NaN (count = 0).

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

#include "sedloss/metrics/common.hpp"

namespace sedloss::metrics {

/// The disparity metrics of a set of valid pixels.
struct disparity_errors {
  std::size_t count = 0;           ///< number of valid pixels n
  double epe = 0.0;                ///< mean ε
  double d1 = 0.0;                 ///< D1 fraction (not %)
  std::size_t outliers = 0;        ///< D1 outliers (d1 · count)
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
  std::size_t& outliers = r.outliers;
  std::vector<std::size_t> above(bad_thresholds.size(), 0);
  for (std::size_t i = 0; i < r.count; ++i) {
    const double e = s.error[i];
    sum += e;
    outliers += s.outlier[i];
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

/// D1 by region and class as the KITTI 2015 devkit prints it: D1-bg, D1-fg, D1-all over the
/// non-occluded (`disp_noc`) and all (`disp_occ`) ground truth. Counts only: images add up
/// (pooled over the pixels of the set, as the devkit sums its error counts) and merge.
struct kitti_d1_counts {
  enum region { noc = 0, all = 1 };
  enum cls { bg = 0, fg = 1, both = 2 };
  std::uint64_t valid[2][3] = {{0, 0, 0}, {0, 0, 0}};
  std::uint64_t outliers[2][3] = {{0, 0, 0}, {0, 0, 0}};
  bool has_noc = false, has_objects = false;

  /// Outlier fraction of a region and class (NaN without pixels).
  double d1(region r, cls c) const {
    return valid[r][c] ? static_cast<double>(outliers[r][c]) / static_cast<double>(valid[r][c])
                       : std::numeric_limits<double>::quiet_NaN();
  }
  void merge(const kitti_d1_counts& o) {
    for (int r = 0; r < 2; ++r)
      for (int c = 0; c < 3; ++c) {
        valid[r][c] += o.valid[r][c];
        outliers[r][c] += o.outliers[r][c];
      }
    has_noc = has_noc || o.has_noc;
    has_objects = has_objects || o.has_objects;
  }
};

/// Adds one image to `counts`. A pixel belongs to "all" when 0 < gt_all < max_disp, to "noc"
/// when 0 < gt_noc < max_disp (gt_noc empty: no noc region), and is foreground when obj_map is
/// nonzero (obj_map empty: everything background); `mask` (optional, nonzero = evaluate) limits
/// both regions. The D1 rule (ε > 3 and ε > 5 % of |gt|) uses each region's own ground truth.
/// \throws sedloss::invalid_argument for sizes other than pred's.
template <class Scalar>
void add_kitti_d1(span<const Scalar> pred, span<const Scalar> gt_all, span<const Scalar> gt_noc,
                  span<const Scalar> obj_map, double max_disp, kitti_d1_counts& counts,
                  mask_view mask = {}) {
  const std::size_t n = pred.size();
  SEDLOSS_CHECK(gt_all.size() == n, "kitti D1: gt has " << gt_all.size() << " pixels, pred " << n);
  SEDLOSS_CHECK(gt_noc.empty() || gt_noc.size() == n,
                "kitti D1: noc gt has " << gt_noc.size() << " pixels, pred " << n);
  SEDLOSS_CHECK(obj_map.empty() || obj_map.size() == n,
                "kitti D1: obj_map has " << obj_map.size() << " pixels, pred " << n);
  SEDLOSS_CHECK(mask.empty() || mask.size() == n,
                "kitti D1: mask has " << mask.size() << " pixels, pred " << n);
  counts.has_noc = counts.has_noc || !gt_noc.empty();
  counts.has_objects = counts.has_objects || !obj_map.empty();
  for (std::size_t i = 0; i < n; ++i) {
    if (!mask.empty() && mask[i] == 0) continue;
    const int c =
        !obj_map.empty() && obj_map[i] != Scalar(0) ? kitti_d1_counts::fg : kitti_d1_counts::bg;
    const auto count = [&](int region, Scalar g) {
      if (!is_valid_gt(static_cast<double>(g), max_disp)) return;
      const double e = static_cast<double>(std::fabs(pred[i] - g));
      const std::uint64_t out = is_d1_outlier(e, static_cast<double>(g)) ? 1 : 0;
      counts.valid[region][c] += 1;
      counts.valid[region][kitti_d1_counts::both] += 1;
      counts.outliers[region][c] += out;
      counts.outliers[region][kitti_d1_counts::both] += out;
    };
    count(kitti_d1_counts::all, gt_all[i]);
    if (!gt_noc.empty()) count(kitti_d1_counts::noc, gt_noc[i]);
  }
}

}  // namespace sedloss::metrics
