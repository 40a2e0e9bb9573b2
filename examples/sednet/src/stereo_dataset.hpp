#pragma once
/// \file stereo_dataset.hpp
/// The stereo datasets of the trainer (reference `datasets/*_dataset.py`): synthetic pairs, or
/// the samples of a split file. Torch-free: samples are plain float buffers.
///
/// The file datasets differ in their ground-truth format and default zoom:
///  - SceneFlow: PFM disparity; at `zoom` ≠ 1 (0.5 in the published protocol) images are
///    resized by an antialiased bilinear filter and the disparity by a cubic B-spline and
///    multiplied by `zoom` (resampling.hpp). Training crops are taken at full resolution, of
///    size crop/zoom, then zoomed.
///  - KITTI 2012/2015, DrivingStereo: 16-bit PNG, disparity = value/256, 0 = no ground truth.
///  - Virtual KITTI 2: 16-bit PNG depth in cm → disparity = f·B/depth (f = 725.0087 px,
///    B = 53.2725 cm), depth 0 → invalid.
/// For all of them:
///  - Training: one random crop per sample (crop_w × crop_h). Test: the whole image, padded at
///    the top and on the right with zeros (after normalisation, as the reference pads KITTI)
///    to a multiple of 16; the pads are recorded so outputs can be cropped back.
///  - Images are RGB in [0, 1], normalised with the ImageNet mean and std (image.hpp), CHW.

#include <cstdint>
#include <string>
#include <vector>

#include "image.hpp"
#include "split_file.hpp"
#include "synthetic.hpp"

namespace sednet {

/// The datasets `--dataset` accepts.
enum class dataset_kind { synthetic, sceneflow, kitti, vkitti2, drivingstereo };

/// Parses "synthetic", "sceneflow", "kitti" (also "kitti12", "kitti15", "kitti2012",
/// "kitti2015"), "vkitti2" (also "vkitti"), "drivingstereo" (also "ds").
/// \throws sedloss::invalid_argument listing the accepted names.
dataset_kind parse_dataset_kind(const std::string& name);

/// The resize factor to use: `zoom` when > 0, else the dataset's default (0.5 for SceneFlow, as
/// the reference trains it; 1 for the others).
double default_zoom(const std::string& dataset, double zoom);

/// Reads a ground-truth disparity file of the given dataset (PFM for SceneFlow, KITTI PNG for
/// KITTI/DrivingStereo, VK2 depth PNG for vkitti2), 0 = invalid.
float_image read_ground_truth(dataset_kind kind, const std::string& path);

/// One preprocessed sample. Images normalised, CHW (3·H·W); disparity H·W (0 = invalid, empty
/// when the sample has no ground truth).
struct stereo_sample {
  int width = 0;
  int height = 0;
  std::vector<float> left, right, disparity;
  int top_pad = 0;    ///< rows added at the top (test mode)
  int right_pad = 0;  ///< columns added on the right (test mode)
  std::string name;   ///< left image path or "synthetic/<index>"
};

/// What a dataset needs to know to produce samples.
struct dataset_options {
  dataset_kind kind = dataset_kind::synthetic;
  std::string datapath;   ///< data root for split files
  std::string list_file;  ///< split file (file datasets)
  bool training = true;   ///< random crops (true) or whole padded images (false)
  int crop_w = 256;       ///< training crop, in network-input pixels (after zoom)
  int crop_h = 128;
  double zoom = 1.0;      ///< resize factor (SceneFlow protocol: 0.5)
  int pad_multiple = 16;  ///< test images are padded to a multiple of this
  // synthetic
  synthetic_options synthetic;  ///< image size = crop size in training; as given in test
  std::int64_t synthetic_count = 1000;
  std::uint64_t synthetic_seed = 0;  ///< selects the stream (train and test use different ones)
};

/// A dataset: random access, thread-safe `get` (no shared mutable state).
class stereo_dataset {
 public:
  /// \throws sedloss::invalid_argument / sedloss::io_error for bad options or split files.
  explicit stereo_dataset(dataset_options options);
  std::int64_t size() const;
  /// Sample `index`; `crop_seed` drives the random crop (training only).
  stereo_sample get(std::int64_t index, std::uint64_t crop_seed) const;
  const dataset_options& options() const { return options_; }

 private:
  dataset_options options_;
  std::vector<split_entry> entries_;
};

}  // namespace sednet
