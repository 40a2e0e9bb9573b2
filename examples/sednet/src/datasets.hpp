#pragma once
/// \file datasets.hpp
/// Stereo datasets of the SEDNet trainer and a deterministic multi-threaded batch loader.
/// Torch-free: samples are plain float buffers; train.cpp turns batches into tensors.
///
/// File datasets are described by split files, one sample per line, `left right [disparity]`,
/// paths relative to a data root (`--datapath`), as the reference trainer's `filenames/*.txt`.
/// Preprocessing follows the reference (`datasets/*_dataset.py`):
///  - SceneFlow: PFM disparity; at `zoom` ≠ 1 (0.5 in the published protocol) images are
///    resized by an antialiased bilinear filter (PIL's, which torchvision's Resize uses) and the
///    disparity is resampled by a cubic B-spline (scipy.ndimage.zoom, order 3) and multiplied by
///    `zoom`. Training crops are taken at full resolution, of size crop/zoom, then zoomed.
///  - KITTI 2012/2015, DrivingStereo: 16-bit PNG, disparity = value/256, 0 = no ground truth.
///  - Virtual KITTI 2: 16-bit PNG depth in cm → disparity = f·B/depth (f = 725.0087 px,
///    B = 53.2725 cm), depth 0 → invalid.
///  - Training: one random crop per sample (crop_w × crop_h). Test: the whole image, padded at
///    the top and on the right with zeros (after normalisation, as the reference pads KITTI)
///    to a multiple of 16; the pads are recorded so outputs can be cropped back.
///  - Images are RGB in [0, 1], normalised with the ImageNet mean (0.485, 0.456, 0.406) and
///    std (0.229, 0.224, 0.225), stored CHW.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "synthetic.hpp"

namespace sednet {

/// A float image, row-major height × width × channels (HWC).
struct float_image {
  int width = 0;
  int height = 0;
  int channels = 0;
  std::vector<float> data;
  float& at(int y, int x, int c = 0) {
    return data[(static_cast<std::size_t>(y) * width + x) * channels + c];
  }
  float at(int y, int x, int c = 0) const {
    return data[(static_cast<std::size_t>(y) * width + x) * channels + c];
  }
};

/// One line of a split file: paths as written (relative to the data root).
struct split_entry {
  std::string left, right, disparity;  ///< disparity empty when the line has two fields
};

/// Reads a split file. Blank lines and lines starting with '#' are skipped.
/// \throws sedloss::io_error if the file cannot be read;
///         sedloss::invalid_argument naming the file and line for a line with other than 2 or 3
///         fields, or when some lines have ground truth and others not.
std::vector<split_entry> read_split_file(const std::string& path);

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

/// Reads an 8-bit image file as RGB floats in [0, 1] (grey is replicated, alpha dropped).
float_image read_rgb(const std::string& path);

/// Antialiased bilinear resize (triangle filter whose support widens with the downscale
/// factor, as PIL's Image.resize(BILINEAR)); any channel count.
float_image resize_bilinear(const float_image& image, int width, int height);

/// Cubic B-spline zoom of a one-channel image (as scipy.ndimage.zoom(order=3), mirror boundary
/// for the spline coefficients, output size round(size·zoom), corner-aligned sampling
/// x_in = x_out·(W_in − 1)/(W_out − 1)).
float_image zoom_cubic_spline(const float_image& image, double zoom);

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

/// Turns an RGB [0,1] HWC image into ImageNet-normalised CHW floats.
std::vector<float> normalise_imagenet(const float_image& rgb);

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
  synthetic_options synthetic;     ///< image size = crop size in training; as given in test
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

/// A batch of equally sized samples, stacked: left/right B·3·H·W, disparity B·H·W.
struct stereo_batch {
  int batch = 0, height = 0, width = 0;
  std::vector<float> left, right, disparity;
  bool has_disparity = false;
  std::vector<stereo_sample> samples;  ///< metadata (pads, names) with the buffers moved out
};

/// Which samples a rank takes: the epoch's permutation (seeded by seed and epoch, identity
/// when not shuffling) cut into global batches of batch_size·world_size; rank r takes slice r
/// of each global batch. Hence one process with batch B·W sees the same samples, in the same
/// order, as W processes with batch B each (the distributed sampler). Incomplete global
/// batches are dropped when drop_last, else the last one is shortened (test).
struct sampler_options {
  std::uint64_t seed = 0;
  bool shuffle = true;
  bool drop_last = true;
  int batch_size = 1;  ///< per rank
  int world_size = 1;
  int rank = 0;
};

/// Steps per epoch for a dataset of `size` samples.
std::int64_t steps_per_epoch(std::int64_t size, const sampler_options& options);

/// Indices of the samples of (epoch, step) for this rank.
std::vector<std::int64_t> batch_indices(std::int64_t size, const sampler_options& options,
                                        std::int64_t epoch, std::int64_t step);

/// Crop seed of a sample: a function of (seed, epoch, position in the epoch) only, so the
/// data are the same for any worker count and after resuming.
std::uint64_t sample_seed(std::uint64_t seed, std::int64_t epoch, std::int64_t position);

/// Loads the batches of one epoch with `workers` background threads (0 = in the caller),
/// `prefetch` batches ahead; output identical for any worker count.
class batch_loader {
 public:
  batch_loader(const stereo_dataset& dataset, sampler_options sampler, int workers, int prefetch = 2);
  ~batch_loader();
  batch_loader(const batch_loader&) = delete;
  batch_loader& operator=(const batch_loader&) = delete;
  /// Starts (or restarts) an epoch at batch `first_step`.
  void start_epoch(std::int64_t epoch, std::int64_t first_step = 0);
  /// Next batch of the epoch; false when the epoch is exhausted. Rethrows a worker's exception.
  bool next(stereo_batch& out);
  std::int64_t steps() const;

 private:
  struct state;
  std::unique_ptr<state> state_;
};

/// Builds the batch of the given indices (in the caller's thread).
stereo_batch load_batch(const stereo_dataset& dataset, const std::vector<std::int64_t>& indices,
                        std::uint64_t seed, std::int64_t epoch, std::int64_t first_position);

}  // namespace sednet
