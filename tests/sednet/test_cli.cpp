// `sednet infer` end to end on the demo pair (data/sednet-demo): an untrained network and a
// checkpoint written by `sednet train`; output files, shapes, padding to a multiple of 16 and
// cropping back; clear errors for bad input.
#include <doctest/doctest.h>
#include <sys/stat.h>

#include <cmath>
#include <cstdlib>
#include <sedloss/io/formats.hpp>
#include <string>

#include "sednet_test_util.hpp"

#ifdef SEDNET_CLI

using namespace sednet_test;

namespace {

/// The demo pair ships with the repository (data/sednet-demo): its absence is a failure.
std::string demo_dir() {
  const std::string demo = SEDNET_DEMO_DIR;
  REQUIRE_MESSAGE(fs::exists(demo + "/left.png"), "demo pair missing in " << demo);
  return demo;
}

void check_map(const std::string& path, std::size_t height, std::size_t width) {
  const auto a = sedloss::io::read_npy(path);
  REQUIRE(a.shape.size() == 2);
  CHECK(a.shape[0] == height);
  CHECK(a.shape[1] == width);
  CHECK(a.dtype == sedloss::io::npy_dtype::float32);
  for (double v : a.data) REQUIRE(std::isfinite(v));
}

}  // namespace

TEST_CASE("sednet infer: untrained SEDNet on the demo pair") {
  const std::string demo = demo_dir();
  temp_dir dir("cli");
  const std::string cli = SEDNET_CLI;
  const std::string out = dir / "untrained";
  REQUIRE(run_command(cli + " infer --reduced --maxdisp 64 --threads 2 --left " + demo +
                          "/left.png --right " + demo + "/right.png --out " + out,
                      dir / "log") == 0);
  const auto left = sedloss::io::read_png8(demo + "/left.png");
  check_map(out + "/disp.npy", static_cast<std::size_t>(left.height),
            static_cast<std::size_t>(left.width));
  check_map(out + "/log_sigma.npy", static_cast<std::size_t>(left.height),
            static_cast<std::size_t>(left.width));
  CHECK(fs::exists(out + "/disp.png"));
  CHECK(fs::exists(out + "/uncertainty.png"));
  const auto png = sedloss::io::read_png8(out + "/disp.png");
  CHECK(png.width == left.width);
  CHECK(png.height == left.height);
}

TEST_CASE("sednet infer: a trained checkpoint, an image size that needs padding, GwcNet-gc") {
  const std::string demo = demo_dir();
  temp_dir dir("cli_ckpt");
  const std::string cli = SEDNET_CLI;
  // A 250x119 crop of the demo pair: padded to 256x128 (top and right), cropped back.
  for (const std::string side : {"left", "right"}) {
    const auto full = sedloss::io::read_png8(demo + "/" + side + ".png");
    sedloss::io::image<std::uint8_t> part;
    part.width = 250;
    part.height = 119;
    part.channels = full.channels;
    for (int y = 0; y < part.height; ++y)
      for (int x = 0; x < part.width; ++x)
        for (int c = 0; c < full.channels; ++c) part.data.push_back(full.at(x + 3, y + 5, c));
    sedloss::io::write_png8(dir / (side + ".png"), part);
  }
  REQUIRE(
      run_command(cli +
                      " train --reduced --maxdisp 32 --crop_w 64 --crop_h 32 --synthetic_train 8"
                      " --epochs 1 --max_steps 2 --no_eval --no_progress --threads 2 --logdir " +
                      (dir / "run"),
                  dir / "train.log") == 0);
  REQUIRE(fs::exists(dir / "run/final.ckpt"));
  const std::string out = dir / "trained";
  REQUIRE(run_command(cli + " infer --reduced --maxdisp 32 --threads 2 --loadckpt " +
                          (dir / "run/final.ckpt") + " --left " + (dir / "left.png") + " --right " +
                          (dir / "right.png") + " --out " + out,
                      dir / "infer.log") == 0);
  check_map(out + "/disp.npy", 119, 250);
  check_map(out + "/log_sigma.npy", 119, 250);

  // GwcNet-gc: no uncertainty, no log_sigma.npy.
  const std::string gc = dir / "gc";
  REQUIRE(run_command(cli + " infer --model gwcnet-gc --reduced --maxdisp 32 --threads 2 --left " +
                          (dir / "left.png") + " --right " + (dir / "right.png") + " --out " + gc,
                      dir / "gc.log") == 0);
  check_map(gc + "/disp.npy", 119, 250);
  CHECK_FALSE(fs::exists(gc + "/log_sigma.npy"));

  // A checkpoint of another width does not load silently.
  CHECK(run_command(cli + " infer --maxdisp 32 --threads 2 --loadckpt " + (dir / "run/final.ckpt") +
                        " --left " + (dir / "left.png") + " --right " + (dir / "right.png") +
                        " --out " + (dir / "bad"),
                    dir / "bad.log") == 1);
}

TEST_CASE("sednet infer: a missing image is a clear error") {
  temp_dir dir("cli_err");
  const std::string cli = SEDNET_CLI;
  CHECK(run_command(cli + " infer --reduced --left " + (dir / "nope.png") + " --right " +
                        (dir / "nope.png") + " --out " + (dir / "o"),
                    dir / "log") == 1);
  CHECK(read_text(dir / "log").find("nope.png") != std::string::npos);
}

TEST_CASE("sednet infer: a FIFO as input is refused at once, not waited on") {
  temp_dir dir("cli_fifo");
  const std::string cli = SEDNET_CLI;
  const std::string fifo = dir / "left.png";
  REQUIRE(::mkfifo(fifo.c_str(), 0600) == 0);
  // `timeout` turns a hang into status 124; the reader must fail on its own.
  const std::string demo = demo_dir();
  CHECK(run_command("timeout 60 " + cli + " infer --reduced --threads 1 --left " + fifo +
                        " --right " + demo + "/right.png --out " + (dir / "o"),
                    dir / "log") == 1);
  const std::string log = read_text(dir / "log");
  INFO(log);
  CHECK(log.find(fifo + ": is not a regular file") != std::string::npos);
}

TEST_CASE("sednet infer: a pair above the memory limit is refused with the estimate") {
  temp_dir dir("cli_memory");
  const std::string cli = SEDNET_CLI;
  const std::string demo = demo_dir();
  // 256x128 at maxdisp 192: 256 MiB + 32 B x 192 x 256 x 128 = 0.44 GiB > 0.3 GiB.
  CHECK(run_command(cli + " infer --threads 1 --max_memory_gb 0.3 --left " + demo +
                        "/left.png --right " + demo + "/right.png --out " + (dir / "o"),
                    dir / "log") == 1);
  const std::string log = read_text(dir / "log");
  INFO(log);
  CHECK(log.find("needs about 0.4 GiB") != std::string::npos);
  CHECK(log.find("0.3 GiB of --max_memory_gb") != std::string::npos);
  CHECK(!fs::exists(dir / "o/disp.npy"));
}

#else
TEST_CASE("CLI tests need the sednet binary") { MESSAGE("SEDNET_CLI not defined: skipped"); }
#endif
