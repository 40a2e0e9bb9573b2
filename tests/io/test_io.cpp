// File formats: round trips, on-disk layout, and rejection of corrupt / truncated / absurd files.
#include <doctest/doctest.h>
#include <sys/resource.h>

#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "sedloss/io/formats.hpp"
#include "support/png_header.hpp"
#include "support/scratch_dir.hpp"

namespace fs = std::filesystem;
using namespace sedloss::io;

namespace {

fs::path temp_dir() {
  static const scratch_dir dir("sedloss_test_io_");
  return dir.path;
}
std::string temp(const std::string& name) { return (temp_dir() / name).string(); }

std::vector<std::uint8_t> bytes_of(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}
void write_bytes(const std::string& path, const std::vector<std::uint8_t>& b) {
  std::ofstream f(path, std::ios::binary);
  f.write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(b.size()));
}
void write_text(const std::string& path, const std::string& s) {
  write_bytes(path, std::vector<std::uint8_t>(s.begin(), s.end()));
}

image<float> ramp(int w, int h, int c) {
  image<float> img{w, h, c, {}};
  for (int i = 0; i < w * h * c; ++i) img.data.push_back(0.25f * static_cast<float>(i) - 3.0f);
  return img;
}

/// Expects an io_error whose message names the file.
template <class F>
void expect_io_error(const std::string& path, F f, const std::string& also = "") {
  try {
    f();
    FAIL("no io_error for " << path);
  } catch (const sedloss::io_error& e) {
    const std::string m = e.what();
    CHECK_MESSAGE(m.find(path) != std::string::npos, m);
    if (!also.empty()) CHECK_MESSAGE(m.find(also) != std::string::npos, m);
  }
}

}  // namespace

TEST_CASE("PFM: round trips in both byte orders, 1 and 3 channels, rows bottom-up on disk") {
  for (int channels : {1, 3})
    for (bool little : {true, false}) {
      const std::string p =
          temp("rt_" + std::to_string(channels) + (little ? "le" : "be") + ".pfm");
      const image<float> img = ramp(5, 3, channels);
      write_pfm(p, img, little);
      const image<float> back = read_pfm(p);
      CHECK(back.width == 5);
      CHECK(back.height == 3);
      CHECK(back.channels == channels);
      CHECK(back.data == img.data);
    }
  // hand-made big-endian 2x2 file: the first stored row is the bottom image row
  std::string header = "Pf\n2 2\n1.0\n";
  std::vector<std::uint8_t> b(header.begin(), header.end());
  for (float v : {3.0f, 4.0f, 1.0f, 2.0f}) {  // bottom row (3, 4), then top row (1, 2)
    std::uint32_t u;
    std::memcpy(&u, &v, 4);
    for (int s = 24; s >= 0; s -= 8) b.push_back(static_cast<std::uint8_t>(u >> s));
  }
  write_bytes(temp("be.pfm"), b);
  const image<float> img = read_pfm(temp("be.pfm"));
  CHECK(img.data == std::vector<float>{1, 2, 3, 4});
  CHECK(img.at(1, 1) == 4.0f);
  // inf (no ground truth in some datasets) survives
  image<float> with_inf{1, 1, 1, {INFINITY}};
  write_pfm(temp("inf.pfm"), with_inf);
  CHECK(std::isinf(read_pfm(temp("inf.pfm")).data[0]));
}

TEST_CASE("PFM: corrupt, truncated and absurd files are rejected naming the file") {
  const std::string p = temp("bad.pfm");
  write_text(p, "P6\n2 2\n255\n");
  expect_io_error(
      p, [&] { read_pfm(p); }, "not a PFM");
  write_text(p, "Pf\n2 2\n-1.0\n12345678");  // 8 of 16 bytes
  expect_io_error(
      p, [&] { read_pfm(p); }, "truncated");
  write_text(p, "Pf\n100000 100000\n-1.0\n");
  expect_io_error(
      p, [&] { read_pfm(p); }, "exceeds");
  write_text(p, "Pf\n8000 8000\n-1.0\n");  // within the limits, but no data: no allocation
  expect_io_error(
      p, [&] { read_pfm(p); }, "truncated");
  write_text(p, "Pf\n2 x\n-1.0\n");
  expect_io_error(
      p, [&] { read_pfm(p); }, "height");
  write_text(p, "Pf\n2 2\n0\n1234567812345678");
  expect_io_error(
      p, [&] { read_pfm(p); }, "scale");
  write_text(p, "Pf\n2");
  expect_io_error(
      p, [&] { read_pfm(p); }, "truncated");
  write_text(p, "");
  expect_io_error(p, [&] { read_pfm(p); });
  expect_io_error(
      temp("missing.pfm"), [&] { read_pfm(temp("missing.pfm")); }, "cannot open");
  expect_io_error(
      temp("x.pfm"), [&] { write_pfm(temp("x.pfm"), ramp(2, 2, 2)); }, "1 or 3 channels");
}

TEST_CASE("NPY: round trips and the layouts numpy writes") {
  const std::string p = temp("rt.npy");
  for (int channels : {1, 3}) {
    const image<float> img = ramp(4, 3, channels);
    write_npy(p, img);
    const std::vector<std::uint8_t> b = bytes_of(p);
    CHECK((b.size() - img.data.size() * 4) % 64 == 0);  // header padded to 64 bytes
    const image<float> back = read_npy_image(p);
    CHECK(back.width == 4);
    CHECK(back.height == 3);
    CHECK(back.channels == channels);
    CHECK(back.data == img.data);
    const npy_array a = read_npy(p);
    CHECK(a.dtype == npy_dtype::float32);
    CHECK(a.shape ==
          (channels == 1 ? std::vector<std::size_t>{3, 4} : std::vector<std::size_t>{3, 4, 3}));
  }
  // hand-made: big-endian float64, Fortran order, shape (1, 2, 3) (a batch of one image)
  const std::string dict = "{'descr': '>f8', 'fortran_order': True, 'shape': (1, 2, 3), }";
  std::vector<std::uint8_t> b = {
      0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0, static_cast<std::uint8_t>(dict.size() + 1), 0};
  b.insert(b.end(), dict.begin(), dict.end());
  b.push_back('\n');
  // C-order values v[0][i][j] = 10 i + j; Fortran order stores the first index fastest
  for (int j = 0; j < 3; ++j)
    for (int i = 0; i < 2; ++i) {
      const double v = 10.0 * i + j;
      std::uint64_t u;
      std::memcpy(&u, &v, 8);
      for (int s = 56; s >= 0; s -= 8) b.push_back(static_cast<std::uint8_t>(u >> s));
    }
  write_bytes(p, b);
  const image<float> img = read_npy_image(p);
  CHECK(img.height == 2);
  CHECK(img.width == 3);
  CHECK(img.data == std::vector<float>{0, 1, 2, 10, 11, 12});
}

TEST_CASE("NPY: corrupt, truncated and absurd files are rejected naming the file") {
  const std::string p = temp("bad.npy");
  const auto npy = [&](const std::string& dict, std::size_t data_bytes) {
    std::vector<std::uint8_t> b = {
        0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0, static_cast<std::uint8_t>(dict.size()), 0};
    b.insert(b.end(), dict.begin(), dict.end());
    b.resize(b.size() + data_bytes, 0);
    write_bytes(p, b);
  };
  write_text(p, "NUMPY");
  expect_io_error(
      p, [&] { read_npy(p); }, "not an NPY");
  npy("{'descr': '<f4', 'fortran_order': False, 'shape': (4, 4), }\n", 10);
  expect_io_error(
      p, [&] { read_npy(p); }, "truncated");
  npy("{'descr': '<f4', 'fortran_order': False, 'shape': (4000000000, 4000000000), }\n", 0);
  expect_io_error(
      p, [&] { read_npy(p); }, "too large");
  npy("{'descr': '<c8', 'fortran_order': False, 'shape': (2, 2), }\n", 32);
  expect_io_error(
      p, [&] { read_npy(p); }, "dtype");
  npy("{'descr': '<f4', 'fortran_order': False, 'shape': (5,), }\n", 20);
  expect_io_error(
      p, [&] { read_npy_image(p); }, "not an image");
  npy("{'descr': '<f4', 'shape': (2, 2), }\n", 16);
  expect_io_error(
      p, [&] { read_npy(p); }, "fortran_order");
  npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 2}\n", 16);
  expect_io_error(p, [&] { read_npy(p); });
  std::vector<std::uint8_t> big_header = {0x93, 'N', 'U',  'M',  'P',  'Y',
                                          2,    0,   0xff, 0xff, 0xff, 0x7f};
  write_bytes(p, big_header);
  expect_io_error(
      p, [&] { read_npy(p); }, "header");
}

TEST_CASE("KITTI / DrivingStereo 16-bit PNG: value / 256, 0 stays invalid") {
  const std::string p = temp("kitti.png");
  image<float> d{4, 2, 1, {0.0f, 1.0f, 2.5f, 100.33f, 255.99f, -3.0f, NAN, 0.001f}};
  write_kitti_disparity(p, d);
  const image<std::uint16_t> raw = read_png16(p);
  CHECK(raw.data == std::vector<std::uint16_t>{0, 256, 640, 25684, 65533, 0, 0, 1});
  const image<float> back = read_kitti_disparity(p);
  REQUIRE(back.data.size() == 8);
  CHECK(back.data[0] == 0.0f);
  CHECK(back.data[2] == 2.5f);
  CHECK(back.data[3] == doctest::Approx(25684.0 / 256.0));
  CHECK(back.data[7] == 1.0f / 256.0f);  // a positive disparity never becomes "invalid"
  CHECK(read_disparity(p).data == back.data);
  CHECK(read_disparity(p, disparity_format::kitti).data == back.data);
}

TEST_CASE("Virtual KITTI 2 depth PNG: disparity = 725.0087 * 53.2725 / depth_cm, 0 -> 0") {
  const std::string p = temp("depth_00001.png");
  write_png16(p, image<std::uint16_t>{3, 1, 1, {0, 100, 65535}});
  const image<float> d = read_vkitti2_disparity(p);
  CHECK(d.data[0] == 0.0f);
  CHECK(d.data[1] == doctest::Approx(725.0087 * 53.2725 / 100.0));
  CHECK(d.data[2] == doctest::Approx(725.0087 * 53.2725 / 65535.0));
  CHECK(read_disparity(p).data == d.data);  // depth_*.png -> vkitti2 automatically
}

TEST_CASE("8-bit PNG: gray, RGB, RGBA round trips; 16-bit is scaled to 8 bits") {
  for (int c : {1, 2, 3, 4}) {
    const std::string p = temp("img" + std::to_string(c) + ".png");
    image<std::uint8_t> img{5, 3, c, {}};
    for (int i = 0; i < 15 * c; ++i) img.data.push_back(static_cast<std::uint8_t>(i * 17));
    write_png8(p, img);
    const image<std::uint8_t> back = read_png8(p);
    CHECK(back.channels == c);
    CHECK(back.data == img.data);
  }
  const std::string p16 = temp("sixteen.png");
  write_png16(p16, image<std::uint16_t>{2, 1, 1, {0, 65535}});
  CHECK(read_png8(p16).data == std::vector<std::uint8_t>{0, 255});
  // the real demo image that ships with the repository
  const image<std::uint8_t> left = read_png8(std::string(SEDLOSS_DEMO_DIR) + "/left.png");
  CHECK(left.width == 256);
  CHECK(left.height == 128);
  CHECK(left.channels == 3);
}

TEST_CASE("PNG: corrupt and truncated files, wrong kinds") {
  const std::string good = temp("good.png");
  write_kitti_disparity(good, image<float>{64, 64, 1, std::vector<float>(64 * 64, 7.5f)});
  const std::vector<std::uint8_t> b = bytes_of(good);
  const std::string p = temp("broken.png");
  write_bytes(p, std::vector<std::uint8_t>(b.begin(),
                                           b.begin() + static_cast<std::ptrdiff_t>(b.size() / 2)));
  expect_io_error(p, [&] { read_kitti_disparity(p); });
  write_bytes(p, std::vector<std::uint8_t>(b.begin(), b.begin() + 30));
  expect_io_error(p, [&] { read_png8(p); });
  write_text(p, "not a png at all");
  expect_io_error(
      p, [&] { read_kitti_disparity(p); }, "not a PNG");
  std::vector<std::uint8_t> flipped = b;
  for (std::size_t i = 40; i < flipped.size(); i += 7) flipped[i] ^= 0x5a;
  write_bytes(p, flipped);
  expect_io_error(p, [&] { read_kitti_disparity(p); });
  const std::string rgb = temp("rgb.png");
  write_png8(rgb, image<std::uint8_t>{2, 2, 3, std::vector<std::uint8_t>(12, 9)});
  expect_io_error(
      rgb, [&] { read_kitti_disparity(rgb); }, "16-bit grayscale");
  expect_io_error(
      temp("none.png"), [&] { read_png8(temp("none.png")); }, "cannot open");
}

TEST_CASE("read_disparity: format by extension, one channel only") {
  const image<float> img = ramp(3, 2, 1);
  write_pfm(temp("d.pfm"), img);
  write_npy(temp("d.npy"), img);
  CHECK(read_disparity(temp("d.pfm")).data == img.data);
  CHECK(read_disparity(temp("d.npy")).data == img.data);
  CHECK(read_disparity(temp("d.npy"), parse_disparity_format("npy")).data == img.data);
  write_pfm(temp("rgb.pfm"), ramp(3, 2, 3));
  expect_io_error(
      temp("rgb.pfm"), [&] { read_disparity(temp("rgb.pfm")); }, "1 channel");
  write_text(temp("d.txt"), "1 2 3");
  expect_io_error(
      temp("d.txt"), [&] { read_disparity(temp("d.txt")); }, "extension");
  CHECK_THROWS_AS(parse_disparity_format("jpeg"), sedloss::invalid_argument);
}

TEST_CASE("NPY and PFM agree with Debian's numpy (when /usr/bin/python3 has numpy)") {
  if (std::system("/usr/bin/python3 -c 'import numpy' >/dev/null 2>&1") != 0) {
    MESSAGE("numpy not available: cross-check skipped");
    return;
  }
  const image<float> img = ramp(7, 5, 1);
  write_npy(temp("ours.npy"), img);
  const std::string script = temp("check.py");
  write_text(
      script,
      "import numpy as np, sys\n"
      "a = np.load(sys.argv[1])\n"
      "assert a.dtype == np.float32 and a.shape == (5, 7), (a.dtype, a.shape)\n"
      "assert float(a[4, 6]) == 0.25 * 34 - 3 and float(a[0, 1]) == 0.25 - 3\n"
      "np.save(sys.argv[2], np.arange(12, dtype='>f8').reshape(3, 4).T)\n"  // (4,3) Fortran, BE
      "np.save(sys.argv[3], np.arange(6, dtype=np.uint16).reshape(2, 3))\n");
  const std::string cmd = "/usr/bin/python3 " + script + " " + temp("ours.npy") + " " +
                          temp("theirs.npy") + " " + temp("theirs_u16.npy");
  REQUIRE(std::system(cmd.c_str()) == 0);
  const image<float> t = read_npy_image(temp("theirs.npy"));
  CHECK(t.height == 4);
  CHECK(t.width == 3);
  CHECK(t.at(2, 1) == 9.0f);  // transposed arange: element (1, 2) = 2·4 + 1
  CHECK(read_npy_image(temp("theirs_u16.npy")).data == std::vector<float>{0, 1, 2, 3, 4, 5});
}

TEST_CASE("PFM: header lines are read as Python's readline-based readers read them") {
  // "\r\n" line ends: the '\r' belongs to the line, the data starts after the third '\n'
  const image<float> img = ramp(5, 3, 1);
  const auto with_header = [&](const std::string& header, const image<float>& im) {
    std::vector<std::uint8_t> b(header.begin(), header.end());
    const std::size_t row = static_cast<std::size_t>(im.width * im.channels);
    for (std::size_t y = static_cast<std::size_t>(im.height); y-- > 0;)  // bottom row first
      for (std::size_t i = 0; i < row; ++i) {
        std::uint32_t u;
        std::memcpy(&u, &im.data[y * row + i], 4);
        for (int s = 0; s < 32; s += 8) b.push_back(static_cast<std::uint8_t>(u >> s));  // LE
      }
    return b;
  };
  const std::string p = temp("crlf.pfm");
  for (const char* header :
       {"Pf\r\n5 3\r\n-1\r\n", "Pf\n5 3\r\n-1.0 \r\n", "Pf \t\n 5\t3 \n-1\n"}) {
    CAPTURE(header);
    write_bytes(p, with_header(header, img));
    const image<float> back = read_pfm(p);
    REQUIRE(back.width == 5);
    REQUIRE(back.height == 3);
    REQUIRE(back.data.size() == img.data.size());
    CHECK(std::memcmp(back.data.data(), img.data.data(), img.data.size() * 4) == 0);  // bit-exact
  }
  const image<float> rgb = ramp(2, 2, 3);
  write_bytes(p, with_header("PF\r\n2 2\r\n-1\r\n", rgb));
  CHECK(std::memcmp(read_pfm(p).data.data(), rgb.data.data(), rgb.data.size() * 4) == 0);
  // malformed lines are refused with what is wrong
  const std::vector<std::uint8_t> data(60, 0);
  const auto refused = [&](const std::string& header, const std::string& why) {
    CAPTURE(header);
    std::vector<std::uint8_t> b(header.begin(), header.end());
    b.insert(b.end(), data.begin(), data.end());
    write_bytes(p, b);
    expect_io_error(
        p, [&] { read_pfm(p); }, why);
  };
  refused("Pf 5 3 -1\n", "bad magic line");
  refused("Pf\r\n5 3 7\r\n-1\r\n", "the size line has 3 fields");
  refused("Pf\r\n5\r\n3\r\n-1\r\n", "the size line has 1 fields");
  refused("Pf\r\n5 3\r\n-1 2\r\n", "the scale line has 2 fields");
  refused("Pf\r\n5 3\r\n\r\n", "the scale line has 0 fields");
  refused("Pf\r\n5 3\r\n-1x\r\n", "scale '-1x'");
  refused("Pf\n" + std::string(300, ' ') + "5 3\n-1\n", "longer than 256 bytes");
  write_text(p, "Pf\r\n5 3\r\n-1");
  expect_io_error(
      p, [&] { read_pfm(p); }, "the scale line has no end");
}

TEST_CASE("declared sizes beyond the limits or other than expected are refused from the header") {
  // A small PNG declaring 16384 x 16384 (2^28 pixels, 512 MiB of 16-bit values): refused before
  // anything is allocated or decoded, naming the file and the declared size.
  const std::string small = temp("small.png");
  write_kitti_disparity(small, image<float>{64, 64, 1, std::vector<float>(64 * 64, 7.5f)});
  const std::vector<std::uint8_t> png = bytes_of(small);
  const std::string p = temp("declared.png");
  write_bytes(p, png_header::with_declared_size(png, 16384, 16384));
  expect_io_error(
      p, [&] { read_kitti_disparity(p); }, "declared image size 16384 x 16384");
  expect_io_error(
      p, [&] { read_png8(p); }, "exceeds the limit of 67108864 pixels");
  write_bytes(p, png_header::with_declared_size(png, 40000, 2));
  expect_io_error(
      p, [&] { read_png16(p); }, "40000 x 2 exceeds the limit of 32768 per side");
  // a size the caller expects: checked from the header of every disparity format
  const expected_size gt{5, 4, "the ground truth gt.pfm"};
  expect_io_error(
      small, [&] { read_kitti_disparity(small, gt); },
      "declared image size 64 x 64 differs from the expected 5 x 4 of the ground "
      "truth gt.pfm");
  CHECK(read_kitti_disparity(small, {64, 64, "x"}).width == 64);
  write_pfm(temp("e.pfm"), ramp(6, 4, 1));
  expect_io_error(
      temp("e.pfm"), [&] { read_disparity(temp("e.pfm"), disparity_format::pfm, gt); },
      "6 x 4 differs from the expected 5 x 4");
  write_npy(temp("e.npy"), ramp(6, 4, 1));
  expect_io_error(
      temp("e.npy"), [&] { read_disparity(temp("e.npy"), disparity_format::automatic, gt); },
      "6 x 4 differs from the expected 5 x 4");
  CHECK(read_npy_image(temp("e.npy"), {6, 4, ""}).data == ramp(6, 4, 1).data);
  // NPY: an image shape beyond the pixel limit is named as such (before the data is looked at)
  const std::string dict = "{'descr': '|u1', 'fortran_order': False, 'shape': (9000, 9000), }\n";
  std::vector<std::uint8_t> b = {
      0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0, static_cast<std::uint8_t>(dict.size()), 0};
  b.insert(b.end(), dict.begin(), dict.end());
  write_bytes(temp("big.npy"), b);
  expect_io_error(
      temp("big.npy"), [&] { read_npy_image(temp("big.npy")); },
      "declared image size 9000 x 9000 (81000000 pixels) exceeds the limit");
  expect_io_error(
      temp("big.npy"), [&] { read_npy(temp("big.npy")); }, "truncated NPY data");
}

TEST_CASE("write_file_atomically: the whole new file or the old one, never a part") {
  const std::string p = temp("atomic.txt");
  write_file_atomically(p, std::string("old content\n"));
  fs::permissions(p, fs::perms::owner_read | fs::perms::owner_write | fs::perms::group_read);
  write_file_atomically(p, std::string("new content\n"));
  CHECK(bytes_of(p) ==
        std::vector<std::uint8_t>{'n', 'e', 'w', ' ', 'c', 'o', 'n', 't', 'e', 'n', 't', '\n'});
  CHECK((fs::status(p).permissions() & fs::perms::all) ==
        (fs::perms::owner_read | fs::perms::owner_write | fs::perms::group_read));
  const auto temporaries = [&] {
    int count = 0;
    for (const auto& e : fs::directory_iterator(temp_dir()))
      count += e.path().filename().string().find(".tmp") != std::string::npos;
    return count;
  };
  // a write that fails half-way (the file size limit, like a full disk) leaves the old file
  struct rlimit old_limit {};
  REQUIRE(getrlimit(RLIMIT_FSIZE, &old_limit) == 0);
  struct rlimit small_limit = old_limit;
  small_limit.rlim_cur = 4096;
  void (*old_handler)(int) = std::signal(SIGXFSZ, SIG_IGN);
  REQUIRE(setrlimit(RLIMIT_FSIZE, &small_limit) == 0);
  bool failed = false;
  try {
    write_file_atomically(p, std::string(100000, 'x'));
  } catch (const sedloss::io_error& e) {
    failed = true;
    CHECK(std::string(e.what()).find(p + ": write error") != std::string::npos);
  }
  REQUIRE(setrlimit(RLIMIT_FSIZE, &old_limit) == 0);
  std::signal(SIGXFSZ, old_handler);
  CHECK(failed);
  CHECK(bytes_of(p).size() == 12);
  CHECK(temporaries() == 0);
  // a directory in the way, or no directory: io_error naming the path, nothing left behind
  fs::create_directories(temp("a_directory"));
  expect_io_error(
      temp("a_directory"), [&] { write_file_atomically(temp("a_directory"), "x"); },
      "cannot replace the file");
  CHECK(fs::is_directory(temp("a_directory")));
  expect_io_error(
      temp("no/such/dir.txt"), [&] { write_file_atomically(temp("no/such/dir.txt"), "x"); },
      "cannot create a temporary file");
  CHECK(temporaries() == 0);
  // the format writers go through it
  write_pfm(p, ramp(2, 2, 1));
  CHECK(read_pfm(p).data == ramp(2, 2, 1).data);
  CHECK(temporaries() == 0);
}

TEST_CASE("NPY float16 ('<f2', '>f2'): normals, subnormals, infinities, NaN") {
  const std::string p = temp("half.npy");
  // binary16 patterns and their values by the IEEE 754 definition
  const std::vector<std::uint16_t> bits{0x3c00, 0xc000, 0x3800, 0x0001, 0x03ff,
                                        0x7bff, 0x7c00, 0xfc00, 0x0000, 0x7e00};
  const std::vector<double> values{
      1.0,       -2.0, 0.5, std::ldexp(1.0, -24), 1023 * std::ldexp(1.0, -24), 65504.0, INFINITY,
      -INFINITY, 0.0,  NAN};
  for (const bool big : {false, true}) {
    const std::string dict = std::string("{'descr': '") + (big ? ">" : "<") +
                             "f2', 'fortran_order': False, 'shape': (2, 5), }\n";
    std::vector<std::uint8_t> b = {
        0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0, static_cast<std::uint8_t>(dict.size()), 0};
    b.insert(b.end(), dict.begin(), dict.end());
    for (std::uint16_t h : bits) {
      const std::uint8_t lo = static_cast<std::uint8_t>(h & 0xff),
                         hi = static_cast<std::uint8_t>(h >> 8);
      b.push_back(big ? hi : lo);
      b.push_back(big ? lo : hi);
    }
    write_bytes(p, b);
    const npy_array a = read_npy(p);
    CHECK(a.dtype == npy_dtype::float16);
    for (std::size_t i = 0; i < values.size(); ++i) {
      CAPTURE(i);
      if (std::isnan(values[i]))
        CHECK(std::isnan(a.data[i]));
      else
        CHECK(a.data[i] == values[i]);
    }
    CHECK(read_npy_image(p).width == 5);
  }
}

TEST_CASE("NPY: an unsupported dtype is refused with a message that fits it") {
  const std::string p = temp("dtype.npy");
  const auto npy = [&](const std::string& descr) {
    const std::string dict =
        "{'descr': '" + descr + "', 'fortran_order': False, 'shape': (2,), }\n";
    std::vector<std::uint8_t> b = {
        0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0, static_cast<std::uint8_t>(dict.size()), 0};
    b.insert(b.end(), dict.begin(), dict.end());
    b.resize(b.size() + 64, 0);
    write_bytes(p, b);
  };
  npy("<c8");
  expect_io_error(
      p, [&] { read_npy(p); }, "complex numbers are not a disparity");
  npy("<f16");
  expect_io_error(
      p, [&] { read_npy(p); }, "floats must be f2, f4 or f8");
  npy("<U4");
  expect_io_error(
      p, [&] { read_npy(p); }, "strings");
}

TEST_CASE("read_png_scalar: 8-bit / 255 and 16-bit / 256 by default, scales, colour refused") {
  const std::string p8 = temp("s8.png"), p16 = temp("s16.png"), rgb = temp("srgb.png");
  write_png8(p8, image<std::uint8_t>{3, 1, 1, {0, 51, 255}});
  write_png16(p16, image<std::uint16_t>{2, 1, 1, {0, 640}});
  write_png8(rgb, image<std::uint8_t>{1, 1, 3, {1, 2, 3}});
  CHECK(read_png_scalar(p8).data == std::vector<float>{0.0f, 0.2f, 1.0f});
  CHECK(read_png_scalar(p16).data == std::vector<float>{0.0f, 2.5f});
  CHECK(read_png_scalar(p8, {256, 3}).data == std::vector<float>{0.0f, 17.0f, 85.0f});
  expect_io_error(
      rgb, [&] { read_png_scalar(rgb); }, "one-channel gray PNG");
  expect_io_error(
      p8,
      [&] {
        read_png_scalar(p8, {}, {4, 1, "the prediction"});
      },
      "4 x 1");
  // Middlebury-style 8-bit ground truth: disparity = value / scale
  CHECK(read_disparity(p8, disparity_format::png8, {}, 3.0).data ==
        std::vector<float>{0.0f, 17.0f, 85.0f});
  CHECK(parse_disparity_format("png8") == disparity_format::png8);
  // as KITTI (16-bit) an 8-bit PNG is refused, and the message names the png8 format
  expect_io_error(
      p8, [&] { read_disparity(p8); }, "png8");
}
