// `sednet train --loss_impl autograd` (the reference's autograd formulation of the loss) gives
// the fused loss's value and parameter gradients for one step of a tiny model, for each loss
// type; `--profile` prints every stage of every step and the summary table.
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
    " train --reduced --maxdisp 16 --crop_w 64 --crop_h 32 --synthetic_train 16 --epochs 1"
    " --batch_size 2 --no_eval --no_progress --threads 1 --seed 5";

/// One step with each implementation; the loss and the gradients within `tolerance` (relative
/// to the largest gradient, and to the loss).
void check_same_step(const std::string& extra, double tolerance) {
  temp_dir dir("loss_impl");
  const std::string cli = SEDNET_CLI;
  for (const char* impl : {"fused", "autograd"}) {
    const std::string name = impl;
    REQUIRE(run_command(cli + common + extra + " --max_steps 1 --loss_impl " + name + " --logdir " +
                            (dir / name) + " --dump_step " + (dir / name + ".bin"),
                        dir / (name + ".log")) == 0);
  }
  const auto fused = read_dump(dir / "fused.bin"), autograd = read_dump(dir / "autograd.bin");
  REQUIRE(fused.size() > 1000);
  REQUIRE(fused.size() == autograd.size());
  double max_grad = 0, max_diff = 0;
  for (std::size_t i = 1; i < fused.size(); ++i) {
    max_grad = std::max(max_grad, std::fabs(fused[i]));
    max_diff = std::max(max_diff, std::fabs(fused[i] - autograd[i]));
  }
  MESSAGE(extra << ": loss " << fused[0] << " vs " << autograd[0] << ", max |grad| " << max_grad
                << ", max |diff| " << max_diff);
  CHECK(std::isfinite(fused[0]));
  CHECK(fused[0] == doctest::Approx(autograd[0]).epsilon(tolerance));
  CHECK(max_grad > 0);
  CHECK(max_diff <= tolerance * max_grad);
}

}  // namespace

TEST_CASE("--loss_impl autograd: the fused loss's value and gradients (float64)") {
  // In float64 both compute the same formulas to rounding; but the reference's float32 bin
  // centres (kept by both) round ∂L/∂C_j to float32 in autograd, which the fused gradient does
  // not (sed_loss.hpp, float32_centres): ~1e-8 relative wherever the KL enters.
  for (const char* extra : {" --loss_type UC", " --loss_type UC --mask hard --inliers 2",
                            " --loss_type UC --bin_scale line --n_bins 7"})
    check_same_step(std::string(extra) + " --float64", 1e-7);
  for (const char* extra :
       {" --loss_type KG --mask none", " --loss_type KG --mask hard", " --loss_type smooth_l1"})
    check_same_step(std::string(extra) + " --float64", 1e-12);
}

TEST_CASE("--loss_impl autograd: the fused loss's value and gradients (float32)") {
  // float32: the fused kernels accumulate in double (and tabulate histograms), autograd in float.
  check_same_step(" --loss_type UC", 1e-4);
}

TEST_CASE("--loss_impl autograd refuses what it does not implement") {
  temp_dir dir("loss_impl_bad");
  const std::string cli = SEDNET_CLI;
  CHECK(run_command(cli + common +
                        " --max_steps 1 --loss_impl autograd --lambda_auc 0.1 --logdir " +
                        (dir / "run"),
                    dir / "log") != 0);
  CHECK(read_text(dir / "log").find("lambda_auc") != std::string::npos);
}

TEST_CASE("--profile prints every stage of every step and a summary") {
  temp_dir dir("profile");
  const std::string cli = SEDNET_CLI;
  REQUIRE(run_command(cli + common + " --max_steps 3 --profile --logdir " + (dir / "run"),
                      dir / "log") == 0);
  const std::string log = read_text(dir / "log");
  const std::vector<std::string> stages{"data",     "forward",   "loss",
                                        "backward", "optimizer", "other"};
  for (int step = 1; step <= 3; ++step) {
    const std::string head = "profile step " + std::to_string(step) + ":";
    const auto at = log.find(head);
    REQUIRE_MESSAGE(at != std::string::npos, head << " missing in\n" << log);
    const std::string line = log.substr(at, log.find('\n', at) - at);
    for (const std::string& s : stages)
      CHECK_MESSAGE(line.find(" " + s + " ") != std::string::npos, s << " missing in " << line);
    CHECK(line.find(" ms (") != std::string::npos);
  }
  const auto table = log.find("profile: 2 step(s) after the first");
  REQUIRE_MESSAGE(table != std::string::npos, log);
  for (const std::string& s : stages)
    CHECK_MESSAGE(log.find("\n  " + s + " ", table) != std::string::npos, s << " row missing");
  CHECK(log.find("\n  step ", table) != std::string::npos);
  // Without --profile nothing of it (the temporary folder's name has "profile" in it).
  REQUIRE(run_command(cli + common + " --max_steps 1 --logdir " + (dir / "plain"),
                      dir / "plain.log") == 0);
  CHECK(read_text(dir / "plain.log").find("profile step") == std::string::npos);
}

#endif  // SEDNET_CLI
