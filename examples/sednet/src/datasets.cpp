#include "datasets.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <exception>
#include <fstream>
#include <map>
#include <mutex>
#include <numeric>
#include <random>
#include <sedloss/error.hpp>
#include <sedloss/io/formats.hpp>
#include <sstream>
#include <thread>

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

// ---------------------------------------------------------------- resampling

/// One axis of PIL's antialiased bilinear resampling: for output i the input centre is
/// (i + 0.5)·scale and the triangle filter spans max(scale, 1) input pixels each side.
struct axis_weights {
  std::vector<int> first;
  std::vector<std::vector<float>> weights;
};

axis_weights bilinear_axis(int in_size, int out_size) {
  const double scale = static_cast<double>(in_size) / out_size;
  const double support = std::max(scale, 1.0);
  axis_weights a;
  a.first.resize(out_size);
  a.weights.resize(out_size);
  for (int i = 0; i < out_size; ++i) {
    const double centre = (i + 0.5) * scale;
    const int lo = std::max(0, static_cast<int>(std::floor(centre - support)));
    const int hi = std::min(in_size, static_cast<int>(std::ceil(centre + support)));
    double total = 0;
    std::vector<float> w;
    for (int j = lo; j < hi; ++j) {
      const double t = std::abs((j + 0.5 - centre) / support);
      const double v = t < 1.0 ? 1.0 - t : 0.0;
      w.push_back(static_cast<float>(v));
      total += v;
    }
    for (auto& v : w) v = static_cast<float>(v / total);
    a.first[i] = lo;
    a.weights[i] = std::move(w);
  }
  return a;
}

/// Cubic B-spline coefficients of a signal (in place), mirror boundary (Unser's recursive
/// filter, pole z = √3 − 2, gain 6).
void cubic_spline_coefficients(std::vector<double>& c) {
  const std::size_t n = c.size();
  if (n < 2) return;
  const double z = std::sqrt(3.0) - 2.0;
  for (auto& v : c) v *= 6.0;
  // causal initialisation for the mirror-symmetric extension d c b | a b c d:
  // c+(0) = (x0 + z^(n-1) x(n-1) + sum_{k=1}^{n-2} (z^k + z^(2n-2-k)) x(k)) / (1 - z^(2n-2))
  const double z2n = std::pow(z, static_cast<double>(2 * n - 2));
  double sum = c[0] + std::pow(z, static_cast<double>(n - 1)) * c[n - 1];
  for (std::size_t k = 1; k + 1 < n; ++k)
    sum += (std::pow(z, static_cast<double>(k)) + std::pow(z, static_cast<double>(2 * n - 2 - k))) *
           c[k];
  c[0] = sum / (1.0 - z2n);
  for (std::size_t k = 1; k < n; ++k) c[k] += z * c[k - 1];
  c[n - 1] = (z / (z * z - 1.0)) * (c[n - 1] + z * c[n - 2]);
  for (std::size_t k = n - 1; k-- > 0;) c[k] = z * (c[k + 1] - c[k]);
}

/// Mirror index (d c b | a b c d) into [0, n).
int mirror_index(int i, int n) {
  if (n == 1) return 0;
  const int period = 2 * n - 2;
  i %= period;
  if (i < 0) i += period;
  return i < n ? i : period - i;
}

/// Cubic B-spline weights for the 4 coefficients floor(x)−1 .. floor(x)+2.
void cubic_bspline_weights(double t, double w[4]) {
  const double s = 1.0 - t;
  w[0] = s * s * s / 6.0;
  w[1] = (4.0 - 6.0 * t * t + 3.0 * t * t * t) / 6.0;
  w[2] = (4.0 - 6.0 * s * s + 3.0 * s * s * s) / 6.0;
  w[3] = t * t * t / 6.0;
}

/// Resamples one line of spline coefficients at out_size corner-aligned points.
std::vector<double> sample_spline(const std::vector<double>& coeff, int out_size) {
  const int n = static_cast<int>(coeff.size());
  std::vector<double> out(out_size);
  const double step = out_size > 1 ? static_cast<double>(n - 1) / (out_size - 1) : 0.0;
  for (int i = 0; i < out_size; ++i) {
    const double x = i * step;
    const int k = static_cast<int>(std::floor(x));
    double w[4];
    cubic_bspline_weights(x - k, w);
    double v = 0;
    for (int j = 0; j < 4; ++j) v += w[j] * coeff[mirror_index(k - 1 + j, n)];
    out[i] = v;
  }
  return out;
}

}  // namespace

// ---------------------------------------------------------------- split files, readers

std::vector<split_entry> read_split_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) sedloss::detail::throw_io_error("read_split_file: cannot open '" + path + "'");
  std::vector<split_entry> entries;
  std::string line;
  int line_number = 0;
  int fields_seen = 0;
  while (std::getline(in, line)) {
    ++line_number;
    std::istringstream words(line);
    std::vector<std::string> fields;
    for (std::string w; words >> w;) fields.push_back(w);
    if (fields.empty() || fields[0][0] == '#') continue;
    const int count = static_cast<int>(fields.size());
    SEDLOSS_CHECK(count == 2 || count == 3,
                  "read_split_file: '" << path << "' line " << line_number << " has " << count
                                       << " fields, expected 'left right [disparity]'");
    SEDLOSS_CHECK(fields_seen == 0 || fields_seen == count,
                  "read_split_file: '" << path << "' line " << line_number << " has " << count
                                       << " fields but earlier lines have " << fields_seen);
    fields_seen = count;
    entries.push_back({fields[0], fields[1], count == 3 ? fields[2] : std::string()});
  }
  SEDLOSS_CHECK(!entries.empty(), "read_split_file: '" << path << "' lists no samples");
  return entries;
}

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

float_image read_rgb(const std::string& path) {
  const auto png = sedloss::io::read_png8(path);
  const int channels = static_cast<int>(png.channels);
  float_image out{static_cast<int>(png.width), static_cast<int>(png.height), 3, {}};
  out.data.resize(static_cast<std::size_t>(out.width) * out.height * 3);
  for (std::size_t i = 0; i < static_cast<std::size_t>(out.width) * out.height; ++i)
    for (int c = 0; c < 3; ++c) {
      const int source = channels >= 3 ? c : 0;
      out.data[3 * i + c] = png.data[i * channels + source] / 255.0f;
    }
  return out;
}

// ---------------------------------------------------------------- resampling

float_image resize_bilinear(const float_image& image, int width, int height) {
  SEDLOSS_CHECK(width > 0 && height > 0 && image.width > 0 && image.height > 0,
                "resize_bilinear: cannot resize " << image.width << "x" << image.height << " to "
                                                  << width << "x" << height);
  const int c = image.channels;
  const axis_weights ax = bilinear_axis(image.width, width);
  const axis_weights ay = bilinear_axis(image.height, height);
  // horizontal pass
  float_image tmp{width, image.height, c,
                  std::vector<float>(static_cast<std::size_t>(width) * image.height * c)};
  for (int y = 0; y < image.height; ++y)
    for (int x = 0; x < width; ++x)
      for (int k = 0; k < c; ++k) {
        float v = 0;
        for (std::size_t j = 0; j < ax.weights[x].size(); ++j)
          v += ax.weights[x][j] * image.at(y, ax.first[x] + static_cast<int>(j), k);
        tmp.at(y, x, k) = v;
      }
  float_image out{width, height, c,
                  std::vector<float>(static_cast<std::size_t>(width) * height * c)};
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x)
      for (int k = 0; k < c; ++k) {
        float v = 0;
        for (std::size_t j = 0; j < ay.weights[y].size(); ++j)
          v += ay.weights[y][j] * tmp.at(ay.first[y] + static_cast<int>(j), x, k);
        out.at(y, x, k) = v;
      }
  return out;
}

float_image zoom_cubic_spline(const float_image& image, double zoom) {
  SEDLOSS_CHECK(image.channels == 1,
                "zoom_cubic_spline: image has " << image.channels << " channels, expected 1");
  SEDLOSS_CHECK(zoom > 0, "zoom_cubic_spline: zoom = " << zoom << " must be > 0");
  const int w2 = std::max(1, static_cast<int>(std::lround(image.width * zoom)));
  const int h2 = std::max(1, static_cast<int>(std::lround(image.height * zoom)));
  // Separable: filter + sample the rows, then the columns of the result.
  std::vector<std::vector<double>> rows(image.height);
  for (int y = 0; y < image.height; ++y) {
    std::vector<double> line(image.width);
    for (int x = 0; x < image.width; ++x) line[x] = image.at(y, x);
    cubic_spline_coefficients(line);
    rows[y] = sample_spline(line, w2);
  }
  float_image out{w2, h2, 1, std::vector<float>(static_cast<std::size_t>(w2) * h2)};
  for (int x = 0; x < w2; ++x) {
    std::vector<double> column(image.height);
    for (int y = 0; y < image.height; ++y) column[y] = rows[y][x];
    cubic_spline_coefficients(column);
    const auto sampled = sample_spline(column, h2);
    for (int y = 0; y < h2; ++y) out.at(y, x) = static_cast<float>(sampled[y]);
  }
  return out;
}

std::vector<float> normalise_imagenet(const float_image& rgb) {
  SEDLOSS_CHECK(rgb.channels == 3,
                "normalise_imagenet: image has " << rgb.channels << " channels, expected 3");
  static constexpr float mean[3] = {0.485f, 0.456f, 0.406f};
  static constexpr float std[3] = {0.229f, 0.224f, 0.225f};
  const std::size_t n = static_cast<std::size_t>(rgb.width) * rgb.height;
  std::vector<float> chw(3 * n);
  for (std::size_t i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) chw[c * n + i] = (rgb.data[3 * i + c] - mean[c]) / std[c];
  return chw;
}

// ---------------------------------------------------------------- dataset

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

stereo_sample stereo_dataset::get(std::int64_t index, std::uint64_t crop_seed) const {
  SEDLOSS_CHECK(index >= 0 && index < size(),
                "dataset: index " << index << " out of range [0, " << size() << ")");
  float_image left, right, disparity;
  stereo_sample s;
  const dataset_options& o = options_;
  if (o.kind == dataset_kind::synthetic) {
    synthetic_options so = o.synthetic;
    if (o.training) {
      so.width = o.crop_w;
      so.height = o.crop_h;
    }
    const synthetic_pair p =
        make_synthetic_pair(so, o.synthetic_seed, static_cast<std::uint64_t>(index));
    left = {p.width, p.height, 3, p.left};
    right = {p.width, p.height, 3, p.right};
    disparity = {p.width, p.height, 1, p.disparity};
    s.name = "synthetic/" + std::to_string(index);
  } else {
    const split_entry& e = entries_[static_cast<std::size_t>(index)];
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
    s.name = e.left;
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
          float_image fitted{w2, h2, 1,
                             std::vector<float>(static_cast<std::size_t>(w2) * h2, 0.0f)};
          for (int y = 0; y < std::min(h2, disparity.height); ++y)
            for (int x = 0; x < std::min(w2, disparity.width); ++x)
              fitted.at(y, x) = disparity.at(y, x);
          disparity = std::move(fitted);
        }
        for (auto& v : disparity.data) v = static_cast<float>(v * o.zoom);
      }
    }
  }
  s.width = left.width;
  s.height = left.height;
  s.left = normalise_imagenet(left);
  s.right = normalise_imagenet(right);
  s.disparity = std::move(disparity.data);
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

// ---------------------------------------------------------------- sampler

std::int64_t steps_per_epoch(std::int64_t size, const sampler_options& o) {
  const std::int64_t global = static_cast<std::int64_t>(o.batch_size) * o.world_size;
  return o.drop_last ? size / global : (size + global - 1) / global;
}

std::vector<std::int64_t> batch_indices(std::int64_t size, const sampler_options& o,
                                        std::int64_t epoch, std::int64_t step) {
  SEDLOSS_CHECK(o.batch_size > 0 && o.world_size > 0 && o.rank >= 0 && o.rank < o.world_size,
                "sampler: batch_size " << o.batch_size << ", rank " << o.rank << " of world_size "
                                       << o.world_size << " is invalid");
  std::vector<std::int64_t> order(static_cast<std::size_t>(size));
  std::iota(order.begin(), order.end(), std::int64_t{0});
  if (o.shuffle) {
    // Fisher–Yates with the portable engine (std::shuffle's use of the engine is unspecified).
    std::mt19937_64 rng(mix(o.seed ^ mix(static_cast<std::uint64_t>(epoch) + 1)));
    for (std::size_t i = order.size(); i > 1; --i) {
      const std::size_t j = static_cast<std::size_t>((rng() >> 11) % i);
      std::swap(order[i - 1], order[j]);
    }
  }
  const std::int64_t global = static_cast<std::int64_t>(o.batch_size) * o.world_size;
  const std::int64_t begin = step * global + static_cast<std::int64_t>(o.rank) * o.batch_size;
  std::vector<std::int64_t> out;
  for (std::int64_t i = begin; i < std::min(begin + o.batch_size, size); ++i)
    out.push_back(order[static_cast<std::size_t>(i)]);
  return out;
}

std::uint64_t sample_seed(std::uint64_t seed, std::int64_t epoch, std::int64_t position) {
  return mix(mix(seed + 0x632be59bd9b4e019ULL) ^
             mix(static_cast<std::uint64_t>(epoch) * 0x9e3779b97f4a7c15ULL) ^
             static_cast<std::uint64_t>(position));
}

stereo_batch load_batch(const stereo_dataset& dataset, const std::vector<std::int64_t>& indices,
                        std::uint64_t seed, std::int64_t epoch, std::int64_t first_position) {
  stereo_batch b;
  b.batch = static_cast<int>(indices.size());
  for (std::size_t j = 0; j < indices.size(); ++j)
    b.samples.push_back(dataset.get(
        indices[j], sample_seed(seed, epoch, first_position + static_cast<std::int64_t>(j))));
  if (b.samples.empty()) return b;
  b.height = b.samples[0].height;
  b.width = b.samples[0].width;
  b.has_disparity = !b.samples[0].disparity.empty();
  for (const auto& s : b.samples) {
    SEDLOSS_CHECK(s.width == b.width && s.height == b.height,
                  "load_batch: '" << s.name << "' is " << s.width << "x" << s.height
                                  << " but the batch is " << b.width << "x" << b.height
                                  << " (use batch size 1 for images of different sizes)");
    SEDLOSS_CHECK(s.disparity.empty() != b.has_disparity,
                  "load_batch: '" << s.name << "' differs from the batch in having ground truth");
  }
  for (auto& s : b.samples) {
    b.left.insert(b.left.end(), s.left.begin(), s.left.end());
    b.right.insert(b.right.end(), s.right.begin(), s.right.end());
    b.disparity.insert(b.disparity.end(), s.disparity.begin(), s.disparity.end());
    s.left.clear();
    s.left.shrink_to_fit();
    s.right.clear();
    s.right.shrink_to_fit();
    s.disparity.clear();
    s.disparity.shrink_to_fit();
  }
  return b;
}

// ---------------------------------------------------------------- loader

struct batch_loader::state {
  const stereo_dataset* dataset = nullptr;
  sampler_options sampler;
  int workers = 0;
  int prefetch = 2;
  std::int64_t epoch = 0, next_to_take = 0, next_to_make = 0, steps = 0;
  std::map<std::int64_t, stereo_batch> ready;
  std::map<std::int64_t, std::exception_ptr> failed;
  std::mutex mutex;
  std::condition_variable changed;
  bool stop = false;
  std::vector<std::thread> threads;

  stereo_batch make(std::int64_t step) const {
    const auto idx = batch_indices(dataset->size(), sampler, epoch, step);
    const std::int64_t position = step * sampler.batch_size * sampler.world_size +
                                  static_cast<std::int64_t>(sampler.rank) * sampler.batch_size;
    return load_batch(*dataset, idx, sampler.seed, epoch, position);
  }

  void work() {
    for (;;) {
      std::int64_t step = 0;
      {
        std::unique_lock<std::mutex> lock(mutex);
        changed.wait(lock, [&] {
          return stop || (next_to_make < steps && next_to_make < next_to_take + prefetch + workers);
        });
        if (stop) return;
        step = next_to_make++;
      }
      stereo_batch b;
      std::exception_ptr error;
      try {
        b = make(step);
      } catch (...) {
        error = std::current_exception();
      }
      {
        std::lock_guard<std::mutex> lock(mutex);
        if (error)
          failed[step] = error;
        else
          ready[step] = std::move(b);
      }
      changed.notify_all();
    }
  }

  void halt() {
    {
      std::lock_guard<std::mutex> lock(mutex);
      stop = true;
    }
    changed.notify_all();
    for (auto& t : threads) t.join();
    threads.clear();
    ready.clear();
    failed.clear();
    stop = false;
  }
};

batch_loader::batch_loader(const stereo_dataset& dataset, sampler_options sampler, int workers,
                           int prefetch)
    : state_(std::make_unique<state>()) {
  state_->dataset = &dataset;
  state_->sampler = sampler;
  state_->workers = std::max(0, workers);
  state_->prefetch = std::max(1, prefetch);
  state_->steps = steps_per_epoch(dataset.size(), sampler);
}

batch_loader::~batch_loader() { state_->halt(); }

std::int64_t batch_loader::steps() const { return state_->steps; }

void batch_loader::start_epoch(std::int64_t epoch, std::int64_t first_step) {
  state_->halt();
  state_->epoch = epoch;
  state_->next_to_take = first_step;
  state_->next_to_make = first_step;
  for (int i = 0; i < state_->workers; ++i)
    state_->threads.emplace_back([s = state_.get()] { s->work(); });
}

bool batch_loader::next(stereo_batch& out) {
  state& s = *state_;
  if (s.next_to_take >= s.steps) return false;
  const std::int64_t step = s.next_to_take;
  if (s.workers == 0) {
    out = s.make(step);
    ++s.next_to_take;
    return true;
  }
  std::unique_lock<std::mutex> lock(s.mutex);
  s.changed.wait(lock, [&] { return s.ready.count(step) || s.failed.count(step); });
  if (s.failed.count(step)) std::rethrow_exception(s.failed[step]);
  out = std::move(s.ready[step]);
  s.ready.erase(step);
  ++s.next_to_take;
  lock.unlock();
  s.changed.notify_all();
  return true;
}

}  // namespace sednet
