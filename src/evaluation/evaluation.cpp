#include "sedloss/evaluation/evaluation.hpp"

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <thread>
#ifdef _OPENMP
#include <omp.h>
#endif

namespace sedloss::evaluation {

namespace fs = std::filesystem;
using metrics::metrics_report;
using metrics::uncertainty_kind;

namespace {

const char* kind_name(uncertainty_kind k) {
  switch (k) {
    case uncertainty_kind::none:
      return "none";
    case uncertainty_kind::sigma:
      return "sigma";
    case uncertainty_kind::log_sigma:
      return "log_sigma";
    case uncertainty_kind::confidence:
      return "confidence";
  }
  return "none";
}
}  // namespace

// ------------------------------------------------------------------------------ crop

std::vector<double> parse_thresholds(const std::string& text, const std::string& flag) {
  std::vector<double> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    double v = 0.0;
    std::size_t used = 0;
    try {
      v = std::stod(item, &used);
    } catch (...) {
      used = 0;
    }
    SEDLOSS_CHECK(used == item.size() && !item.empty() && std::isfinite(v) && v > 0.0,
                  flag << ": '" << item << "' (item " << out.size() + 1 << " of '" << text
                       << "') is not a positive number of pixels");
    out.push_back(v);
  }
  SEDLOSS_CHECK(!out.empty(), flag << ": no threshold in '" << text << "'");
  return out;
}

crop_window parse_crop(const std::string& text) {
  std::vector<int> v;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    try {
      std::size_t used = 0;
      v.push_back(std::stoi(item, &used));
      SEDLOSS_CHECK(used == item.size(), "");
    } catch (...) {
      SEDLOSS_CHECK(false, "--crop: '" << text << "' is not X,Y,W,H or W,H (integers)");
    }
  }
  crop_window c;
  if (v.size() == 2) {
    c.width = v[0];
    c.height = v[1];
    c.bottom_left = true;
  } else if (v.size() == 4) {
    c.x = v[0];
    c.y = v[1];
    c.width = v[2];
    c.height = v[3];
  } else {
    SEDLOSS_CHECK(false, "--crop: '" << text << "' is not X,Y,W,H or W,H");
  }
  SEDLOSS_CHECK(c.x >= 0 && c.y >= 0 && c.width > 0 && c.height > 0,
                "--crop: '" << text << "' needs X, Y >= 0 and W, H > 0");
  return c;
}

std::string crop_text(const crop_window& crop) {
  const std::string size = std::to_string(crop.width) + "," + std::to_string(crop.height);
  return crop.bottom_left ? size
                          : std::to_string(crop.x) + "," + std::to_string(crop.y) + "," + size;
}

io::image<float> apply_crop(const io::image<float>& img, const crop_window& crop,
                            const std::string& what) {
  if (!crop.enabled()) return img;
  // In long long: x + W and y + H overflow int for values near INT_MAX.
  const long long x0 = crop.x;
  const long long y0 = crop.bottom_left ? static_cast<long long>(img.height) - crop.height : crop.y;
  const long long right = x0 + crop.width, bottom = y0 + crop.height;
  if (x0 < 0 || y0 < 0 || right > img.width || bottom > img.height)
    ::sedloss::detail::throw_io_error(
        what + ": --crop " + crop_text(crop) + " does not fit the " + std::to_string(img.width) +
        "x" + std::to_string(img.height) + " map (the " + std::to_string(crop.width) + "x" +
        std::to_string(crop.height) + " window at (" + std::to_string(x0) + ", " +
        std::to_string(y0) + ") ends at (" + std::to_string(right) + ", " + std::to_string(bottom) +
        "))");
  io::image<float> out{crop.width, crop.height, img.channels, {}};
  out.data.reserve(out.pixel_count() * static_cast<std::size_t>(img.channels));
  for (int y = 0; y < crop.height; ++y)
    for (int x = 0; x < crop.width; ++x)
      for (int c = 0; c < img.channels; ++c)
        out.data.push_back(img.at(static_cast<int>(x0) + x, static_cast<int>(y0) + y, c));
  return out;
}

// ------------------------------------------------------------------------------ log histogram

int log_histogram::bin_of(double v) {
  // The bin whose [edge(i), edge(i + 1)) holds v, from a table over the top bits of v's bit
  // pattern (a log10 per value, or a search of the 61 edges, was a visible part of an image's
  // time): a cell of the table is 2^-7 wide relative to v, a bin 10^0.1 ≈ 1.26, so at most one
  // edge lies inside a cell, and one comparison with it finishes the lookup.
  constexpr int cell_shift = 52 - 7;
  const auto pattern = [](double x) {
    std::uint64_t b;
    std::memcpy(&b, &x, sizeof b);
    return b;  // positive doubles order as their patterns
  };
  struct table {
    std::array<double, bins + 1> edges{};  // edges[j] = edge(j + 1): bin j's upper edge
    std::uint64_t first_cell = 0;
    std::vector<std::uint8_t> first_bin;  // the bin of each cell's lowest value ≥ lo
  };
  static const table t = [&] {
    table r;
    for (int i = 1; i <= bins + 1; ++i) r.edges[static_cast<std::size_t>(i - 1)] = edge(i);
    r.first_cell = pattern(lo) >> cell_shift;
    const std::uint64_t last_cell = pattern(hi) >> cell_shift;
    for (std::uint64_t c = r.first_cell; c <= last_cell; ++c) {
      const std::uint64_t low_bits = c << cell_shift;
      double low;
      std::memcpy(&low, &low_bits, sizeof low);
      low = std::max(low, lo);
      const auto above = std::upper_bound(r.edges.begin(), r.edges.end(), low) - r.edges.begin();
      r.first_bin.push_back(static_cast<std::uint8_t>(std::clamp<long>(above, 1, bins)));
    }
    return r;
  }();
  if (!(v >= lo)) return 0;
  if (v >= hi) return bins + 1;
  const int first =
      t.first_bin[static_cast<std::size_t>((pattern(v) >> cell_shift) - t.first_cell)];
  return first < bins && v >= t.edges[static_cast<std::size_t>(first)] ? first + 1 : first;
}
double log_histogram::edge(int i) {
  return lo * std::pow(hi / lo, static_cast<double>(i - 1) / bins);
}

// ------------------------------------------------------------------------------ evaluator

evaluator::evaluator(evaluation_options options)
    : options_(std::move(options)), pooled_(options_.accumulator) {}

prepared_image evaluator::prepare(const std::string& name, io::image<float> disparity,
                                  io::image<float> ground_truth, io::image<float> uncertainty,
                                  const std::string& source_prediction,
                                  const std::string& source_ground_truth,
                                  const std::string& source_uncertainty,
                                  const image_regions& regions_in) const {
  image_regions regions = regions_in;
  const uncertainty_kind kind = options_.accumulator.kind;
  const std::string pname = source_prediction.empty() ? name : source_prediction;
  const std::string gname = source_ground_truth.empty() ? name : source_ground_truth;
  const std::string uname = source_uncertainty.empty() ? name : source_uncertainty;
  if (options_.crop.enabled()) {
    const int w = disparity.width, h = disparity.height;
    disparity = apply_crop(disparity, options_.crop, pname);
    if (ground_truth.width == w && ground_truth.height == h)
      ground_truth = apply_crop(ground_truth, options_.crop, gname);
    if (uncertainty.width == w && uncertainty.height == h)
      uncertainty = apply_crop(uncertainty, options_.crop, uname);
    for (io::image<float>* m : {&regions.mask, &regions.gt_noc, &regions.obj_map})
      if (m->width == w && m->height == h) *m = apply_crop(*m, options_.crop, name);
  }
  for (const auto& [map, what] :
       {std::pair<const io::image<float>*, const char*>{&regions.mask, "mask"},
        {&regions.gt_noc, "noc ground truth"},
        {&regions.obj_map, "object map"}})
    if (map->width > 0 &&
        (map->width != disparity.width || map->height != disparity.height || map->channels != 1))
      ::sedloss::detail::throw_io_error(
          name + ": the " + what + " is " + std::to_string(map->width) + "x" +
          std::to_string(map->height) + "x" + std::to_string(map->channels) +
          " but the prediction " + pname + " is " + std::to_string(disparity.width) + "x" +
          std::to_string(disparity.height) + "x1");
  if (disparity.channels != 1 || ground_truth.channels != 1 ||
      (uncertainty.width > 0 && uncertainty.channels != 1))
    ::sedloss::detail::throw_io_error(
        name + ": disparity, ground truth and uncertainty maps must have one channel");
  if (disparity.width != ground_truth.width || disparity.height != ground_truth.height)
    ::sedloss::detail::throw_io_error(
        name + ": prediction " + pname + " is " + std::to_string(disparity.width) + "x" +
        std::to_string(disparity.height) + " but ground truth " + gname + " is " +
        std::to_string(ground_truth.width) + "x" + std::to_string(ground_truth.height));
  const bool has_uncertainty = uncertainty.width > 0;
  if (has_uncertainty != (kind != uncertainty_kind::none))
    ::sedloss::detail::throw_io_error(
        name + (has_uncertainty ? ": an uncertainty map was given but no uncertainty kind"
                                : ": no uncertainty map for this image (" + pname + ")"));
  if (has_uncertainty &&
      (uncertainty.width != disparity.width || uncertainty.height != disparity.height))
    ::sedloss::detail::throw_io_error(
        name + ": uncertainty " + uname + " is " + std::to_string(uncertainty.width) + "x" +
        std::to_string(uncertainty.height) + " but prediction " + pname + " is " +
        std::to_string(disparity.width) + "x" + std::to_string(disparity.height));
  const span<const float> u =
      has_uncertainty ? span<const float>(uncertainty.data) : span<const float>();
  prepared_image p;
  p.result.name = name;
  p.result.prediction = source_prediction;
  p.result.ground_truth = source_ground_truth;
  p.result.uncertainty = source_uncertainty;
  try {
    // a mask narrows the validity rule (0 < gt < max_disp) to the selected pixels
    if (regions.mask.width > 0) {
      p.mask.resize(ground_truth.data.size());
      for (std::size_t i = 0; i < p.mask.size(); ++i)
        p.mask[i] =
            regions.mask.data[i] >= options_.mask_min &&
            metrics::is_valid_gt(ground_truth.data[i], options_.accumulator.metrics.max_disp);
    }
    const mask_view mv = p.mask.empty() ? mask_view() : mask_view(p.mask);
    p.samples = metrics::gather<float>(disparity.data, ground_truth.data, u, kind,
                                       options_.accumulator.metrics, mv);
    const metrics::sample_set& s = p.samples;
    for (std::size_t i = 0; i < s.size(); ++i) {
      p.distribution.error[static_cast<std::size_t>(log_histogram::bin_of(s.error[i]))] += 1.0;
      if (s.has_sigma)
        p.distribution.sigma[static_cast<std::size_t>(log_histogram::bin_of(s.sigma[i]))] += 1.0;
    }
    p.result.report = metrics::evaluate(s, options_.accumulator.metrics);
  } catch (const sedloss::invalid_argument& e) {
    throw sedloss::invalid_argument(name + ": " + e.what());
  }
  p.disparity = std::move(disparity);
  p.ground_truth = std::move(ground_truth);
  p.uncertainty = std::move(uncertainty);
  p.regions = std::move(regions);
  return p;
}

const metrics_report& evaluator::commit(prepared_image p) {
  const std::string& name = p.result.name;
  const span<const float> u =
      p.uncertainty.width > 0 ? span<const float>(p.uncertainty.data) : span<const float>();
  const mask_view mv = p.mask.empty() ? mask_view() : mask_view(p.mask);
  try {
    if (options_.accumulator.mode == metrics::accumulator_mode::exact) {
      if (images_.empty()) plan_pooled_storage(p.samples.size());
      pooled_.add_samples(p.samples);  // the samples prepare() gathered: no second pass
    } else {
      pooled_.add<float>(p.disparity.data, p.ground_truth.data, u, mv);
    }
    const image_regions& regions = p.regions;
    if (regions.gt_noc.width > 0 || regions.obj_map.width > 0) {
      std::vector<std::uint8_t> selected;  // the mask alone: each region has its own gt rule
      if (regions.mask.width > 0)
        for (float v : regions.mask.data) selected.push_back(v >= options_.mask_min);
      metrics::add_kitti_d1<float>(p.disparity.data, p.ground_truth.data, regions.gt_noc.data,
                                   regions.obj_map.data, options_.accumulator.metrics.max_disp,
                                   kitti_, selected.empty() ? mask_view() : mask_view(selected));
    }
  } catch (const sedloss::invalid_argument& e) {
    throw sedloss::invalid_argument(name + ": " + e.what());
  }
  for (std::size_t b = 0; b < distribution_.error.size(); ++b) {  // counts: exact in any order
    distribution_.error[b] += p.distribution.error[b];
    distribution_.sigma[b] += p.distribution.sigma[b];
  }
  if (!options_.plots_dir.empty() &&
      (options_.plot_images < 0 || images_.size() < static_cast<std::size_t>(options_.plot_images)))
    write_image_maps(options_.plots_dir, name, p.disparity, p.ground_truth, p.uncertainty,
                     options_.accumulator.kind, options_.accumulator.metrics.max_disp);
  images_.push_back(std::move(p.result));
  return images_.back().report;
}

const metrics_report& evaluator::add(const std::string& name, io::image<float> disparity,
                                     io::image<float> ground_truth, io::image<float> uncertainty,
                                     const std::string& source_prediction,
                                     const std::string& source_ground_truth,
                                     const std::string& source_uncertainty,
                                     const image_regions& regions) {
  return commit(prepare(name, std::move(disparity), std::move(ground_truth), std::move(uncertainty),
                        source_prediction, source_ground_truth, source_uncertainty, regions));
}

void evaluator::plan_pooled_storage(std::size_t first_image_pixels) {
  if (options_.expected_images < 2) return;
  // Images of one set have similar valid counts; 1/16 more leaves room for some spread.
  const double pixels = static_cast<double>(first_image_pixels) *
                        static_cast<double>(options_.expected_images) * (17.0 / 16.0);
  const double bytes = pixels * static_cast<double>(pooled_.bytes_per_stored_pixel());
  if (options_.memory_limit_bytes > 0 && bytes > static_cast<double>(options_.memory_limit_bytes)) {
    char message[320];
    std::snprintf(message, sizeof message,
                  "the exact accumulator would store about %.1f GiB for %zu images (%zu valid "
                  "pixels in the first, %zu bytes each), more than the %.1f GiB available; use "
                  "the bounded-memory histogram accumulator (--accumulator histogram) or fewer "
                  "images",
                  bytes / 1073741824.0, options_.expected_images, first_image_pixels,
                  pooled_.bytes_per_stored_pixel(),
                  static_cast<double>(options_.memory_limit_bytes) / 1073741824.0);
    throw sedloss::invalid_argument(message);
  }
  pooled_.reserve(static_cast<std::size_t>(pixels));
}

const metrics_report& evaluator::add_files(const std::string& name, const std::string& prediction,
                                           const std::string& ground_truth,
                                           const std::string& uncertainty,
                                           io::disparity_format gt_format) {
  return add_files(input_files{name, prediction, ground_truth, uncertainty, {}, {}, {}}, gt_format);
}

const metrics_report& evaluator::add_files(const input_files& in, io::disparity_format gt_format) {
  return commit(prepare_files(in, gt_format));
}

prepared_image evaluator::prepare_files(const input_files& in,
                                        io::disparity_format gt_format) const {
  // The ground truth first: a prediction of another size (without a crop) and an uncertainty
  // map of another size than the prediction are refused from their headers, before decoding.
  io::image<float> g = io::read_disparity(in.ground_truth, gt_format, {}, options_.gt_png8_scale);
  io::expected_size like_gt;
  if (!options_.crop.enabled())
    like_gt = {g.width, g.height, "the ground truth " + in.ground_truth};
  io::image<float> d = io::read_disparity(in.prediction, io::disparity_format::automatic, like_gt);
  const io::expected_size like_pred{d.width, d.height, "the prediction " + in.prediction};
  io::image<float> u;
  if (!in.uncertainty.empty()) u = read_uncertainty(in.uncertainty, like_pred);
  // with a crop, a map may have the prediction's or the cropped size: prepare() checks after
  // cropping
  const io::expected_size like = options_.crop.enabled() ? io::expected_size{} : like_pred;
  image_regions regions;
  if (!in.mask.empty()) regions.mask = read_region_map(in.mask, like);
  if (!in.gt_noc.empty())
    regions.gt_noc = io::read_disparity(in.gt_noc, gt_format, like, options_.gt_png8_scale);
  if (!in.obj_map.empty()) regions.obj_map = read_region_map(in.obj_map, like);
  return prepare(in.name, std::move(d), std::move(g), std::move(u), in.prediction, in.ground_truth,
                 in.uncertainty, regions);
}

io::image<float> evaluator::read_uncertainty(const std::string& path,
                                             const io::expected_size& expected) const {
  std::string e = fs::path(path).extension().string();
  for (char& c : e) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (e != ".png") return io::read_disparity(path, io::disparity_format::automatic, expected);
  if (options_.accumulator.kind == uncertainty_kind::log_sigma)
    ::sedloss::detail::throw_io_error(
        path +
        ": a log sigma map cannot be a PNG (PNG holds no negative values); give it as "
        "PFM or NPY, or the sigma itself as --uncert");
  return io::read_png_scalar(path, options_.uncertainty_png, expected);
}

io::image<float> read_region_map(const std::string& path, const io::expected_size& expected) {
  const std::string ext = fs::path(path).extension().string();
  io::image<float> out;
  if (ext == ".png" || ext == ".PNG") {
    const io::image<std::uint8_t> m = io::read_png8(path);
    if (m.channels != 1)
      ::sedloss::detail::throw_io_error(path +
                                        ": a mask or object map must be a gray PNG, this "
                                        "one has " +
                                        std::to_string(m.channels) + " channels");
    out = {m.width, m.height, 1, std::vector<float>(m.data.begin(), m.data.end())};
  } else {
    out = io::read_disparity(path, io::disparity_format::automatic, expected);
  }
  if (expected.width > 0 && (out.width != expected.width || out.height != expected.height))
    ::sedloss::detail::throw_io_error(path + ": is " + std::to_string(out.width) + "x" +
                                      std::to_string(out.height) + ", expected " +
                                      std::to_string(expected.width) + "x" +
                                      std::to_string(expected.height) + " of " + expected.source);
  return out;
}

void add_all_files(evaluator& ev, const std::vector<input_files>& inputs,
                   io::disparity_format gt_format, int threads,
                   const std::function<void(std::size_t, const metrics_report&)>& progress) {
  std::size_t workers = threads > 0 ? static_cast<std::size_t>(threads)
                                    : std::max(1u, std::thread::hardware_concurrency());
  workers = std::min(workers, inputs.size());
  if (workers <= 1) {
    for (std::size_t i = 0; i < inputs.size(); ++i) {
      const metrics_report& r = ev.add_files(inputs[i], gt_format);
      if (progress) progress(i, r);
    }
    return;
  }
  // Workers prepare images in input order, at most `window` ahead of the next to commit (the
  // memory of a few images each); this thread commits them in order.
  struct slot {
    std::optional<prepared_image> image;
    std::exception_ptr error;
    bool ready() const { return image.has_value() || error != nullptr; }
  };
  std::vector<slot> slots(inputs.size());
  const std::size_t window = 2 * workers;
  std::mutex mutex;
  std::condition_variable changed;
  std::size_t next = 0, committed = 0;
  bool stop = false;
  const auto work = [&] {
#ifdef _OPENMP
    omp_set_num_threads(1);  // the parallelism is across images here
#endif
    for (;;) {
      std::size_t i;
      {
        std::unique_lock<std::mutex> lock(mutex);
        changed.wait(lock,
                     [&] { return stop || next == inputs.size() || next < committed + window; });
        if (stop || next == inputs.size()) return;
        i = next++;
      }
      std::optional<prepared_image> image;
      std::exception_ptr error;
      try {
        image = ev.prepare_files(inputs[i], gt_format);
      } catch (...) {
        error = std::current_exception();
      }
      std::lock_guard<std::mutex> lock(mutex);
      slots[i].image = std::move(image);
      slots[i].error = error;
      changed.notify_all();
    }
  };
  std::vector<std::thread> pool;
  const auto finish = [&] {
    {
      std::lock_guard<std::mutex> lock(mutex);
      stop = true;
    }
    changed.notify_all();
    for (std::thread& t : pool) t.join();
    pool.clear();
  };
  for (std::size_t w = 0; w < workers; ++w) pool.emplace_back(work);
  try {
    for (std::size_t i = 0; i < inputs.size(); ++i) {
      slot taken;
      {
        std::unique_lock<std::mutex> lock(mutex);
        changed.wait(lock, [&] { return slots[i].ready(); });
        taken = std::move(slots[i]);
        committed = i + 1;
      }
      changed.notify_all();
      if (taken.error) std::rethrow_exception(taken.error);
      const metrics_report& r = ev.commit(std::move(*taken.image));
      if (progress) progress(i, r);
    }
  } catch (...) {
    finish();
    throw;
  }
  finish();
}

evaluation_report evaluator::report() const {
  evaluation_report r;
  r.kind = options_.accumulator.kind;
  r.mode = options_.accumulator.mode;
  r.max_disp = options_.accumulator.metrics.max_disp;
  r.pooled = pooled_.report();
  std::vector<metrics_report> reports;
  for (const auto& im : images_) reports.push_back(im.report);
  r.per_image_mean =
      metrics::average_over_images(reports, options_.accumulator.metrics.min_valid_fraction);
  r.images = images_;
  r.distribution = distribution_;
  r.has_kitti = kitti_.has_noc || kitti_.has_objects;
  r.kitti = kitti_;
  if (options_.accumulator.mode == metrics::accumulator_mode::exact) {
    r.offline = metrics::compute_offline_report(pooled_.samples(), r.pooled, options_.offline,
                                                options_.accumulator.metrics.curve_points);
    r.has_offline = true;
  }
  return r;
}

// ------------------------------------------------------------------------------ outputs

namespace {

using json = nlohmann::ordered_json;

/// `s` as valid UTF-8: each byte that does not belong to a well-formed UTF-8 sequence (RFC 3629:
/// no overlong forms, no surrogates, at most U+10FFFF) becomes the four characters \xNN, as
/// Python's "backslashreplace" writes it. File names are bytes; the JSON and CSV stay valid
/// UTF-8 whatever they hold.
std::string utf8_escaped(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  const auto byte = [&](std::size_t i) { return static_cast<unsigned char>(s[i]); };
  const auto continuation = [&](std::size_t i, unsigned lo = 0x80, unsigned hi = 0xbf) {
    return i < s.size() && byte(i) >= lo && byte(i) <= hi;
  };
  for (std::size_t i = 0; i < s.size();) {
    const unsigned c = byte(i);
    std::size_t length = 0;  // of the well-formed sequence starting at i, 0 if none
    if (c < 0x80)
      length = 1;
    else if (c >= 0xc2 && c <= 0xdf)
      length = continuation(i + 1) ? 2 : 0;
    else if (c >= 0xe0 && c <= 0xef)
      length = continuation(i + 1, c == 0xe0 ? 0xa0 : 0x80, c == 0xed ? 0x9f : 0xbf) &&
                       continuation(i + 2)
                   ? 3
                   : 0;
    else if (c >= 0xf0 && c <= 0xf4)
      length = continuation(i + 1, c == 0xf0 ? 0x90 : 0x80, c == 0xf4 ? 0x8f : 0xbf) &&
                       continuation(i + 2) && continuation(i + 3)
                   ? 4
                   : 0;
    if (length > 0) {
      out.append(s, i, length);
      i += length;
    } else {
      static const char hex[] = "0123456789abcdef";
      out += "\\x";
      out += hex[c >> 4];
      out += hex[c & 0xf];
      ++i;
    }
  }
  return out;
}

double bad_at(const metrics_report& m, double k) {
  for (std::size_t i = 0; i < m.bad_thresholds.size(); ++i)
    if (m.bad_thresholds[i] == k && i < m.bad.size()) return m.bad[i];
  return std::nan("");
}

/// NaN → null (nlohmann writes non-finite numbers as null).
json metrics_json(const metrics_report& m) {
  json j;
  j["n_pixels"] = m.n_pixels;
  j["n_gt"] = m.n_gt;
  j["epe"] = m.epe;
  j["d1"] = m.d1;
  for (std::size_t i = 0; i < m.bad_thresholds.size() && i < m.bad.size(); ++i) {
    const double k = m.bad_thresholds[i];
    std::ostringstream key;
    key << "thres" << k;
    j[key.str()] = m.bad[i];
  }
  j["ape_mean"] = m.ape_mean;
  j["ape_median"] = m.ape_median;
  j["auc_opt"] = m.auc_opt;
  j["auc_est"] = m.auc_est;
  j["auc_d1_opt"] = m.auc_d1_opt;
  j["auc_d1_est"] = m.auc_d1_est;
  j["ause"] = m.sparsification_epe.ause;
  j["aurg"] = m.sparsification_epe.aurg;
  j["pearson"] = m.pearson;
  j["kl"] = m.kl.value;
  j["curve_opt"] = m.curve_opt;
  j["curve_est"] = m.has_uncertainty ? json(m.curve_est) : json(nullptr);
  j["auc_d1_opt_curve"] = m.auc_d1_opt_curve;
  j["curve_d1_opt"] = m.curve_d1_opt;
  j["curve_d1_est"] = m.has_uncertainty ? json(m.curve_d1_est) : json(nullptr);
  j["ause_d1"] = m.sparsification_d1.ause;
  j["aurg_d1"] = m.sparsification_d1.aurg;
  if (m.has_uncertainty) {
    j["sparsification_epe"] = {{"curve", m.sparsification_epe.curve},
                               {"oracle", m.sparsification_epe.oracle}};
    j["sparsification_d1"] = {{"curve", m.sparsification_d1.curve},
                              {"oracle", m.sparsification_d1.oracle}};
  }
  if (m.has_sigma)
    j["kl_histograms"] = {{"centres", m.kl.centres},
                          {"error", m.kl.hist_error},
                          {"sigma", m.kl.hist_sigma},
                          {"inlier_mean", m.kl.mean},
                          {"inlier_std", m.kl.std}};
  j["rms"] = m.rms;
  {
    json q;
    for (std::size_t i = 0; i < m.quantile_levels.size() && i < m.quantiles.size(); ++i) {
      std::ostringstream key;
      key << "A" << 100 * m.quantile_levels[i];
      q[key.str()] = m.quantiles[i];
    }
    j["quantiles"] = q;
  }
  j["signed_error_mean"] = m.signed_error_mean;
  j["signed_error_std"] = m.signed_error_std;
  if (m.has_sigma) {
    const metrics::calibration_result& c = m.calibration;
    j["calibration"] = {{"levels", c.levels},
                        {"coverage", c.coverage},
                        {"calibration_error", c.calibration_error},
                        {"nll", c.nll},
                        {"normalised_auc", c.normalised_auc},
                        {"multiples", c.multiples},
                        {"within_fraction", c.within_fraction},
                        {"within_epe", c.within_epe}};
  }
  j["auc_error_bounds"] = {{"auc_opt", m.auc_opt_error_bound},
                           {"auc_est", m.auc_est_error_bound},
                           {"auc_d1_est", m.auc_d1_est_error_bound}};
  return j;
}

json mean_std_json(const metrics::mean_std& m) { return {{"mean", m.mean}, {"std", m.std}}; }

/// The values of the reference's statistic.txt (format_offline_report prints them).
json offline_json(const metrics::offline_report& o) {
  json j;
  j["inlier_rule"] = o.options.rule == metrics::inlier_rule::soft    ? "soft"
                     : o.options.rule == metrics::inlier_rule::fixed ? "fixed"
                                                                     : "none";
  j["inlier_k"] = o.options.inlier_k;
  j["inlier_fraction"] = o.inlier_fraction;
  j["global"] = {{"signed_error", mean_std_json(o.signed_error)},
                 {"error", mean_std_json(o.error)},
                 {"uncertainty", mean_std_json(o.uncertainty)},
                 {"ape", mean_std_json(o.ape)},
                 {"d1", o.d1},
                 {"ape_median", o.ape_median},
                 {"error_inliers", mean_std_json(o.error_inliers)},
                 {"d1_inliers", o.d1_inliers}};
  j["auc"] = {
      {"gt_error", {{"auc_epe", o.auc_opt}, {"auc_d1", o.auc_d1_opt}, {"coef", o.coef_opt}}},
      {"uncertainty", {{"auc_epe", o.auc_est}, {"auc_d1", o.auc_d1_est}, {"coef", o.coef_est}}}};
  j["keypoints"] = {{"percent", o.percent},
                    {"error", o.key_error},
                    {"uncertainty", o.key_uncertainty},
                    {"error_inliers", o.key_error_inliers},
                    {"uncertainty_inliers", o.key_uncertainty_inliers}};
  j["s_vs_prediction"] = {
      {"multiples", o.multiples}, {"fraction", o.within_fraction}, {"epe", o.within_epe}};
  json precision = json::array();
  for (const auto& p : o.precision)
    precision.push_back({{"t", p.t},
                         {"fraction", p.fraction},
                         {"error", mean_std_json(p.error)},
                         {"sigma", mean_std_json(p.sigma)}});
  j["precision"] = precision;
  return j;
}

std::string fmt(double v, int digits = 4) {
  if (std::isnan(v)) return "-";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

}  // namespace

std::string to_json(const evaluation_report& r, bool per_image) {
  json j = metrics_json(r.pooled);
  json meta;
  meta["n_images"] = r.images.size();
  meta["uncertainty"] = kind_name(r.kind);
  meta["accumulator"] = r.mode == metrics::accumulator_mode::exact ? "exact" : "histogram";
  meta["max_disp"] = r.max_disp;
  meta["units"] =
      "epe, ape, rms, quantiles in px; d1, thres*, coverage, kitti d1_* as fractions (the "
      "table and the CSV too); auc_* x100 (density in [0,1], as the reference)";
  j["meta"] = meta;
  if (r.has_offline) j["offline_report"] = offline_json(r.offline);
  if (r.has_kitti) {
    using K = metrics::kitti_d1_counts;
    json k;
    for (const auto& [region, rname] :
         {std::pair<K::region, const char*>{K::noc, "noc"}, {K::all, "all"}}) {
      if (region == K::noc && !r.kitti.has_noc) continue;
      k[rname] = {
          {"d1_bg", r.kitti.d1(region, K::bg)},    {"d1_fg", r.kitti.d1(region, K::fg)},
          {"d1_all", r.kitti.d1(region, K::both)}, {"n_bg", r.kitti.valid[region][K::bg]},
          {"n_fg", r.kitti.valid[region][K::fg]},  {"n_all", r.kitti.valid[region][K::both]}};
    }
    j["kitti"] = k;
  }
  json avg = metrics_json(r.per_image_mean.mean);
  avg["n_images"] = r.per_image_mean.n_images;
  avg["n_skipped"] = r.per_image_mean.n_skipped;
  j["per_image_mean"] = avg;
  if (per_image) {
    json images = json::array();
    for (const auto& im : r.images) {
      json e;
      e["name"] = utf8_escaped(im.name);
      if (!im.prediction.empty()) e["prediction"] = utf8_escaped(im.prediction);
      if (!im.ground_truth.empty()) e["ground_truth"] = utf8_escaped(im.ground_truth);
      if (!im.uncertainty.empty()) e["uncertainty"] = utf8_escaped(im.uncertainty);
      const json metrics = metrics_json(im.report);  // (a named object: items() must not dangle)
      for (const auto& [k, v] : metrics.items()) e[k] = v;
      images.push_back(e);
    }
    j["images"] = images;
  }
  return j.dump(2);
}

void write_json(const std::string& path, const evaluation_report& r, bool per_image) {
  io::write_file_atomically(path, to_json(r, per_image) + "\n");
}

void write_csv(const std::string& path, const evaluation_report& r) {
  std::ostringstream f;
  f << "name,n_pixels,epe,d1";
  for (double k : r.pooled.bad_thresholds) f << ",thres" << k;
  f << ",ape_mean,ape_median,auc_opt,auc_est,auc_d1_opt,auc_d1_est,ause,aurg,pearson,kl,rms,nll,"
       "calibration_error\n";
  const auto row = [&](const std::string& name, const metrics_report& m) {
    std::string quoted = utf8_escaped(name);
    if (quoted.find_first_of(",\"") != std::string::npos) {
      std::string q = "\"";
      for (char c : quoted) q += c == '"' ? std::string("\"\"") : std::string(1, c);
      quoted = q + "\"";
    }
    f << quoted << "," << m.n_pixels;
    std::vector<double> values{m.epe, m.d1};
    for (double k : r.pooled.bad_thresholds) values.push_back(bad_at(m, k));
    for (double v : {m.ape_mean, m.ape_median, m.auc_opt, m.auc_est, m.auc_d1_opt, m.auc_d1_est,
                     m.sparsification_epe.ause, m.sparsification_epe.aurg, m.pearson, m.kl.value,
                     m.rms, m.calibration.nll, m.calibration.calibration_error})
      values.push_back(v);
    for (double v : values) {
      f << ",";
      if (!std::isnan(v)) f << fmt(v, 8);
    }
    f << "\n";
  };
  for (const auto& im : r.images) row(im.name, im.report);
  row("ALL", r.pooled);
  io::write_file_atomically(path, f.str());
}

std::string format_table(const evaluation_report& r) {
  const metrics_report& p = r.pooled;
  const metrics_report& a = r.per_image_mean.mean;
  std::ostringstream o;
  const bool averaged = r.images.size() > 1;
  char line[256];
  std::snprintf(line, sizeof line,
                "sedloss-eval: %zu image%s, %zu valid pixels (0 < gt < %g), uncertainty: %s%s\n",
                r.images.size(), r.images.size() == 1 ? "" : "s", p.n_pixels, r.max_disp,
                kind_name(r.kind),
                r.mode == metrics::accumulator_mode::histogram ? " (histogram accumulator)" : "");
  o << line;
  const auto row = [&](const char* name, double pooled, double mean, int digits, const char* unit) {
    std::snprintf(line, sizeof line, "  %-22s %12s", name, (fmt(pooled, digits) + unit).c_str());
    o << line;
    if (averaged) {
      std::snprintf(line, sizeof line, " %14s", (fmt(mean, digits) + unit).c_str());
      o << line;
    }
    o << "\n";
  };
  std::snprintf(line, sizeof line, "  %-22s %12s", "metric", "pooled");
  o << line << (averaged ? "     image mean" : "")
    << "   (D1, bad-t: fractions of the valid pixels)\n";
  row("EPE", p.epe, a.epe, 4, " px");
  row("D1", p.d1, a.d1, 5, "");
  for (std::size_t k = 0; k < p.bad_thresholds.size(); ++k) {
    std::ostringstream name;
    name << "bad-" << p.bad_thresholds[k] << " (>" << p.bad_thresholds[k] << " px)";
    row(name.str().c_str(), p.bad[k], k < a.bad.size() ? a.bad[k] : std::nan(""), 5, "");
  }
  row("rms", p.rms, a.rms, 4, " px");
  for (std::size_t k = 0; k < p.quantiles.size(); ++k) {
    std::ostringstream name;
    name << "A" << 100 * p.quantile_levels[k] << " (error quantile)";
    row(name.str().c_str(), p.quantiles[k], k < a.quantiles.size() ? a.quantiles[k] : std::nan(""),
        4, " px");
  }
  if (p.has_sigma) {
    row("APE mean", p.ape_mean, a.ape_mean, 4, " px");
    row("APE median (95%)", p.ape_median, a.ape_median, 4, " px");
    row("Pearson(eps, sigma)", p.pearson, a.pearson, 4, "");
    row("KL(H_eps || H_sigma)", p.kl.value, a.kl.value, 4, "");
    row("Laplace NLL", p.calibration.nll, a.calibration.nll, 4, "");
    row("calibration error", p.calibration.calibration_error, a.calibration.calibration_error, 4,
        "");
  }
  row("AUC EPE opt.", p.auc_opt, a.auc_opt, 4, "");
  if (p.has_uncertainty) row("AUC EPE est.", p.auc_est, a.auc_est, 4, "");
  if (p.has_sigma)
    row("AUC est. / EPE", p.calibration.normalised_auc, a.calibration.normalised_auc, 4, "");
  row("AUC D1 opt.", p.auc_d1_opt, a.auc_d1_opt, 4, "");
  if (p.has_uncertainty) {
    row("AUC D1 est.", p.auc_d1_est, a.auc_d1_est, 4, "");
    row("AUSE (EPE)", p.sparsification_epe.ause, a.sparsification_epe.ause, 4, "");
    row("AURG (EPE)", p.sparsification_epe.aurg, a.sparsification_epe.aurg, 4, "");
    row("AUSE (D1)", p.sparsification_d1.ause, a.sparsification_d1.ause, 4, "");
    row("AURG (D1)", p.sparsification_d1.aurg, a.sparsification_d1.aurg, 4, "");
  }
  if (r.mode == metrics::accumulator_mode::histogram)
    o << "  (histogram bounds: |AUC opt. err| <= " << fmt(p.auc_opt_error_bound, 5)
      << ", |AUC est. err| <= " << fmt(p.auc_est_error_bound, 5) << ")\n";
  if (r.has_kitti) {
    using K = metrics::kitti_d1_counts;
    o << "  KITTI devkit D1 (fraction of pixels with error > 3 px and > 5 % of the ground "
         "truth):\n";
    std::snprintf(line, sizeof line, "  %-22s %10s %10s %10s\n", "region", "D1-bg", "D1-fg",
                  "D1-all");
    o << line;
    for (const auto& [region, rname] :
         {std::pair<K::region, const char*>{K::noc, "noc (non-occluded)"}, {K::all, "all"}}) {
      if (region == K::noc && !r.kitti.has_noc) continue;
      std::snprintf(line, sizeof line, "  %-22s %10s %10s %10s\n", rname,
                    fmt(r.kitti.d1(region, K::bg), 4).c_str(),
                    fmt(r.kitti.d1(region, K::fg), 4).c_str(),
                    fmt(r.kitti.d1(region, K::both), 4).c_str());
      o << line;
    }
  }
  if (averaged && r.per_image_mean.n_skipped)
    o << "  (image mean skips " << r.per_image_mean.n_skipped
      << " image(s) with < 10 % valid pixels)\n";
  return o.str();
}

// ------------------------------------------------------------------------------ inputs

namespace {
std::vector<fs::path> regular_files(const fs::path& dir) {
  std::vector<fs::path> files;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (e.is_regular_file()) files.push_back(e.path());
  if (ec)
    ::sedloss::detail::throw_io_error(dir.string() + ": cannot list the directory (" +
                                      ec.message() + ")");
  std::sort(files.begin(), files.end());
  return files;
}

/// The file in `dir` named like `p`, or else the one file with the same stem.
fs::path counterpart(const fs::path& dir, const std::vector<fs::path>& files, const fs::path& p) {
  if (fs::exists(dir / p.filename())) return dir / p.filename();
  fs::path found;
  for (const auto& f : files)
    if (f.stem() == p.stem()) {
      if (!found.empty())
        ::sedloss::detail::throw_io_error(dir.string() + ": two files match " +
                                          p.filename().string());
      found = f;
    }
  if (found.empty())
    ::sedloss::detail::throw_io_error(dir.string() + ": no file matches " + p.filename().string());
  return found;
}
}  // namespace

std::vector<input_files> match_inputs(const std::string& prediction,
                                      const std::string& ground_truth,
                                      const std::string& uncertainty) {
  std::vector<input_files> out;
  if (!fs::exists(prediction))
    ::sedloss::detail::throw_io_error(prediction + ": no such file or directory");
  if (!fs::exists(ground_truth))
    ::sedloss::detail::throw_io_error(ground_truth + ": no such file or directory");
  if (!uncertainty.empty() && !fs::exists(uncertainty))
    ::sedloss::detail::throw_io_error(uncertainty + ": no such file or directory");
  if (!fs::is_directory(prediction)) {
    if (fs::is_directory(ground_truth))
      ::sedloss::detail::throw_io_error(ground_truth +
                                        ": is a directory but the prediction is a file");
    input_files in;
    in.name = fs::path(prediction).stem().string();
    in.prediction = prediction;
    in.ground_truth = ground_truth;
    in.uncertainty = uncertainty;
    out.push_back(in);
    return out;
  }
  if (!fs::is_directory(ground_truth))
    ::sedloss::detail::throw_io_error(ground_truth + ": must be a directory like " + prediction);
  if (!uncertainty.empty() && !fs::is_directory(uncertainty))
    ::sedloss::detail::throw_io_error(uncertainty + ": must be a directory like " + prediction);
  const auto gt_files = regular_files(ground_truth);
  const auto un_files = uncertainty.empty() ? std::vector<fs::path>{} : regular_files(uncertainty);
  for (const fs::path& p : regular_files(prediction)) {
    input_files in;
    in.name = p.stem().string();
    in.prediction = p.string();
    in.ground_truth = counterpart(ground_truth, gt_files, p).string();
    if (!uncertainty.empty()) in.uncertainty = counterpart(uncertainty, un_files, p).string();
    out.push_back(in);
  }
  if (out.empty()) ::sedloss::detail::throw_io_error(prediction + ": the directory holds no files");
  return out;
}

void attach_companion(std::vector<input_files>& inputs, const std::string& path,
                      std::string input_files::*field, const std::string& flag) {
  if (path.empty()) return;
  if (!fs::exists(path))
    ::sedloss::detail::throw_io_error(flag + " " + path + ": no such file or directory");
  if (!fs::is_directory(path)) {
    for (auto& in : inputs) in.*field = path;
    return;
  }
  const auto files = regular_files(path);
  for (auto& in : inputs) in.*field = counterpart(path, files, fs::path(in.prediction)).string();
}

std::vector<input_files> read_list_file(const std::string& path, const std::string& root) {
  std::ifstream f(path);
  if (!f) ::sedloss::detail::throw_io_error(path + ": cannot open the list file");
  std::vector<input_files> out;
  std::string line;
  std::size_t number = 0;
  const auto resolve = [&](const std::string& p) {
    return root.empty() || fs::path(p).is_absolute() ? p : (fs::path(root) / p).string();
  };
  while (std::getline(f, line)) {
    ++number;
    const std::size_t hash = line.find('#');
    if (hash != std::string::npos) line.erase(hash);
    std::istringstream ss(line);
    std::vector<std::string> fields;
    for (std::string w; ss >> w;) fields.push_back(w);
    if (fields.empty()) continue;
    if (fields.size() < 2 || fields.size() > 3)
      ::sedloss::detail::throw_io_error(
          path + ":" + std::to_string(number) +
          ": expected 'prediction ground_truth [uncertainty]', found " +
          std::to_string(fields.size()) + " fields");
    input_files in;
    in.prediction = resolve(fields[0]);
    in.ground_truth = resolve(fields[1]);
    if (fields.size() == 3) in.uncertainty = resolve(fields[2]);
    in.name = fs::path(in.prediction).stem().string();
    out.push_back(in);
  }
  if (out.empty()) ::sedloss::detail::throw_io_error(path + ": the list file names no images");
  // unique names for the per-image outputs
  std::map<std::string, int> seen;
  for (auto& in : out)
    if (seen[in.name]++ > 0) in.name += "_" + std::to_string(seen[in.name] - 1);
  return out;
}

}  // namespace sedloss::evaluation
