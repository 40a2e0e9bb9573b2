// Data-parallel training over c10d Gloo on loopback: 2 processes with batch 1 each give the
// loss and the gradients of 1 process with the global batch of 2 (global loss statistics,
// summed gradient shares). BatchNorm uses running statistics (--bn_eval) and dropout is off,
// because both are per process by nature (the reference's DataParallel has per-GPU BatchNorm
// too); everything else — sampler, loss reducer, gradient all-reduce — is what is compared.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <string>
#include <vector>

#include "sednet_test_util.hpp"

#ifdef SEDNET_CLI

using namespace sednet_test;

namespace {

const std::string common =
    " train --reduced --maxdisp 16 --crop_w 64 --crop_h 32 --synthetic_train 64 --epochs 1"
    " --max_steps 1 --bn_eval --dropout 0 --no_eval --no_progress --threads 1 --seed 13";

/// The --dump_step file: loss, then the flattened gradient (float64).
std::vector<double> read_dump(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::vector<double> v;
  double x;
  while (in.read(reinterpret_cast<char*>(&x), sizeof x)) v.push_back(x);
  return v;
}

void check_equal(const std::vector<double>& a, const std::vector<double>& b) {
  REQUIRE(a.size() > 1000);
  REQUIRE(a.size() == b.size());
  CHECK(a[0] == doctest::Approx(b[0]).epsilon(1e-5));  // loss
  double max_grad = 0, max_diff = 0;
  for (std::size_t i = 1; i < a.size(); ++i) {
    max_grad = std::max(max_grad, std::fabs(a[i]));
    max_diff = std::max(max_diff, std::fabs(a[i] - b[i]));
  }
  MESSAGE("loss " << a[0] << " vs " << b[0] << ", max |grad| " << max_grad << ", max |diff| " << max_diff);
  CHECK(max_grad > 0);
  CHECK(max_diff <= 1e-5 * std::max(1.0, max_grad));
}

}  // namespace

TEST_CASE("2 Gloo processes (file store) = 1 process with the global batch") {
  temp_dir dir("dist");
  const std::string cli = SEDNET_CLI;
  REQUIRE(run_command(cli + common + " --batch_size 2 --dump_step " + (dir / "one.bin") + " --logdir " +
                          (dir / "one"),
                      dir / "one.log") == 0);
  REQUIRE(run_command(cli + common + " --batch_size 1 --launch 2 --dump_step " + (dir / "two.bin") +
                          " --logdir " + (dir / "two"),
                      dir / "two.log") == 0);
  INFO(read_text(dir / "two.log"));
  check_equal(read_dump(dir / "one.bin"), read_dump(dir / "two.bin"));
  CHECK(fs::exists(dir / "two/final.ckpt"));  // rank 0 checkpoints
}

TEST_CASE("2 Gloo processes over a TCP store on loopback; per-rank statistics differ") {
  temp_dir dir("dist_tcp");
  const std::string cli = SEDNET_CLI;
  const std::string url = "tcp://127.0.0.1:" + std::to_string(20000 + ::getpid() % 20000);
  const std::string args = cli + common + " --batch_size 1 --world_size 2 --dist_url " + url + " --logdir " +
                           (dir / "tcp") + " --dump_step " + (dir / "tcp.bin");
  const pid_t r0 = spawn(split(args + " --rank 0"), dir / "r0.log");
  const pid_t r1 = spawn(split(args + " --rank 1"), dir / "r1.log");
  const int s0 = wait_for(r0), s1 = wait_for(r1);
  INFO(read_text(dir / "r0.log") << read_text(dir / "r1.log"));
  REQUIRE(s0 == 0);
  REQUIRE(s1 == 0);
  REQUIRE(run_command(cli + common + " --batch_size 2 --dump_step " + (dir / "one.bin") + " --logdir " +
                          (dir / "one"),
                      dir / "one.log") == 0);
  check_equal(read_dump(dir / "one.bin"), read_dump(dir / "tcp.bin"));

  // Per-rank statistics: each rank's loss is its own half's, so rank 0's loss differs.
  REQUIRE(run_command(cli + common + " --batch_size 1 --launch 2 --per_rank_statistics --dump_step " +
                          (dir / "local.bin") + " --logdir " + (dir / "local"),
                      dir / "local.log") == 0);
  const auto local = read_dump(dir / "local.bin");
  REQUIRE(!local.empty());
  CHECK(std::fabs(local[0] - read_dump(dir / "one.bin")[0]) > 1e-6);
}

#else
TEST_CASE("distributed tests need the sednet binary") { MESSAGE("SEDNET_CLI not defined: skipped"); }
#endif
