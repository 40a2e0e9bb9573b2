// `sednet infer` for benchmarks: folders and split files with the network loaded once, PNG / PPM
// / JPEG inputs, NPY / PFM / KITTI PNG outputs, the KITTI submission layout, colour bars;
// `sednet eval --save_test`; the command line's usage errors and suggestions.
#include <doctest/doctest.h>

#include <cmath>
#include <cstdint>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>
#include <sedloss/io/formats.hpp>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "image.hpp"
#include "sednet_test_util.hpp"
#include "visualize.hpp"

// stb_image_write's JPEG encoder, compiled into Debian's libstb (which sednet links).
extern "C" int stbi_write_jpg(const char* filename, int w, int h, int comp, const void* data,
                              int quality);

using namespace sednet_test;

namespace {

/// A 250x119 crop of the demo image (not a multiple of 16: padded, then cropped back).
sedloss::io::image<std::uint8_t> demo_crop(const std::string& side) {
  const auto full = sedloss::io::read_png8(std::string(SEDNET_DEMO_DIR) + "/" + side + ".png");
  REQUIRE(full.channels >= 3);
  sedloss::io::image<std::uint8_t> part;
  part.width = 250;
  part.height = 119;
  part.channels = 3;
  for (int y = 0; y < part.height; ++y)
    for (int x = 0; x < part.width; ++x)
      for (int c = 0; c < 3; ++c) part.data.push_back(full.at(x + 2, y + 4, c));
  return part;
}

/// Binary PPM (P6), written by hand from the format's definition.
void write_ppm(const std::string& path, const sedloss::io::image<std::uint8_t>& img) {
  std::ofstream out(path, std::ios::binary);
  out << "P6\n" << img.width << " " << img.height << "\n255\n";
  out.write(reinterpret_cast<const char*>(img.data.data()),
            static_cast<std::streamsize>(img.data.size()));
}

std::vector<double> npy_values(const std::string& path, std::size_t height, std::size_t width) {
  const auto a = sedloss::io::read_npy(path);
  REQUIRE(a.shape.size() == 2);
  CHECK(a.shape[0] == height);
  CHECK(a.shape[1] == width);
  return a.data;
}

}  // namespace

#ifdef SEDNET_CLI

TEST_CASE("sednet infer: two folders, PNG and PPM, every output format, the KITTI layout") {
  temp_dir dir("infer_batch");
  const std::string cli = SEDNET_CLI;
  fs::create_directories(dir / "L");
  fs::create_directories(dir / "R");
  for (const std::string side : {"left", "right"}) {
    const auto img = demo_crop(side);
    const std::string folder = side == "left" ? "L" : "R";
    sedloss::io::write_png8(dir / (folder + "/000000_10.png"), img);
    if (sednet::reads_jpeg_and_ppm()) write_ppm(dir / (folder + "/000001_10.ppm"), img);
  }
  const std::string net = " --random_weights --reduced --maxdisp 32 --threads 2";
  REQUIRE(run_command(cli + " infer" + net + " --left " + (dir / "L") + " --right " + (dir / "R") +
                          " --out " + (dir / "out") + " --formats npy,pfm,kitti" +
                          " --kitti_submission " + (dir / "sub"),
                      dir / "infer.log") == 0);
  const std::string log = read_text(dir / "infer.log");
  INFO(log);
  CHECK(log.find(sednet::reads_jpeg_and_ppm() ? "2 pair(s)" : "1 pair(s)") != std::string::npos);
  CHECK(log.find("ms per pair in the network") != std::string::npos);

  const auto disp = npy_values(dir / "out/000000_10/disp.npy", 119, 250);
  npy_values(dir / "out/000000_10/log_sigma.npy", 119, 250);
  // PFM: the same values
  const auto pfm = sedloss::io::read_pfm(dir / "out/000000_10/disp.pfm");
  REQUIRE(pfm.width == 250);
  REQUIRE(pfm.height == 119);
  for (std::size_t i = 0; i < disp.size(); ++i) REQUIRE(pfm.data[i] == static_cast<float>(disp[i]));
  // KITTI 16-bit: round(d * 256), 0 where d <= 0; in the folder and in the submission layout
  for (const std::string& kitti :
       {dir / "out/000000_10/disp_kitti.png", dir / "sub/disp_0/000000_10.png"}) {
    INFO(kitti);
    const auto png = sedloss::io::read_png16(kitti);
    REQUIRE(png.width == 250);
    REQUIRE(png.height == 119);
    for (std::size_t i = 0; i < disp.size(); ++i) {
      const double expected =
          disp[i] > 0 ? std::min(65535.0, std::max(1.0, std::round(disp[i] * 256))) : 0;
      REQUIRE(png.data[i] == expected);
    }
  }
  // The colour images have the image's size plus the colour bar below.
  const auto colour = sedloss::io::read_png8(dir / "out/000000_10/disp.png");
  CHECK(colour.width == 250);
  CHECK(colour.height == 119 + sednet::colour_bar_height);
  const auto sigma = sedloss::io::read_png8(dir / "out/000000_10/uncertainty.png");
  CHECK(sigma.height == 119 + sednet::colour_bar_height);
  // The bar runs from the KITTI colour of 0 (black) to that of maxdisp (white).
  const int bar_row = 119 + 5;
  for (int c = 0; c < 3; ++c) {
    CHECK(colour.at(0, bar_row, c) == 0);
    CHECK(colour.at(249, bar_row, c) == 255);
  }

  if (sednet::reads_jpeg_and_ppm()) {
    // PPM is lossless: the same pixels give the same disparities.
    CHECK(npy_values(dir / "out/000001_10/disp.npy", 119, 250) == disp);
    CHECK(fs::exists(dir / "sub/disp_0/000001_10.png"));

    // JPEG input, and a split file relative to --datapath (names: the path with '/' -> '_')
    for (const std::string side : {"left", "right"}) {
      const auto img = demo_crop(side);
      REQUIRE(stbi_write_jpg((dir / (side + ".jpg")).c_str(), img.width, img.height, 3,
                             img.data.data(), 95) != 0);
    }
    std::ofstream(dir / "list.txt") << "# left right\nL/000000_10.png R/000000_10.png\n"
                                    << "left.jpg right.jpg\n";
    REQUIRE(run_command(cli + " infer" + net + " --list " + (dir / "list.txt") + " --datapath " +
                            dir.path.string() + " --out " + (dir / "listed") + " --no_colour",
                        dir / "list.log") == 0);
    CHECK(npy_values(dir / "listed/L_000000_10/disp.npy", 119, 250) == disp);
    npy_values(dir / "listed/left/disp.npy", 119, 250);
    CHECK_FALSE(fs::exists(dir / "listed/left/disp.png"));
  }

  // Usage of the inputs: a folder without partners, a bad format.
  fs::remove(dir / "R/000000_10.png");
  CHECK(run_command(cli + " infer" + net + " --left " + (dir / "L") + " --right " + (dir / "R") +
                        " --out " + (dir / "o2"),
                    dir / "partner.log") == 1);
  CHECK(read_text(dir / "partner.log").find("has no partner") != std::string::npos);
  CHECK(run_command(cli + " infer" + net + " --left " + (dir / "L/000000_10.png") + " --right " +
                        (dir / "L/000000_10.png") + " --formats npy,tiff --out " + (dir / "o3"),
                    dir / "format.log") == 1);
  CHECK(read_text(dir / "format.log").find("'tiff' is not npy, pfm or kitti") != std::string::npos);
}

TEST_CASE("sednet eval --save_test: the saved predictions give the reported EPE again") {
  temp_dir dir("eval_save");
  const std::string cli = SEDNET_CLI;
  REQUIRE(run_command(cli +
                          " eval --random_weights --reduced --maxdisp 32 --threads 2"
                          " --synthetic_test 3 --test_w 64 --test_h 32 --no_progress"
                          " --sample_images 0 --out " +
                          (dir / "eval") + " --save_test " + (dir / "saved"),
                      dir / "eval.log") == 0);
  const std::string log = read_text(dir / "eval.log");
  INFO(log);
  CHECK(log.find("sedloss-eval --list " + (dir / "saved") + "/list.txt") != std::string::npos);
  std::ifstream list(dir / "saved/list.txt");
  std::vector<std::string> lines;
  for (std::string line; std::getline(list, line);) lines.push_back(line);
  REQUIRE(lines.size() == 3);
  // The pooled EPE over 0 < gt < maxdisp, recomputed here from the files.
  double sum = 0;
  std::size_t n = 0;
  for (const std::string& line : lines) {
    std::istringstream fields(line);
    std::string disp, gt, log_sigma;
    fields >> disp >> gt >> log_sigma;
    CHECK(disp.rfind("disp/", 0) == 0);
    CHECK(log_sigma.rfind("log_sigma/", 0) == 0);
    const auto d = npy_values(dir / ("saved/" + disp), 32, 64);
    const auto g = npy_values(dir / ("saved/" + gt), 32, 64);
    npy_values(dir / ("saved/" + log_sigma), 32, 64);
    for (std::size_t i = 0; i < d.size(); ++i) {
      if (!(g[i] > 0 && g[i] < 32)) continue;
      sum += std::fabs(d[i] - g[i]);
      ++n;
    }
  }
  REQUIRE(n > 0);
  const auto metrics = nlohmann::json::parse(read_text(dir / "eval/metrics.json"));
  CHECK(sum / static_cast<double>(n) ==
        doctest::Approx(metrics["epe"].get<double>()).epsilon(1e-5));
}

TEST_CASE("sednet: usage errors exit 2 and name the nearest flag; --help shows the defaults") {
  temp_dir dir("usage");
  const std::string cli = SEDNET_CLI;
  CHECK(run_command(cli + " infer --lodckpt x.ckpt --left a.png --right b.png", dir / "typo.log") ==
        2);
  CHECK(read_text(dir / "typo.log").find("unknown flag --lodckpt; did you mean --loadckpt?") !=
        std::string::npos);
  CHECK(run_command(cli + " train --epochs many", dir / "value.log") == 2);
  CHECK(run_command(cli + " trian --epochs 1", dir / "command.log") == 2);
  CHECK(read_text(dir / "command.log").find("did you mean 'train'?") != std::string::npos);
  CHECK(run_command(cli, dir / "none.log") == 2);
  for (const std::string command : {"train", "eval", "infer", "compare"}) {
    INFO(command);
    REQUIRE(run_command(cli + " " + command + " --help", dir / "help.log") == 0);
    const std::string help = read_text(dir / "help.log");
    // one flag convention: snake_case long flags
    const std::regex flag("--([A-Za-z0-9_-]+)");
    std::set<std::string> seen;
    for (auto it = std::sregex_iterator(help.begin(), help.end(), flag);
         it != std::sregex_iterator(); ++it) {
      const std::string name = (*it)[1];
      seen.insert(name);
      CHECK_MESSAGE(name.find('-') == std::string::npos, "--" << name << " is not snake_case");
    }
    CHECK(seen.count("threads") == 1);
    // every default, also of the options without capture_default_str
    CHECK(help.find("--threads INT=0") != std::string::npos);
  }
  REQUIRE(run_command(cli + " infer --help", dir / "infer.log") == 0);
  CHECK(read_text(dir / "infer.log").find("--formats TEXT=npy") != std::string::npos);
}

#endif

TEST_CASE("quantiles: the values at the ranks q·(n − 1), non-finite values left out") {
  std::vector<float> v;
  for (int i = 100; i >= 0; --i) v.push_back(static_cast<float>(i));
  v.push_back(NAN);
  v.push_back(INFINITY);
  const auto q = sednet::quantiles(v, {0.0, 0.01, 0.5, 0.99, 1.0});
  CHECK(q == std::vector<double>{0, 1, 50, 99, 100});
  CHECK(sednet::quantiles({}, {0.5}) == std::vector<double>{0});
}
