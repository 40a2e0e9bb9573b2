#pragma once
/// \file visualize.hpp
/// File outputs of `sednet infer` and `eval --save_test` (torch-free): NPY / PFM arrays, KITTI
/// 16-bit PNGs and colour-mapped PNGs with a colour bar, written through sedloss::io
/// (formats.hpp, colormap.hpp). Test-set images go through sedloss-eval's write_image_maps.

#include <string>
#include <vector>

namespace sednet {

/// Rows the colour bar adds below a colour-mapped image: a gradient strip and, where the image
/// is wide enough, the values at its two ends.
constexpr int colour_bar_height = 30;

/// float32 array of shape height × width.
void write_npy_image(const std::string& path, const std::vector<float>& data, int width,
                     int height);

/// float32 PFM (little-endian, bottom row first, as the format stores it).
void write_pfm_image(const std::string& path, const std::vector<float>& data, int width,
                     int height);

/// KITTI 16-bit PNG: round(d·256), 0 = no value (d ≤ 0 or not finite).
void write_kitti_png(const std::string& path, const std::vector<float>& disparity, int width,
                     int height);

/// The values at the q-quantiles (q in [0, 1]) of the finite values of `data` (0 when none).
std::vector<double> quantiles(const std::vector<float>& data, const std::vector<double>& q);

/// Disparity colour map over [0, max_disp], with its colour bar.
void write_disparity_png(const std::string& path, const std::vector<float>& disparity, int width,
                         int height, double max_disp);

/// σ = exp(log σ) on the inferno ramp, on a log scale between its 1st and 99th percentile (so
/// the structure shows whatever the range), with a colour bar labelled in σ.
void write_uncertainty_png(const std::string& path, const std::vector<float>& log_sigma, int width,
                           int height);

/// A confidence c in (0, 1), shown as 1 − c (bright = doubtful, as in the σ maps) between its
/// 1st and 99th percentile, with a colour bar labelled in 1 − c.
void write_confidence_png(const std::string& path, const std::vector<float>& confidence, int width,
                          int height);

}  // namespace sednet
