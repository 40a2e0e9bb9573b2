#pragma once
/// \file pixels.hpp
/// The pixels of sed_loss_scale as its tile kernels see them: the inputs on raw pointers with
/// the validity rule, and tiles of valid pixels (dense chunks or compacted ones).

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/config.hpp"
#include "sedloss/detail/dispatch.hpp"
#include "sedloss/detail/fused_kernels.hpp"
#include "sedloss/detail/vector_math.hpp"
#include "sedloss/error.hpp"
#include "sedloss/view.hpp"

namespace sedloss::detail {

/// The per-pixel inputs. A pixel is valid where mask ≠ 0, or (no mask) 0 < gt < max_disp,
/// tested as gt < gt_bound, the smallest Scalar ≥ max_disp (the same for every Scalar gt).
template <class Scalar>
struct pixel_inputs {
  pixel_inputs(const Scalar* p, const Scalar* g, const Scalar* s, const std::uint8_t* m,
               double max_disp)
      : pred(p), gt(g), log_sigma(s), mask(m) {
    constexpr double largest = static_cast<double>(std::numeric_limits<Scalar>::max());
    constexpr Scalar infinity = std::numeric_limits<Scalar>::infinity();
    gt_bound = max_disp > largest
                   ? infinity
                   : (max_disp < -largest ? -infinity : static_cast<Scalar>(max_disp));
    if (static_cast<double>(gt_bound) < max_disp) gt_bound = std::nextafter(gt_bound, infinity);
  }
  const Scalar* pred;
  const Scalar* gt;
  const Scalar* log_sigma;   ///< null: not used (smooth-L1)
  const std::uint8_t* mask;  ///< null: validity from gt
  Scalar gt_bound = Scalar(0);
};

/// The argument checks every per-pixel function of pred, gt and log σ shares (sed_loss_scale,
/// ape_loss, soft_auc): sizes (log_sigma may be empty where `log_sigma_optional`; gradients and
/// mask may be empty) and a finite grad_scale; `function` starts the messages.
template <class Scalar>
void check_pixel_arguments(const char* function, span<const Scalar> pred, span<const Scalar> gt,
                           span<const Scalar> log_sigma, span<Scalar> grad_pred,
                           span<Scalar> grad_log_sigma, mask_view mask, bool log_sigma_optional,
                           double grad_scale) {
  const std::size_t size = pred.size();
  check_size(function, "gt", gt.size(), "pred", size);
  check_size(function, "log_sigma", log_sigma.size(), "pred", size, log_sigma_optional);
  check_size(function, "grad_pred", grad_pred.size(), "pred", size, /*optional=*/true);
  check_size(function, "grad_log_sigma", grad_log_sigma.size(), "pred", size, /*optional=*/true);
  check_size(function, "mask", mask.size(), "pred", size, /*optional=*/true);
  SEDLOSS_CHECK(std::isfinite(grad_scale),
                function << ": argument 'grad_scale' is " << grad_scale << ", need finite");
}

/// valid[t] (1 or 0) and error[t] = |pred − gt| in double for the pixels start + t, t < len ≤ N.
template <class Scalar>
SEDLOSS_ALWAYS_INLINE void valid_errors(const pixel_inputs<Scalar>& in, std::size_t start,
                                        std::size_t len, double* __restrict valid,
                                        double* __restrict error) noexcept {
  const Scalar* __restrict pred = in.pred + start;
  const Scalar* __restrict gt = in.gt + start;
  if (in.mask != nullptr) {
    const std::uint8_t* __restrict mask = in.mask + start;
    for (std::size_t t = 0; t < len; ++t) valid[t] = mask[t] != 0 ? 1.0 : 0.0;
  } else {
    const Scalar bound = in.gt_bound;
    for (std::size_t t = 0; t < len; ++t)
      valid[t] = ((gt[t] > Scalar(0)) & (gt[t] < bound)) ? 1.0 : 0.0;
  }
  for (std::size_t t = 0; t < len; ++t)
    error[t] = std::fabs(static_cast<double>(pred[t]) - static_cast<double>(gt[t]));
}

/// A tile of pixels for the tile kernels, of one of two kinds:
/// - dense (first = its first index): a chunk of consecutive pixels, at least half of them valid,
///   weight 1 for the valid ones and 0 for the others (they add exact zeros everywhere);
/// - compacted (first = none, index = theirs): valid pixels gathered from sparser chunks.
/// Compaction may run past tile_size by less than one chunk, hence the capacity 2·tile_size.
struct pixel_tile {
  static constexpr std::size_t none = static_cast<std::size_t>(-1);
  std::size_t first = none;
  std::size_t index[2 * tile_size];
  double weight[2 * tile_size];  ///< 1 or 0
  double error[2 * tile_size];
  double log_sigma[2 * tile_size];
  double sigma[tile_size];
  double inv_sigma[tile_size];
  double inlier[tile_size];  ///< 1 or 0 (0 where weight is 0)
};

/// Adds the chunk [start, start + len) (len ≤ tile_size) to `tile`, which holds `count`
/// (< tile_size) compacted pixels: as a dense tile when the tile is empty and at least half of
/// the chunk is valid, else by compaction. The chunk is written straight behind the compacted
/// pixels and compacted in place (the write position never passes the read position).
struct gather_kernel {
  template <std::size_t Bytes, class Scalar>
  SEDLOSS_ALWAYS_INLINE static void run(const pixel_inputs<Scalar>& in, std::size_t start,
                                        std::size_t len, pixel_tile& tile, std::size_t& count) {
    const std::size_t c0 = count;
    double* valid = tile.weight + c0;  // not restrict: the compaction below rewrites them
    double* error = tile.error + c0;
    double* log_sigma = tile.log_sigma + c0;
    valid_errors(in, start, len, valid, error);
    if (in.log_sigma != nullptr) {
      const Scalar* __restrict s = in.log_sigma + start;
      for (std::size_t t = 0; t < len; ++t) log_sigma[t] = static_cast<double>(s[t]);
    } else {
      for (std::size_t t = 0; t < len; ++t) log_sigma[t] = 0.0;
    }
    const double valid_count = sum_by_lanes(valid, len);
    if (c0 == 0 && 2.0 * valid_count >= static_cast<double>(len)) {
      tile.first = start;
      count = len;
      return;
    }
    tile.first = pixel_tile::none;
    std::size_t c = c0;
    for (std::size_t t = 0; t < len; ++t) {  // branch-free compaction, c ≤ c0 + t
      const double keep = tile.weight[c0 + t], e = tile.error[c0 + t];
      const double s = tile.log_sigma[c0 + t];
      tile.index[c] = start + t;
      tile.weight[c] = 1.0;
      tile.error[c] = e;
      tile.log_sigma[c] = s;
      c += keep != 0.0 ? 1 : 0;
    }
    count = c;
  }
};

}  // namespace sedloss::detail
