#pragma once
/// \file tiles.hpp
/// The loop of passes 2 and 3 over the tiles of a block, with each tile's likelihood computed
/// before the pass's own work on it, and the per-thread workspace it runs in.

#include <algorithm>
#include <cstddef>
#include <cstdint>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/fused_kernels.hpp"
#include "sedloss/detail/sed_loss/moments_pass.hpp"
#include "sedloss/detail/sed_loss/pixels.hpp"
#include "sedloss/detail/sed_loss/tile_kernels.hpp"
#include "sedloss/detail/tabulated_histogram.hpp"
#include "sedloss/detail/vector_math.hpp"
#include "sedloss/losses/inliers.hpp"
#include "sedloss/losses/nll.hpp"

namespace sedloss::detail {

/// What tile_likelihood_kernel needs besides the tile: the likelihood term and the inlier rule
/// on the moments μ and b.
struct likelihood_settings {
  bool smooth_l1 = false;
  bool has_sigma = true;
  likelihood kind = likelihood::laplace;
  inlier_options inliers;
  double mean = 0.0;
  double std = 0.0;
};

/// Scratch of one thread in passes 2 and 3: the histogram kernels', the stencils', the tile and
/// its per-pixel values.
template <class K>
struct pass_workspace {
  tile_workspace<K> tile;
  stencil_workspace stencil;
  std::int64_t* deposit_slot;  ///< this thread's deposits (pass 2, tabulated)
  pixel_tile values;
  double value[tile_size], d_error[tile_size], d_log_sigma[tile_size], grad_error[tile_size],
      grad_sigma[tile_size];

  static pass_workspace make(std::size_t m) {
    return pass_workspace{tile_workspace<K>(m), {}, nullptr, {}, {}, {}, {}, {}, {}};
  }
};

/// The tiles of block b (see pixel_tile) with their ε, s, σ, 1/σ, inlier flags and ℓ:
/// tile(cnt) is called for each, cnt ≤ tile_size, and compacted(start, len) for each chunk of
/// pixels that went into compacted tiles (only its valid pixels will be seen).
template <class Scalar, class K, class Tile, class Compacted>
void for_each_tile(const pass_inputs<Scalar>& in, const likelihood_settings& settings,
                   std::size_t b, pass_workspace<K>& ws, Tile&& tile, Compacted&& compacted) {
  constexpr std::size_t N = tile_size;
  constexpr std::size_t none = pixel_tile::none;
  pixel_tile& tv = ws.values;
  auto flush = [&](std::size_t cnt) {
    dispatch<tile_likelihood_kernel>(tv, cnt, settings.smooth_l1, settings.has_sigma, settings.kind,
                                     settings.inliers, settings.mean, settings.std, ws.value,
                                     ws.d_error, ws.d_log_sigma);
    tile(cnt);
  };
  const std::size_t begin = in.blocks.begin(b), end = in.blocks.end(b);
  std::size_t cnt = 0;
  for (std::size_t start = begin; start < end; start += N) {
    const std::size_t len = std::min(N, end - start);
    dispatch<gather_kernel>(in.pixels, start, len, tv, cnt);
    if (tv.first != none) {  // a dense tile
      flush(cnt);
      cnt = 0;
      continue;
    }
    compacted(start, len);
    if (cnt < N) continue;
    flush(N);
    cnt -= N;  // move the overflow of a compaction to the front
    std::copy(tv.index + N, tv.index + N + cnt, tv.index);
    std::copy(tv.error + N, tv.error + N + cnt, tv.error);
    std::copy(tv.log_sigma + N, tv.log_sigma + N + cnt, tv.log_sigma);
  }
  if (cnt > 0) flush(cnt);
}

}  // namespace sedloss::detail
