// `sednet infer` end to end on the demo pair (data/sednet-demo): an untrained network and a
// checkpoint written by `sednet train`; output files, shapes, padding to a multiple of 16 and
// cropping back; clear errors for bad input. Checkpoints that carry their architecture, devices,
// the env:// rendezvous and the TensorBoard event files.
#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <sedloss/io/formats.hpp>
#include <string>

#include "checkpoint.hpp"
#include "model.hpp"
#include "sednet_test_util.hpp"
#include "support/torch_doctest.hpp"
#include "visualize.hpp"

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
  REQUIRE(run_command(cli + " infer --random_weights --reduced --maxdisp 64 --threads 2 --left " +
                          demo + "/left.png --right " + demo + "/right.png --out " + out,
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
  CHECK(png.height == left.height + sednet::colour_bar_height);  // the colour bar below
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
  REQUIRE(run_command(cli +
                          " infer --random_weights --model gwcnet-gc --reduced --maxdisp 32 "
                          "--threads 2 --left " +
                          (dir / "left.png") + " --right " + (dir / "right.png") + " --out " + gc,
                      dir / "gc.log") == 0);
  check_map(gc + "/disp.npy", 119, 250);
  CHECK_FALSE(fs::exists(gc + "/log_sigma.npy"));

  // The checkpoint says which network it holds: no architecture flags needed ...
  const std::string pair = " --left " + (dir / "left.png") + " --right " + (dir / "right.png");
  const std::string ckpt = " --loadckpt " + (dir / "run/final.ckpt");
  REQUIRE(run_command(cli + " infer --threads 2" + ckpt + pair + " --out " + (dir / "plain"),
                      dir / "plain.log") == 0);
  check_map(dir / "plain/log_sigma.npy", 119, 250);
  CHECK(read_text(dir / "plain.log").find("gwcnet-gcs (width_divisor 4, maxdisp 32)") !=
        std::string::npos);
  // ... and a flag that contradicts it is an error naming both values.
  struct contradiction {
    std::string flags, message;
  };
  for (const contradiction& c :
       {contradiction{"--width_divisor 1", "--width_divisor 1 contradicts the checkpoint '" +
                                               (dir / "run/final.ckpt") +
                                               "', which holds width_divisor 4"},
        contradiction{"--maxdisp 64", "--maxdisp 64 contradicts the checkpoint '" +
                                          (dir / "run/final.ckpt") + "', which holds maxdisp 32"},
        contradiction{"--model gwcnet-gc", "--model gwcnet-gc contradicts the checkpoint '" +
                                               (dir / "run/final.ckpt") +
                                               "', which holds a gwcnet-gcs"}}) {
    INFO(c.flags);
    CHECK(
        run_command(cli + " infer --threads 2 " + c.flags + ckpt + pair + " --out " + (dir / "bad"),
                    dir / "bad.log") == 1);
    const std::string log = read_text(dir / "bad.log");
    INFO(log);
    CHECK(log.find(c.message) != std::string::npos);
  }
  // Flags that agree with the file are fine.
  CHECK(run_command(cli + " infer --threads 2 --reduced --maxdisp 32 --model gwcnet-gcs" + ckpt +
                        pair + " --out " + (dir / "agree"),
                    dir / "agree.log") == 0);

  // The resume state where a checkpoint belongs: the message names the file to give.
  CHECK(run_command(cli + " infer --threads 2 --loadckpt " + (dir / "run/state.pt") + pair +
                        " --out " + (dir / "state"),
                    dir / "state.log") == 1);
  CHECK(read_text(dir / "state.log").find("give " + (dir / "run/final.ckpt") + " instead") !=
        std::string::npos);
}

TEST_CASE("sednet infer / eval: a reference checkpoint (no architecture entries) takes the flags") {
  const std::string demo = demo_dir();
  temp_dir dir("cli_reference");
  const std::string cli = SEDNET_CLI;
  // What the reference writes: {'epoch', 'model'} only.
  torch::manual_seed(5);
  sednet::GwcNet net(sednet::reduced_config("gwcnet-gcs", 32));
  sednet::save_model_checkpoint(dir / "reference.ckpt", *net, 0);
  const std::string pair = " --left " + demo + "/left.png --right " + demo + "/right.png";
  const std::string ckpt = " --loadckpt " + (dir / "reference.ckpt");
  CHECK(run_command(cli + " infer --threads 2 --reduced --maxdisp 32" + ckpt + pair + " --out " +
                        (dir / "ok"),
                    dir / "ok.log") == 0);
  check_map(dir / "ok/disp.npy", 128, 256);
  // without the flags, the defaults (the published width) do not match the weights
  CHECK(run_command(cli + " infer --threads 2" + ckpt + pair + " --out " + (dir / "wide"),
                    dir / "wide.log") == 1);
  CHECK(
      read_text(dir / "wide.log").find("has shape [8, 3, 3, 3], the model expects [32, 3, 3, 3]") !=
      std::string::npos);
  CHECK(run_command(cli +
                        " eval --threads 2 --reduced --maxdisp 32 --synthetic_test 1 --test_w 64"
                        " --test_h 32 --no_progress --sample_images 0" +
                        ckpt + " --out " + (dir / "eval"),
                    dir / "eval.log") == 0);
  CHECK(fs::exists(dir / "eval/metrics.json"));
}

TEST_CASE("sednet infer / eval without --loadckpt: an error unless --random_weights") {
  const std::string demo = demo_dir();
  temp_dir dir("cli_nockpt");
  const std::string cli = SEDNET_CLI;
  CHECK(run_command(cli + " infer --reduced --left " + demo + "/left.png --right " + demo +
                        "/right.png --out " + (dir / "o"),
                    dir / "infer.log") == 1);
  CHECK(read_text(dir / "infer.log").find("infer: no --loadckpt given") != std::string::npos);
  CHECK(read_text(dir / "infer.log").find("--random_weights") != std::string::npos);
  CHECK(!fs::exists(dir / "o/disp.npy"));
  CHECK(run_command(cli +
                        " eval --reduced --maxdisp 32 --synthetic_test 1 --test_w 64 --test_h 32"
                        " --out " +
                        (dir / "e"),
                    dir / "eval.log") == 1);
  CHECK(read_text(dir / "eval.log").find("eval: no --loadckpt given") != std::string::npos);
}

TEST_CASE("sednet --device: cpu always works; cuda without CUDA is an error naming the flag") {
  const std::string demo = demo_dir();
  temp_dir dir("cli_device");
  const std::string cli = SEDNET_CLI;
  const std::string infer = cli + " infer --random_weights --reduced --maxdisp 32 --threads 1" +
                            " --left " + demo + "/left.png --right " + demo + "/right.png --out ";
  REQUIRE(run_command(infer + (dir / "cpu") + " --device cpu", dir / "cpu.log") == 0);
  CHECK(read_text(dir / "cpu.log").find(" on cpu") != std::string::npos);
  // the default is printed; without a CUDA device it is the CPU
  REQUIRE(run_command(infer + (dir / "default"), dir / "default.log") == 0);
  const bool cuda = torch::cuda::is_available();
  CHECK(read_text(dir / "default.log").find(cuda ? " on cuda:0" : " on cpu") != std::string::npos);
  CHECK(run_command(infer + (dir / "bad") + " --device tpu", dir / "bad.log") == 1);
  CHECK(read_text(dir / "bad.log").find("--device 'tpu' must be cpu, cuda or cuda:N") !=
        std::string::npos);
  if (cuda) return;  // the rest is about a LibTorch or a machine without CUDA
  for (const std::string device : {"cuda", "cuda:1"}) {
    INFO(device);
    CHECK(run_command(infer + (dir / "cuda") + " --device " + device, dir / "cuda.log") == 1);
    CHECK(read_text(dir / "cuda.log")
              .find("--device " + device +
                    ": this sednet's LibTorch has no "
                    "CUDA, or no CUDA device is present") != std::string::npos);
  }
  CHECK(run_command(cli +
                        " train --reduced --maxdisp 32 --crop_w 64 --crop_h 32 --max_steps 1"
                        " --no_eval --no_progress --device cuda --logdir " +
                        (dir / "run"),
                    dir / "train.log") == 1);
  CHECK(read_text(dir / "train.log").find("--device cuda: ") != std::string::npos);
  CHECK(!fs::exists(dir / "run/final.ckpt"));
}

TEST_CASE("sednet infer: a missing image is a clear error") {
  temp_dir dir("cli_err");
  const std::string cli = SEDNET_CLI;
  CHECK(run_command(cli + " infer --random_weights --reduced --left " + (dir / "nope.png") +
                        " --right " + (dir / "nope.png") + " --out " + (dir / "o"),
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
  CHECK(run_command("timeout 60 " + cli + " infer --random_weights --reduced --threads 1 --left " +
                        fifo + " --right " + demo + "/right.png --out " + (dir / "o"),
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
  CHECK(run_command(cli + " infer --random_weights --threads 1 --max_memory_gb 0.3 --left " + demo +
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

#ifdef SEDNET_CLI
TEST_CASE("sednet train --dist_url env://: the rendezvous from torchrun's variables") {
  using namespace sednet_test;
  temp_dir dir("cli_env");
  const std::string cli = SEDNET_CLI;
  const std::string train =
      " train --reduced --maxdisp 16 --crop_w 32 --crop_h 16 --batch_size 1"
      " --synthetic_train 8 --epochs 1 --max_steps 2 --no_eval --no_progress"
      " --threads 1 --dist_url env:// --logdir " +
      (dir / "run");
  // a missing variable is named
  CHECK(run_command("env -u WORLD_SIZE RANK=0 MASTER_ADDR=127.0.0.1 MASTER_PORT=1 " + cli + train,
                    dir / "missing.log") == 1);
  CHECK(read_text(dir / "missing.log").find("needs the environment variable WORLD_SIZE") !=
        std::string::npos);
  CHECK(run_command("env WORLD_SIZE=2 RANK=x MASTER_ADDR=127.0.0.1 MASTER_PORT=1 " + cli + train,
                    dir / "bad.log") == 1);
  CHECK(read_text(dir / "bad.log").find("RANK='x' is not a non-negative integer") !=
        std::string::npos);
  // two processes meet through MASTER_ADDR:MASTER_PORT
  const std::string port = std::to_string(20000 + ::getpid() % 20000);
  const std::string env = "WORLD_SIZE=2 MASTER_ADDR=127.0.0.1 MASTER_PORT=" + port;
  REQUIRE(run_command("sh -c 'env " + env + " RANK=1 LOCAL_RANK=1 " + cli + train + " > " +
                          (dir / "rank1.log") + " 2>&1 & env " + env + " RANK=0 LOCAL_RANK=0 " +
                          cli + train + "; status=$?; wait $! || status=1; exit $status'",
                      dir / "rank0.log") == 0);
  const std::string log = read_text(dir / "rank0.log");
  INFO(log);
  CHECK(log.find("2 process(es)") != std::string::npos);
  CHECK(fs::exists(dir / "run/final.ckpt"));
}
#endif

#ifdef SEDNET_CLI
TEST_CASE("sednet train: TensorBoard events beside scalars.csv, decoded by python3-protobuf") {
  using namespace sednet_test;
  if (std::system("/usr/bin/python3 -c 'import google.protobuf' > /dev/null 2>&1") != 0) {
    MESSAGE("skipped: /usr/bin/python3 cannot import google.protobuf (python3-protobuf)");
    return;
  }
  temp_dir dir("cli_tensorboard");
  const std::string cli = SEDNET_CLI;
  REQUIRE(run_command(cli +
                          " train --reduced --maxdisp 16 --crop_w 32 --crop_h 16 --batch_size 1"
                          " --synthetic_train 6 --synthetic_test 2 --epochs 2 --summary_freq 2"
                          " --no_progress --threads 1 --sample_images 0 --logdir " +
                          (dir / "run"),
                      dir / "train.log") == 0);
  std::string events;
  for (const auto& entry : fs::directory_iterator(dir / "run"))
    if (entry.path().filename().string().rfind("events.out.tfevents.", 0) == 0)
      events = entry.path().string();
  REQUIRE_MESSAGE(!events.empty(), "no events.out.tfevents.* in the log folder");
  const std::string script = (fs::path(__FILE__).parent_path() / "tensorboard_decode.py").string();
  REQUIRE(run_command("/usr/bin/python3 " + script + " " + events + " " + (dir / "run/scalars.csv"),
                      dir / "decode.log") == 0);
  const std::string tags = read_text(dir / "decode.log");
  INFO(tags);
  for (const char* tag :
       {"train/loss", "train/epe", "train/d1", "train/lr", "fulltest/epe", "fulltest/d1"})
    CHECK(tags.find(tag) != std::string::npos);
}
#endif
