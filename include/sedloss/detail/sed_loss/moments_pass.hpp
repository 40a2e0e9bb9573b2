#pragma once
/// \file moments_pass.hpp
/// Pass 1 of sed_loss_scale: the valid count and the moments μ and b of the errors, in one
/// sweep of memory per block, and the checks of the inputs (finite, errors within the limit).

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/config.hpp"
#include "sedloss/detail/dispatch.hpp"
#include "sedloss/detail/fused_kernels.hpp"
#include "sedloss/detail/sed_loss/pixels.hpp"
#include "sedloss/detail/vector_math.hpp"
#include "sedloss/error.hpp"
#include "sedloss/losses/moments.hpp"
#include "sedloss/losses/reducer.hpp"

namespace sedloss::detail {

/// Largest error |pred − gt| of a valid pixel that the moments accept (2^64): beyond it Σε and
/// Σ(ε − μ)² could overflow double (sed_loss_max_error, docs/limits.md).
inline constexpr double moments_max_error = 0x1p64;

/// Σ(x − K)² of a group from its Σ(x − c)² and Σ(x − c) about any c, shift = c − K:
///   Σ(x − K)² = Σ(x − c)² + 2(c − K)·Σ(x − c) + n (c − K)²,
/// exact for any c, so the rounding of c cancels (the middle term, ≈ 0, carries it).
inline double shifted_squares(double squares, double deviation, double count,
                              double shift) noexcept {
  return squares + 2.0 * shift * deviation + count * shift * shift;
}

/// Pass 1 over one block: the valid pixels' count n, Σε and, about a reference K (the mean of
/// the block's first tile with a valid pixel), Σ(ε − K) and Σ(ε − K)²; Σ s over the valid
/// pixels (where log σ is used); and whether every pred, gt (and log σ) is finite.
struct block_moments {
  double count = 0.0, sum = 0.0, reference = 0.0, shifted_sum = 0.0, shifted_squares = 0.0;
  double log_sigma_sum = 0.0;
  bool finite = true;
};

/// block_moments of [begin, end), in one sweep of memory: each tile's squares are summed about
/// the tile's own mean μ_t (a second loop, over the tile in L1) and moved to K exactly
/// (shifted_squares).
struct error_moments_kernel {
  template <std::size_t Bytes, class Scalar>
  SEDLOSS_ALWAYS_INLINE static void run(const pixel_inputs<Scalar>& in, std::size_t begin,
                                        std::size_t end, block_moments& out) {
    constexpr std::size_t N = tile_size;
    double valid[N], error[N], term[N], square[N], log_sigma[N];
    bool finite = true, referenced = false;
    for (std::size_t start = begin; start < end; start += N) {
      const std::size_t len = std::min(N, end - start);
      finite = finite && all_finite(in.pred, start, start + len) &&
               all_finite(in.gt, start, start + len) &&
               (in.log_sigma == nullptr || all_finite(in.log_sigma, start, start + len));
      valid_errors(in, start, len, valid, error);
      const double count = sum_by_lanes(valid, len);
      if (count == 0.0) continue;
      if (in.log_sigma != nullptr) {  // non-finite values throw later
        for (std::size_t t = 0; t < len; ++t)
          log_sigma[t] = valid[t] * static_cast<double>(in.log_sigma[start + t]);
        out.log_sigma_sum += sum_by_lanes(log_sigma, len);
      }
      for (std::size_t t = 0; t < len; ++t) term[t] = valid[t] * error[t];
      const double sum = sum_by_lanes(term, len), tile_mean = sum / count;
      for (std::size_t t = 0; t < len; ++t) {  // non-finite inputs throw later
        term[t] = valid[t] * (error[t] - tile_mean);
        square[t] = term[t] * term[t];
      }
      const double deviation = sum_by_lanes(term, len), squares = sum_by_lanes(square, len);
      if (!referenced) out.reference = tile_mean;
      referenced = true;
      const double shift = tile_mean - out.reference;
      out.count += count;
      out.sum += sum;
      out.shifted_sum += deviation + count * shift;
      out.shifted_squares += shifted_squares(squares, deviation, count, shift);
    }
    out.finite = finite;
  }
};

/// The first valid pixel of [begin, end) whose error |pred − gt| is not ≤ limit (end if none).
template <class Scalar>
std::size_t first_large_error(const pixel_inputs<Scalar>& in, std::size_t begin, std::size_t end,
                              double limit) noexcept {
  double valid[tile_size], error[tile_size];
  for (std::size_t start = begin; start < end; start += tile_size) {
    const std::size_t len = std::min(tile_size, end - start);
    valid_errors(in, start, len, valid, error);
    for (std::size_t t = 0; t < len; ++t)
      if (valid[t] != 0.0 && !(error[t] <= limit)) return start + t;
  }
  return end;
}

/// What every pass reads: the pixels, their blocks, the thread count and the optional reducer.
template <class Scalar>
struct pass_inputs {
  pixel_inputs<Scalar> pixels;
  block_partition blocks;
  int threads = 0;                          ///< 0 = OpenMP default (for_each_block)
  const reducer* reduce = nullptr;          ///< optional cross-process sum
  const char* function = "sed_loss_scale";  ///< the public function, for the messages
  /// data[k] = Σ over processes data[k], k < count (nothing without a reducer).
  void all_reduce(double* data, std::size_t count) const {
    if (reduce != nullptr) reduce->all_reduce_sum(data, count);
  }
};

/// The reduced result of pass 1: the valid count as summed over blocks and processes, the
/// moments (mean and std are 0 when no pixel is valid) and the mean of log σ over the valid
/// pixels (0 without log σ).
struct error_moments_result {
  double count = 0.0;
  moments stats;
  double mean_log_sigma = 0.0;
};

/// \throws invalid_argument at the first non-finite pred, gt or log σ (where used) of the first
/// block that holds one (searched only there).
template <class Scalar>
void check_finite_inputs(const pass_inputs<Scalar>& in, const std::vector<block_moments>& blocks) {
  const Scalar* arrays[3] = {in.pixels.pred, in.pixels.gt, in.pixels.log_sigma};
  const char* names[3] = {"pred", "gt", "log_sigma"};
  const std::size_t used = in.pixels.log_sigma != nullptr ? 3 : 2;
  for (std::size_t b = 0; b < in.blocks.count; ++b) {
    if (blocks[b].finite) continue;
    for (std::size_t a = 0; a < used; ++a) {
      const std::size_t bad = first_non_finite(arrays[a], in.blocks.begin(b), in.blocks.end(b));
      SEDLOSS_CHECK(bad == in.blocks.end(b), in.function << ": argument '" << names[a]
                                                         << "' is not finite at index " << bad);
    }
  }
}

/// \throws invalid_argument at the first valid pixel whose error exceeds max_error. Errors are
/// ≥ 0: a block whose Σε is within the limit holds no error beyond it.
template <class Scalar>
void check_error_limit(const pass_inputs<Scalar>& in, const std::vector<block_moments>& blocks,
                       double max_error) {
  for (std::size_t b = 0; b < in.blocks.count; ++b) {
    if (blocks[b].sum <= max_error) continue;
    const std::size_t bad =
        first_large_error(in.pixels, in.blocks.begin(b), in.blocks.end(b), max_error);
    SEDLOSS_CHECK(bad == in.blocks.end(b),
                  in.function << ": argument 'pred' is " << in.pixels.pred[bad] << " at index "
                              << bad << " where 'gt' is " << in.pixels.gt[bad]
                              << ": the error |pred - gt| exceeds the limit " << max_error
                              << " of the moments (docs/limits.md)");
  }
}

/// Pass 1: per block the count, Σε, Σ s and the squares about a reference (block_moments), the
/// checks of the inputs, then μ = Σε / n and b = √(Σ(ε − μ)² / (n − 1)) (0 for n < 2), the
/// blocks' squares moved from their references to μ (shifted_squares) in block order.
/// \throws invalid_argument on non-finite inputs or an error above max_error.
template <class Scalar>
error_moments_result error_moments_pass(const pass_inputs<Scalar>& in, double max_error) {
  const block_partition& blocks = in.blocks;
  std::vector<block_moments> block_stats(blocks.count);
  for_each_block(
      blocks, in.threads, [] { return 0; },
      [&](std::size_t b, int) {
        dispatch<error_moments_kernel>(in.pixels, blocks.begin(b), blocks.end(b), block_stats[b]);
      });
  check_finite_inputs(in, block_stats);
  check_error_limit(in, block_stats, max_error);
  double totals[3] = {0.0, 0.0, 0.0};
  for (const block_moments& s : block_stats) {
    totals[0] += s.count;
    totals[1] += s.sum;
    totals[2] += s.log_sigma_sum;
  }
  in.all_reduce(totals, 3);

  error_moments_result out;
  out.count = totals[0];
  out.stats.count = static_cast<std::size_t>(out.count);
  if (out.stats.count == 0) return out;
  const double mean = totals[1] / out.count;
  out.mean_log_sigma = totals[2] / out.count;
  double squares = 0.0;
  for (const block_moments& s : block_stats)
    if (s.count > 0.0)
      squares += shifted_squares(s.shifted_squares, s.shifted_sum, s.count, s.reference - mean);
  in.all_reduce(&squares, 1);
  out.stats.mean = mean;
  out.stats.std = out.stats.count >= 2 ? std::sqrt(squares / (out.count - 1.0)) : 0.0;
  return out;
}

}  // namespace sedloss::detail
