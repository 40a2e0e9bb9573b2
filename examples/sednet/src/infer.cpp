#include "infer.hpp"

#include <algorithm>
#include <chrono>
#include <cstddef>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <map>
#include <sedloss/error.hpp>
#include <set>
#include <sstream>
#include <vector>

#include "checkpoint.hpp"
#include "inference.hpp"
#include "split_file.hpp"
#include "visualize.hpp"

namespace sednet {

namespace fs = std::filesystem;

namespace {

struct stereo_pair {
  std::string name;         ///< output folder / file stem
  std::string left, right;  ///< image paths
};

bool is_image_file(const fs::path& p) {
  static const std::set<std::string> extensions = {".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".bmp"};
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  return extensions.count(ext) > 0;
}

/// A split-file path as a file name: folders joined by '_', without the extension.
std::string flat_name(const std::string& relative) {
  fs::path p(relative);
  std::string name = (p.parent_path() / p.stem()).string();
  std::replace(name.begin(), name.end(), '/', '_');
  return name;
}

std::vector<stereo_pair> collect_pairs(const infer_options& o) {
  std::vector<stereo_pair> pairs;
  if (!o.list.empty()) {
    SEDLOSS_CHECK(o.left.empty() && o.right.empty(),
                  "infer: give either --list or --left/--right, not both");
    const fs::path root = o.datapath.empty() ? fs::path() : fs::path(o.datapath);
    for (const split_entry& e : read_split_file(o.list))
      pairs.push_back({flat_name(e.left), (root / e.left).string(), (root / e.right).string()});
    SEDLOSS_CHECK(!pairs.empty(), "infer: --list '" << o.list << "' lists no pairs");
  } else {
    SEDLOSS_CHECK(!o.left.empty() && !o.right.empty(),
                  "infer: give --left and --right (files or folders) or --list");
    const bool left_dir = fs::is_directory(o.left), right_dir = fs::is_directory(o.right);
    SEDLOSS_CHECK(left_dir == right_dir, "infer: --left '" << o.left << "' and --right '" << o.right
                                                           << "' must both be files or folders");
    if (!left_dir) return {{fs::path(o.left).stem().string(), o.left, o.right}};
    std::vector<fs::path> lefts;
    for (const auto& entry : fs::directory_iterator(o.left))
      if (entry.is_regular_file() && is_image_file(entry.path())) lefts.push_back(entry.path());
    std::sort(lefts.begin(), lefts.end());
    SEDLOSS_CHECK(!lefts.empty(), "infer: --left '" << o.left << "' holds no images");
    for (const fs::path& l : lefts) {
      const fs::path r = fs::path(o.right) / l.filename();
      SEDLOSS_CHECK(fs::exists(r), "infer: '" << l.string() << "' has no partner '" << r.string()
                                              << "' in --right");
      pairs.push_back({l.stem().string(), l.string(), r.string()});
    }
  }
  std::set<std::string> names;
  for (const stereo_pair& p : pairs)
    SEDLOSS_CHECK(names.insert(p.name).second,
                  "infer: two pairs would both be written as '" << p.name << "'");
  return pairs;
}

struct output_formats {
  bool npy = false, pfm = false, kitti = false;
};

output_formats parse_formats(const std::string& text) {
  output_formats f;
  std::stringstream list(text);
  for (std::string item; std::getline(list, item, ',');) {
    if (item == "npy")
      f.npy = true;
    else if (item == "pfm")
      f.pfm = true;
    else if (item == "kitti")
      f.kitti = true;
    else
      SEDLOSS_CHECK(false,
                    "infer: --formats '" << text << "': '" << item << "' is not npy, pfm or kitti");
  }
  return f;
}

/// The KITTI benchmark's file name of a left image: 000123_10.png for 000123_10.* (or 000123.*).
std::string kitti_name(const std::string& stem) {
  const bool has_frame = stem.size() > 3 && stem.compare(stem.size() - 3, 3, "_10") == 0;
  return (has_frame ? stem : stem + "_10") + ".png";
}

/// The test-time protocol of the reference (KITTI): zeros above and to the right up to a
/// multiple of 16.
stereo_batch padded_batch(const float_image& left, const float_image& right) {
  stereo_batch b;
  b.batch = 1;
  stereo_sample s;
  s.top_pad = (16 - left.height % 16) % 16;
  s.right_pad = (16 - left.width % 16) % 16;
  b.height = left.height + s.top_pad;
  b.width = left.width + s.right_pad;
  auto pad = [&](const float_image& img) {
    const std::vector<float> chw = normalise_imagenet(img);
    std::vector<float> out(static_cast<std::size_t>(3) * b.height * b.width, 0.0f);
    for (int c = 0; c < 3; ++c)
      for (int y = 0; y < img.height; ++y)
        std::copy_n(&chw[(static_cast<std::size_t>(c) * img.height + y) * img.width], img.width,
                    &out[(static_cast<std::size_t>(c) * b.height + y + s.top_pad) * b.width]);
    return out;
  };
  b.left = pad(left);
  b.right = pad(right);
  b.samples.push_back(s);
  return b;
}

void write_outputs(const std::string& dir, const prediction& p, const output_formats& f,
                   bool colour, double max_disp) {
  fs::create_directories(dir);
  auto write_map = [&](const std::string& stem, const std::vector<float>& map) {
    if (f.npy) write_npy_image(dir + "/" + stem + ".npy", map, p.width, p.height);
    if (f.pfm) write_pfm_image(dir + "/" + stem + ".pfm", map, p.width, p.height);
  };
  write_map("disp", p.disparity);
  if (f.kitti) write_kitti_png(dir + "/disp_kitti.png", p.disparity, p.width, p.height);
  if (colour) write_disparity_png(dir + "/disp.png", p.disparity, p.width, p.height, max_disp);
  if (!p.log_sigma.empty()) {
    write_map("log_sigma", p.log_sigma);
    if (colour) write_uncertainty_png(dir + "/uncertainty.png", p.log_sigma, p.width, p.height);
  }
  if (!p.confidence.empty()) {
    write_map("confidence", p.confidence);
    if (colour) write_confidence_png(dir + "/confidence.png", p.confidence, p.width, p.height);
  }
}

}  // namespace

int run_infer(const infer_options& o) {
  const output_formats formats = parse_formats(o.formats);
  const std::vector<stereo_pair> pairs = collect_pairs(o);  // before the network: fail early
  configure_threads(o.threads);
  const torch::Device device = resolve_device(o.net.device);
  GwcNet model = load_network(o.net, 1.0, o.loadckpt, o.random_weights, "infer");
  model->to(device);
  LafNet laf = o.laf_ckpt.empty() ? LafNet(nullptr) : load_lafnet(o.laf_ckpt);
  if (!laf.is_empty()) laf->to(device);
  std::cout << "sednet infer: " << describe(model->config()) << " on " << device.str() << ", "
            << pairs.size() << " pair(s)" << std::endl;
  const double max_disp = static_cast<double>(model->config().maxdisp);
  // One pair given as files: the outputs go into --out itself; several: one folder each.
  const bool single = pairs.size() == 1 && o.list.empty() && !fs::is_directory(o.left);
  if (!o.kitti_submission.empty()) fs::create_directories(o.kitti_submission + "/disp_0");
  double forward_seconds = 0.0;
  for (const stereo_pair& pair : pairs) {
    const float_image left = read_rgb(pair.left);
    const float_image right = read_rgb(pair.right);
    SEDLOSS_CHECK(left.width == right.width && left.height == right.height,
                  "infer: '" << pair.left << "' is " << left.width << "x" << left.height << " but '"
                             << pair.right << "' is " << right.width << "x" << right.height);
    stereo_batch b = padded_batch(left, right);
    const auto t0 = std::chrono::steady_clock::now();
    const prediction p =
        predict(model, b, o.max_memory_gb, laf.is_empty() ? nullptr : &laf).front();
    forward_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const std::string dir = single ? o.out : o.out + "/" + pair.name;
    write_outputs(dir, p, formats, o.colour, max_disp);
    if (!o.kitti_submission.empty()) {
      write_kitti_png(o.kitti_submission + "/disp_0/" + kitti_name(pair.name), p.disparity, p.width,
                      p.height);
    }
    std::cout << "wrote " << dir << " (" << p.height << "x" << p.width << ")" << std::endl;
  }
  std::cout << std::fixed << std::setprecision(1) << pairs.size() << " pair(s), "
            << 1000.0 * forward_seconds / static_cast<double>(pairs.size())
            << " ms per pair in the network" << std::defaultfloat;
  if (!o.kitti_submission.empty())
    std::cout << "; KITTI submission in " << o.kitti_submission << "/disp_0";
  std::cout << std::endl;
  return 0;
}

}  // namespace sednet
