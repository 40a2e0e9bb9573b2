// Data-parallel training over c10d Gloo on loopback: 2 processes with batch 1 each give the
// loss and the gradients of 1 process with the global batch of 2 (global loss statistics,
// summed gradient shares). Checked for the smooth-L1 loss (the whole gradient), for the SEDNet
// loss UC in float32 (the loss, the uncertainty decoder's gradient) and for UC and KG in float64
// (the whole gradient). BatchNorm uses running statistics (--bn_eval) and dropout is off,
// because both are per process by nature (the reference's DataParallel has per-GPU BatchNorm
// too); everything else — sampler, loss reducer, gradient all-reduce — is what is compared.
//
// Why float64 for the whole gradient: the untrained network with --bn_eval (running mean 0,
// variance 1) does not normalise, so the 25 residual blocks blow the features up (std ~7e3 on
// these inputs), the cost volumes reach ~1e7 and the soft-argmax softmax saturates. The true
// gradient below the heads is then tiny (smooth-L1: max 1.4e-9 in float64) and the float32
// backward returns rounding residues of order 1 instead. Those residues repeat bit for bit for
// bit-identical inputs (smooth-L1), but log σ comes from a per-pixel Linear whose GEMM has
// B·H·W rows, so its last bits depend on the batch split, and the residues below the decoder
// differ by O(1) between 1×2 and 2×1 (measured: 0.75–1.8). In float64 they agree to ~5e-9.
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

/// Loss, then gradient entries [first, end) of the dump (first ≥ 1; end 0 = all).
void check_equal(const std::vector<double>& a, const std::vector<double>& b, std::size_t first = 1,
                 std::size_t end = 0) {
  REQUIRE(a.size() > 1000);
  REQUIRE(a.size() == b.size());
  CHECK(a[0] == doctest::Approx(b[0]).epsilon(1e-5));  // loss
  if (end == 0) end = a.size();
  double max_grad = 0, max_diff = 0;
  for (std::size_t i = first; i < end; ++i) {
    max_grad = std::max(max_grad, std::fabs(a[i]));
    max_diff = std::max(max_diff, std::fabs(a[i] - b[i]));
  }
  MESSAGE("loss " << a[0] << " vs " << b[0] << ", max |grad| " << max_grad << ", max |diff| "
                  << max_diff);
  CHECK(max_grad > 0);
  CHECK(max_diff <= 1e-5 * std::max(1.0, max_grad));
}

struct two_runs {
  std::vector<double> one, two;
};

/// 1 process with batch 2 and 2 processes (--launch, file store) with batch 1, one step each.
two_runs run_both(const temp_dir& dir, const std::string& extra) {
  const std::string cli = SEDNET_CLI;
  REQUIRE(run_command(cli + common + extra + " --batch_size 2 --dump_step " + (dir / "one.bin") +
                          " --logdir " + (dir / "one"),
                      dir / "one.log") == 0);
  REQUIRE(run_command(cli + common + extra + " --batch_size 1 --launch 2 --dump_step " +
                          (dir / "two.bin") + " --logdir " + (dir / "two"),
                      dir / "two.log") == 0);
  INFO(read_text(dir / "two.log"));
  CHECK(fs::exists(dir / "two/final.ckpt"));  // rank 0 checkpoints
  return {read_dump(dir / "one.bin"), read_dump(dir / "two.bin")};
}

// The uncertainty decoder's 190 parameters come last in the parameter order.
constexpr std::size_t decoder_parameters = 190;

}  // namespace

TEST_CASE("2 Gloo processes (file store) = 1 process with the global batch: smooth-L1") {
  temp_dir dir("dist_sl1");
  const auto r = run_both(dir, " --loss_type smooth_l1");
  check_equal(r.one, r.two);
}

/// The UC runs, made once for the two test cases that read them.
const two_runs& uc_runs() {
  static temp_dir dir("dist_uc");
  static const two_runs r = run_both(dir, " --loss_type UC");
  return r;
}

TEST_CASE("2 Gloo processes = 1 process with the global batch: UC loss and decoder gradient") {
  const auto& r = uc_runs();
  REQUIRE(r.one.size() > decoder_parameters);
  check_equal(r.one, r.two, r.one.size() - decoder_parameters);
}

TEST_CASE(
    "2 Gloo processes = 1 process with the global batch: UC and KG, whole gradient, float64") {
  for (const std::string loss : {"UC", "KG"}) {
    CAPTURE(loss);
    temp_dir dir("dist_f64_" + loss);
    const auto r = run_both(dir, " --float64 --loss_type " + loss);
    check_equal(r.one, r.two);
  }
}

TEST_CASE("2 Gloo processes over a TCP store on loopback; per-rank statistics differ") {
  temp_dir dir("dist_tcp");
  const std::string cli = SEDNET_CLI;
  const std::string url = "tcp://127.0.0.1:" + std::to_string(20000 + ::getpid() % 20000);
  const std::string args = cli + common + " --batch_size 1 --world_size 2 --dist_url " + url +
                           " --logdir " + (dir / "tcp") + " --dump_step " + (dir / "tcp.bin");
  const pid_t r0 = spawn(split(args + " --rank 0"), dir / "r0.log");
  const pid_t r1 = spawn(split(args + " --rank 1"), dir / "r1.log");
  const int s0 = wait_for(r0), s1 = wait_for(r1);
  INFO(read_text(dir / "r0.log") << read_text(dir / "r1.log"));
  REQUIRE(s0 == 0);
  REQUIRE(s1 == 0);
  REQUIRE(run_command(cli + common + " --batch_size 2 --dump_step " + (dir / "one.bin") +
                          " --logdir " + (dir / "one"),
                      dir / "one.log") == 0);
  check_equal(read_dump(dir / "one.bin"), read_dump(dir / "tcp.bin"),
              read_dump(dir / "one.bin").size() - decoder_parameters);

  // Per-rank statistics: each rank's loss is its own half's, so rank 0's loss differs.
  REQUIRE(run_command(cli + common +
                          " --batch_size 1 --launch 2 --per_rank_statistics --dump_step " +
                          (dir / "local.bin") + " --logdir " + (dir / "local"),
                      dir / "local.log") == 0);
  const auto local = read_dump(dir / "local.bin");
  REQUIRE(!local.empty());
  CHECK(std::fabs(local[0] - read_dump(dir / "one.bin")[0]) > 1e-6);
}

#else
TEST_CASE("distributed tests need the sednet binary") {
  MESSAGE("SEDNET_CLI not defined: skipped");
}
#endif
