#include "stereo_dataset.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <random>
#include <sedloss/error.hpp>
#include <sedloss/io/formats.hpp>
#include <utility>

#include "resampling.hpp"

namespace sednet {
namespace {

std::string join_path(const std::string& root, const std::string& relative) {
  if (root.empty() || (!relative.empty() && relative.front() == '/')) return relative;
  return root.back() == '/' ? root + relative : root + "/" + relative;
}

int round_up(int value, int multiple) { return (value + multiple - 1) / multiple * multiple; }

float_image crop(const float_image& image, int x0, int y0, int width, int height) {
  float_image out{width, height, image.channels, {}};
  out.data.resize(static_cast<std::size_t>(width) * height * image.channels);
  for (int y = 0; y < height; ++y) {
    const float* src =
        &image.data[(static_cast<std::size_t>(y0 + y) * image.width + x0) * image.channels];
    std::copy(src, src + static_cast<std::size_t>(width) * image.channels,
              &out.data[static_cast<std::size_t>(y) * width * image.channels]);
  }
  return out;
}

/// CHW buffer padded with `top` zero rows above and `right` zero columns on the right.
std::vector<float> pad_chw(const std::vector<float>& chw, int channels, int height, int width,
                           int top, int right) {
  const int h2 = height + top, w2 = width + right;
  std::vector<float> out(static_cast<std::size_t>(channels) * h2 * w2, 0.0f);
  for (int c = 0; c < channels; ++c)
    for (int y = 0; y < height; ++y)
      std::copy_n(&chw[(static_cast<std::size_t>(c) * height + y) * width], width,
                  &out[(static_cast<std::size_t>(c) * h2 + y + top) * w2]);
  return out;
}

}  // namespace

double default_zoom(const std::string& dataset, double zoom) {
  if (zoom > 0) return zoom;
  return parse_dataset_kind(dataset) == dataset_kind::sceneflow ? 0.5 : 1.0;
}

dataset_kind parse_dataset_kind(const std::string& name) {
  if (name == "synthetic") return dataset_kind::synthetic;
  if (name == "sceneflow") return dataset_kind::sceneflow;
  if (name == "kitti" || name == "kitti12" || name == "kitti15" || name == "kitti2012" ||
      name == "kitti2015")
    return dataset_kind::kitti;
  if (name == "vkitti2" || name == "vkitti") return dataset_kind::vkitti2;
  if (name == "drivingstereo" || name == "ds") return dataset_kind::drivingstereo;
  SEDLOSS_CHECK(false, "dataset: unknown name '"
                           << name
                           << "', expected synthetic, sceneflow, kitti, vkitti2 or drivingstereo");
  return dataset_kind::synthetic;
}

float_image read_ground_truth(dataset_kind kind, const std::string& path) {
  sedloss::io::image<float> gt;
  switch (kind) {
    case dataset_kind::sceneflow:
      gt = sedloss::io::read_pfm(path);
      break;
    case dataset_kind::kitti:
    case dataset_kind::drivingstereo:
      gt = sedloss::io::read_kitti_disparity(path);
      break;
    case dataset_kind::vkitti2:
      gt = sedloss::io::read_vkitti2_disparity(path);
      break;
    case dataset_kind::synthetic:
      SEDLOSS_CHECK(false, "read_ground_truth: the synthetic dataset has no files");
  }
  SEDLOSS_CHECK(gt.channels == 1, "read_ground_truth: '" << path << "' has " << gt.channels
                                                         << " channels, expected 1");
  float_image out{static_cast<int>(gt.width), static_cast<int>(gt.height), 1, {}};
  out.data.assign(gt.data.begin(), gt.data.end());
  // Non-finite values (occasional in PFM files) are treated as "no ground truth".
  for (auto& v : out.data)
    if (!std::isfinite(v)) v = 0.0f;
  return out;
}

stereo_dataset::stereo_dataset(dataset_options options) : options_(std::move(options)) {
  SEDLOSS_CHECK(options_.zoom > 0, "dataset: zoom = " << options_.zoom << " must be > 0");
  SEDLOSS_CHECK(options_.pad_multiple > 0, "dataset: pad_multiple must be > 0");
  if (options_.training)
    SEDLOSS_CHECK(
        options_.crop_w > 0 && options_.crop_h > 0,
        "dataset: crop " << options_.crop_w << "x" << options_.crop_h << " must be positive");
  if (options_.kind == dataset_kind::synthetic) {
    SEDLOSS_CHECK(options_.synthetic_count > 0,
                  "dataset: synthetic_count = " << options_.synthetic_count << " must be > 0");
    return;
  }
  SEDLOSS_CHECK(!options_.list_file.empty(),
                "dataset: a split file (--trainlist/--testlist) is required");
  entries_ = read_split_file(options_.list_file);
  if (options_.training)
    SEDLOSS_CHECK(!entries_.front().disparity.empty(),
                  "dataset: training split '" << options_.list_file << "' has no disparity column");
}

std::int64_t stereo_dataset::size() const {
  return options_.kind == dataset_kind::synthetic ? options_.synthetic_count
                                                  : static_cast<std::int64_t>(entries_.size());
}

namespace {

/// A pair before normalisation: RGB [0, 1] images and the disparity (empty without ground
/// truth), at network-input resolution.
struct loaded_pair {
  float_image left, right, disparity;
  std::string name;
};

/// Synthetic: pair `index` of the stream, at the crop size in training, else as configured.
loaded_pair load_synthetic(const dataset_options& o, std::int64_t index) {
  synthetic_options so = o.synthetic;
  if (o.training) {
    so.width = o.crop_w;
    so.height = o.crop_h;
  }
  const synthetic_pair p =
      make_synthetic_pair(so, o.synthetic_seed, static_cast<std::uint64_t>(index));
  return {{p.width, p.height, 3, p.left},
          {p.width, p.height, 3, p.right},
          {p.width, p.height, 1, p.disparity},
          "synthetic/" + std::to_string(index)};
}

/// SceneFlow, KITTI, Virtual KITTI 2, DrivingStereo: the files of a split-file line, their
/// ground truth in the dataset's format; in training a random crop, then the zoom.
loaded_pair load_files(const dataset_options& o, const split_entry& e, std::uint64_t crop_seed) {
  loaded_pair pair;
  float_image& left = pair.left;
  float_image& right = pair.right;
  float_image& disparity = pair.disparity;
  left = read_rgb(join_path(o.datapath, e.left));
  right = read_rgb(join_path(o.datapath, e.right));
  SEDLOSS_CHECK(left.width == right.width && left.height == right.height,
                "dataset: '" << e.left << "' is " << left.width << "x" << left.height << " but '"
                             << e.right << "' is " << right.width << "x" << right.height);
  if (!e.disparity.empty()) {
    disparity = read_ground_truth(o.kind, join_path(o.datapath, e.disparity));
    SEDLOSS_CHECK(disparity.width == left.width && disparity.height == left.height,
                  "dataset: ground truth '" << e.disparity << "' is " << disparity.width << "x"
                                            << disparity.height << ", image is " << left.width
                                            << "x" << left.height);
  }
  pair.name = e.left;
  if (o.training) {
    // Crop at full resolution (crop / zoom pixels), then zoom: the reference order.
    const int cw = static_cast<int>(std::lround(o.crop_w / o.zoom));
    const int ch = static_cast<int>(std::lround(o.crop_h / o.zoom));
    SEDLOSS_CHECK(cw <= left.width && ch <= left.height,
                  "dataset: crop " << cw << "x" << ch << " is larger than '" << e.left << "' ("
                                   << left.width << "x" << left.height << ")");
    std::mt19937_64 rng(crop_seed);
    const int x0 =
        static_cast<int>((rng() >> 11) % static_cast<std::uint64_t>(left.width - cw + 1));
    const int y0 =
        static_cast<int>((rng() >> 11) % static_cast<std::uint64_t>(left.height - ch + 1));
    left = crop(left, x0, y0, cw, ch);
    right = crop(right, x0, y0, cw, ch);
    disparity = crop(disparity, x0, y0, cw, ch);
  }
  if (o.zoom != 1.0) {
    const int w2 = o.training ? o.crop_w : static_cast<int>(left.width * o.zoom);
    const int h2 = o.training ? o.crop_h : static_cast<int>(left.height * o.zoom);
    left = resize_bilinear(left, w2, h2);
    right = resize_bilinear(right, w2, h2);
    if (!disparity.data.empty()) {
      disparity = zoom_cubic_spline(disparity, o.zoom);
      // round(size·zoom) may differ from int(size·zoom) by one pixel: crop to the images
      if (disparity.width != w2 || disparity.height != h2) {
        float_image fitted{w2, h2, 1, std::vector<float>(static_cast<std::size_t>(w2) * h2, 0.0f)};
        for (int y = 0; y < std::min(h2, disparity.height); ++y)
          for (int x = 0; x < std::min(w2, disparity.width); ++x)
            fitted.at(y, x) = disparity.at(y, x);
        disparity = std::move(fitted);
      }
      for (auto& v : disparity.data) v = static_cast<float>(v * o.zoom);
    }
  }
  return pair;
}

/// Normalised CHW buffers; in test mode padded at the top and right to o.pad_multiple.
stereo_sample to_sample(const dataset_options& o, loaded_pair pair) {
  stereo_sample s;
  s.name = std::move(pair.name);
  s.width = pair.left.width;
  s.height = pair.left.height;
  s.left = normalise_imagenet(pair.left);
  s.right = normalise_imagenet(pair.right);
  s.disparity = std::move(pair.disparity.data);
  if (!o.training) {
    s.top_pad = round_up(s.height, o.pad_multiple) - s.height;
    s.right_pad = round_up(s.width, o.pad_multiple) - s.width;
    if (s.top_pad || s.right_pad) {
      s.left = pad_chw(s.left, 3, s.height, s.width, s.top_pad, s.right_pad);
      s.right = pad_chw(s.right, 3, s.height, s.width, s.top_pad, s.right_pad);
      if (!s.disparity.empty())
        s.disparity = pad_chw(s.disparity, 1, s.height, s.width, s.top_pad, s.right_pad);
      s.height += s.top_pad;
      s.width += s.right_pad;
    }
  }
  return s;
}

}  // namespace

stereo_sample stereo_dataset::get(std::int64_t index, std::uint64_t crop_seed) const {
  SEDLOSS_CHECK(index >= 0 && index < size(),
                "dataset: index " << index << " out of range [0, " << size() << ")");
  if (options_.kind == dataset_kind::synthetic)
    return to_sample(options_, load_synthetic(options_, index));
  return to_sample(options_,
                   load_files(options_, entries_[static_cast<std::size_t>(index)], crop_seed));
}

}  // namespace sednet
