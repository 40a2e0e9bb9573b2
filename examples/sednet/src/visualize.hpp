#pragma once
/// \file visualize.hpp
/// File outputs of the trainer (torch-free): NPY arrays and colour-mapped PNGs, written through
/// sedloss::io (io/npy, io/png, io/colormap).

#include <string>
#include <vector>

namespace sednet {

/// float32 array of shape height × width.
void write_npy_image(const std::string& path, const std::vector<float>& data, int width, int height);

/// Disparity colour map over [0, max_disp].
void write_disparity_png(const std::string& path, const std::vector<float>& disparity, int width,
                         int height, double max_disp);

/// KITTI error colour map of |pred − gt| (pixels without ground truth black).
void write_error_png(const std::string& path, const std::vector<float>& disparity,
                     const std::vector<float>& gt, int width, int height);

/// Uncertainty colour map of σ = exp(log σ).
void write_uncertainty_png(const std::string& path, const std::vector<float>& log_sigma, int width,
                           int height);

/// 8-bit RGB PNG of an ImageNet-normalised CHW image (undoes the normalisation).
void write_input_png(const std::string& path, const std::vector<float>& chw, int width, int height);

}  // namespace sednet
