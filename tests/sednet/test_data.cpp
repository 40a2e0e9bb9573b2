// Datasets of the trainer: split files, readers on files written here, the SceneFlow
// resampling, crops / padding / normalisation, the distributed sampler and the loader.
#include <doctest/doctest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sedloss/error.hpp>
#include <set>
#include <string>
#include <vector>

#include "datasets.hpp"

namespace fs = std::filesystem;
using namespace sednet;

namespace {

struct temp_dir {
  fs::path path;
  temp_dir() {
    path = fs::temp_directory_path() / ("sednet_test_data_" + std::to_string(::getpid()));
    fs::create_directories(path);
  }
  ~temp_dir() { fs::remove_all(path); }
  std::string file(const std::string& name, const std::string& text) const {
    const auto p = path / name;
    fs::create_directories(p.parent_path());
    std::ofstream(p, std::ios::binary) << text;
    return p.string();
  }
};

/// A little-endian PFM (scale −1), rows bottom-up as the format stores them.
std::string pfm_bytes(int w, int h, const std::vector<float>& top_down) {
  std::string s = "Pf\n" + std::to_string(w) + " " + std::to_string(h) + "\n-1.0\n";
  for (int y = h - 1; y >= 0; --y)
    s.append(reinterpret_cast<const char*>(&top_down[static_cast<std::size_t>(y) * w]),
             static_cast<std::size_t>(w) * sizeof(float));
  return s;
}

/// A synthetic dataset of `count` pairs, training crops of crop_w × crop_h.
dataset_options synthetic_dataset(int crop_w, int crop_h, double max_disp, std::int64_t count) {
  dataset_options o;
  o.kind = dataset_kind::synthetic;
  o.crop_w = crop_w;
  o.crop_h = crop_h;
  o.synthetic.max_disp = max_disp;
  o.synthetic_count = count;
  return o;
}

float_image ramp(int w, int h, double ax, double ay, double c) {
  float_image img{w, h, 1, std::vector<float>(static_cast<std::size_t>(w) * h)};
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) img.at(y, x) = static_cast<float>(c + ax * x + ay * y);
  return img;
}

}  // namespace

TEST_CASE("split files: two or three fields, comments and blank lines skipped, errors named") {
  temp_dir dir;
  const auto three = dir.file(
      "three.txt", "# header\na/l0.png a/r0.png a/d0.pfm\n\n  a/l1.png\ta/r1.png a/d1.pfm  \n");
  const auto entries = read_split_file(three);
  REQUIRE(entries.size() == 2);
  CHECK(entries[1].left == "a/l1.png");
  CHECK(entries[1].right == "a/r1.png");
  CHECK(entries[1].disparity == "a/d1.pfm");
  const auto two = read_split_file(dir.file("two.txt", "l.png r.png\n"));
  REQUIRE(two.size() == 1);
  CHECK(two[0].disparity.empty());
  CHECK_THROWS_AS(read_split_file(dir.file("bad.txt", "l.png r.png d.png extra\n")),
                  sedloss::invalid_argument);
  CHECK_THROWS_AS(read_split_file(dir.file("mixed.txt", "l r d\nl r\n")),
                  sedloss::invalid_argument);
  CHECK_THROWS_AS(read_split_file(dir.file("empty.txt", "\n# nothing\n")),
                  sedloss::invalid_argument);
  CHECK_THROWS_AS(read_split_file((dir.path / "missing.txt").string()), sedloss::io_error);
  try {
    read_split_file(dir.file("bad2.txt", "l r d\nonly\n"));
    FAIL("expected an exception");
  } catch (const sedloss::invalid_argument& e) {
    CHECK(std::string(e.what()).find("line 2") != std::string::npos);
  }
}

TEST_CASE("dataset names") {
  CHECK(parse_dataset_kind("sceneflow") == dataset_kind::sceneflow);
  CHECK(parse_dataset_kind("kitti15") == dataset_kind::kitti);
  CHECK(parse_dataset_kind("vkitti2") == dataset_kind::vkitti2);
  CHECK(parse_dataset_kind("drivingstereo") == dataset_kind::drivingstereo);
  CHECK_THROWS_AS(parse_dataset_kind("middlebury"), sedloss::invalid_argument);
}

TEST_CASE("PFM ground truth through the SceneFlow reader, flipped to top-down") {
  temp_dir dir;
  const int w = 5, h = 3;
  std::vector<float> d(w * h);
  for (int i = 0; i < w * h; ++i) d[i] = 1.5f + static_cast<float>(i);
  const auto path = dir.file("d.pfm", pfm_bytes(w, h, d));
  const float_image gt = read_ground_truth(dataset_kind::sceneflow, path);
  REQUIRE(gt.width == w);
  REQUIRE(gt.height == h);
  CHECK(gt.at(0, 0) == 1.5f);
  CHECK(gt.at(2, 4) == 1.5f + 14);
}

TEST_CASE("cubic-spline zoom: identity at zoom 1, exact on constants, the corner samples kept") {
  const float_image r = ramp(9, 7, 0.7, -0.3, 5.0);
  const float_image same = zoom_cubic_spline(r, 1.0);
  REQUIRE(same.width == 9);
  for (std::size_t i = 0; i < r.data.size(); ++i)
    CHECK(same.data[i] == doctest::Approx(r.data[i]).epsilon(1e-5));
  const float_image flat = zoom_cubic_spline(ramp(20, 10, 0, 0, 3.25), 0.5);
  REQUIRE(flat.width == 10);
  REQUIRE(flat.height == 5);
  for (float v : flat.data) CHECK(v == doctest::Approx(3.25).epsilon(1e-6));
  // Corner-aligned sampling (scipy.ndimage.zoom): output corners are the input corners, and a
  // plane is reproduced in the interior (mirror boundary bends it only near the edges).
  const float_image big = ramp(40, 30, 0.5, 0.25, 1.0);
  const float_image half = zoom_cubic_spline(big, 0.5);
  CHECK(half.at(0, 0) == doctest::Approx(1.0).epsilon(1e-5));
  CHECK(half.at(14, 19) == doctest::Approx(1.0 + 0.5 * 39 + 0.25 * 29).epsilon(1e-5));
  const double x_in = 10 * 39.0 / 19.0, y_in = 7 * 29.0 / 14.0;
  CHECK(half.at(7, 10) == doctest::Approx(1.0 + 0.5 * x_in + 0.25 * y_in).epsilon(1e-3));
}

TEST_CASE("antialiased bilinear resize (PIL's filter): halving weights, constants kept") {
  // v = x + 10 y on 8x4, halved to 4x2. Interior columns: triangle of support 2 centred between
  // pixels, weights 1/8, 3/8, 3/8, 1/8, so a ramp is kept (output column 1 -> 2.5). Border rows:
  // the part of the triangle outside the image is dropped and the rest renormalised: 3/7, 3/7, 1/7.
  float_image img{8, 4, 1, std::vector<float>(32)};
  for (int y = 0; y < 4; ++y)
    for (int x = 0; x < 8; ++x) img.at(y, x) = static_cast<float>(x + 10 * y);
  const float_image half = resize_bilinear(img, 4, 2);
  REQUIRE(half.width == 4);
  REQUIRE(half.height == 2);
  CHECK(half.at(0, 1) == doctest::Approx(2.5 + 10.0 * 5.0 / 7.0));
  CHECK(half.at(0, 2) == doctest::Approx(4.5 + 10.0 * 5.0 / 7.0));
  float_image c{7, 5, 3, std::vector<float>(7 * 5 * 3, 0.4f)};
  for (float v : resize_bilinear(c, 3, 2).data) CHECK(v == doctest::Approx(0.4f));
}

TEST_CASE("ImageNet normalisation, CHW") {
  float_image rgb{1, 1, 3, {0.485f, 0.456f + 0.224f, 0.0f}};
  const auto chw = normalise_imagenet(rgb);
  CHECK(chw[0] == doctest::Approx(0.0));
  CHECK(chw[1] == doctest::Approx(1.0));
  CHECK(chw[2] == doctest::Approx(-0.406 / 0.225));
}

TEST_CASE("synthetic dataset: training crops, test padding at the top and right") {
  dataset_options o = synthetic_dataset(64, 32, 24, 10);
  stereo_dataset train(o);
  CHECK(train.size() == 10);
  const auto s = train.get(3, 0);
  CHECK(s.width == 64);
  CHECK(s.height == 32);
  CHECK(s.left.size() == 3u * 64 * 32);
  CHECK(s.disparity.size() == 64u * 32);
  o.training = false;
  o.synthetic.width = 70;
  o.synthetic.height = 40;
  stereo_dataset test(o);
  const auto t = test.get(3, 0);
  CHECK(t.width == 80);
  CHECK(t.height == 48);
  CHECK(t.top_pad == 8);
  CHECK(t.right_pad == 10);
  // The padding is zero and has no ground truth; the image sits at the bottom left.
  CHECK(t.disparity[0] == 0.0f);
  CHECK(t.disparity[static_cast<std::size_t>(8) * 80] > 0.0f);
  CHECK(t.disparity[static_cast<std::size_t>(9) * 80 - 1] == 0.0f);
  CHECK_THROWS_AS(test.get(10, 0), sedloss::invalid_argument);
}

TEST_CASE("distributed sampler: W ranks of batch B see the global batch of one process") {
  const std::int64_t size = 23;
  sampler_options one;
  one.seed = 4;
  one.batch_size = 4;
  sampler_options part = one;
  part.batch_size = 2;
  part.world_size = 2;
  CHECK(steps_per_epoch(size, one) == 5);
  CHECK(steps_per_epoch(size, part) == 5);
  std::set<std::int64_t> seen;
  for (std::int64_t step = 0; step < 5; ++step) {
    const auto global = batch_indices(size, one, 1, step);
    part.rank = 0;
    auto joined = batch_indices(size, part, 1, step);
    part.rank = 1;
    const auto r1 = batch_indices(size, part, 1, step);
    joined.insert(joined.end(), r1.begin(), r1.end());
    CHECK(joined == global);
    seen.insert(global.begin(), global.end());
  }
  CHECK(seen.size() == 20);  // no repeats within an epoch
  CHECK(batch_indices(size, one, 1, 0) != batch_indices(size, one, 2, 0));  // reshuffled per epoch
}

TEST_CASE("batch loader: same batches for any worker count, resumable mid-epoch") {
  const dataset_options o = synthetic_dataset(32, 16, 12, 12);
  stereo_dataset data(o);
  sampler_options s;
  s.seed = 9;
  s.batch_size = 2;
  auto collect = [&](int workers, std::int64_t first) {
    batch_loader loader(data, s, workers);
    loader.start_epoch(3, first);
    std::vector<std::vector<float>> out;
    stereo_batch b;
    while (loader.next(b)) out.push_back(b.disparity);
    return out;
  };
  const auto inline_batches = collect(0, 0);
  REQUIRE(inline_batches.size() == 6);
  CHECK(collect(3, 0) == inline_batches);
  const auto tail = collect(2, 4);
  REQUIRE(tail.size() == 2);
  CHECK(tail[0] == inline_batches[4]);
  CHECK(tail[1] == inline_batches[5]);
}
