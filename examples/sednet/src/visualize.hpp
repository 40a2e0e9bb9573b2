#pragma once
/// \file visualize.hpp
/// File outputs of `sednet infer` (torch-free): NPY arrays and colour-mapped PNGs, written through
/// sedloss::io (formats.hpp, colormap.hpp). Test-set images go through sedloss-eval's
/// write_image_maps.

#include <string>
#include <vector>

namespace sednet {

/// float32 array of shape height × width.
void write_npy_image(const std::string& path, const std::vector<float>& data, int width,
                     int height);

/// Disparity colour map over [0, max_disp].
void write_disparity_png(const std::string& path, const std::vector<float>& disparity, int width,
                         int height, double max_disp);

/// Uncertainty colour map of σ = exp(log σ).
void write_uncertainty_png(const std::string& path, const std::vector<float>& log_sigma, int width,
                           int height);

/// The same colour map for a confidence c in (0, 1), showing 1 − c over [0, 1]: bright = doubtful,
/// as in the σ maps.
void write_confidence_png(const std::string& path, const std::vector<float>& confidence, int width,
                          int height);

}  // namespace sednet
