#pragma once
/// \file resampling.hpp
/// The resampling of the SceneFlow protocol (reference `datasets/sceneflow_dataset.py` at
/// zoom 0.5): images by PIL's antialiased bilinear filter (torchvision's Resize), disparities
/// by scipy.ndimage.zoom's cubic B-spline.

#include "image.hpp"

namespace sednet {

/// Antialiased bilinear resize (triangle filter whose support widens with the downscale
/// factor, as PIL's Image.resize(BILINEAR)); any channel count.
float_image resize_bilinear(const float_image& image, int width, int height);

/// Cubic B-spline zoom of a one-channel image (as scipy.ndimage.zoom(order=3), mirror boundary
/// for the spline coefficients, output size round(size·zoom), corner-aligned sampling
/// x_in = x_out·(W_in − 1)/(W_out − 1)).
float_image zoom_cubic_spline(const float_image& image, double zoom);

}  // namespace sednet
