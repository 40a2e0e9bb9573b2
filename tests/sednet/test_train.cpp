// Smoke training: a reduced SEDNet on small synthetic pairs learns (the test EPE falls well
// below the untrained network's), the logs and checkpoints appear, and the LR schedule parses.
#include <doctest/doctest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <sedloss/error.hpp>
#include <string>

#include "evaluate.hpp"
#include "sednet_test_util.hpp"
#include "train.hpp"

using namespace sednet;
using sednet_test::read_text;
using sednet_test::temp_dir;

TEST_CASE("--lrepochs: divide at each listed epoch") {
  const lr_schedule s = parse_lrepochs("10,12,14,16:2");
  CHECK(s.rate(1e-3, 0) == doctest::Approx(1e-3));
  CHECK(s.rate(1e-3, 9) == doctest::Approx(1e-3));
  CHECK(s.rate(1e-3, 10) == doctest::Approx(5e-4));
  CHECK(s.rate(1e-3, 13) == doctest::Approx(2.5e-4));
  CHECK(s.rate(1e-3, 20) == doctest::Approx(6.25e-5));
  CHECK(parse_lrepochs("10:5").rate(1.0, 10) == doctest::Approx(0.2));
  CHECK_THROWS_AS(parse_lrepochs("10,12"), sedloss::invalid_argument);
  CHECK_THROWS_AS(parse_lrepochs("a,b:2"), sedloss::invalid_argument);
}

TEST_CASE("bad training options are rejected before any work") {
  train_options o;
  o.logdir = (std::filesystem::temp_directory_path() / "sednet_bad_options").string();
  o.loss_type = "UC";
  o.net.model = "gwcnet-gc";  // no uncertainty output
  o.net.maxdisp = 16;
  o.net.width_divisor = 4;
  o.crop_w = 32;
  o.crop_h = 16;
  CHECK_THROWS_AS(run_train(o), sedloss::invalid_argument);
  o.net.model = "gwcnet-gcs";
  o.inlier_rule = "medium";
  CHECK_THROWS_AS(run_train(o), sedloss::invalid_argument);
  std::filesystem::remove_all(o.logdir);
}

TEST_CASE("a reduced SEDNet learns on synthetic stereo") {
  temp_dir dir("train");
  train_options o;
  o.net.width_divisor = 4;
  o.net.maxdisp = 16;
  o.crop_w = 64;
  o.crop_h = 32;
  o.batch_size = 2;
  o.lr = 2e-3;
  o.lrepochs = "100:2";
  o.epochs = 1;
  o.synthetic_train = 400;
  o.synthetic_test = 4;
  o.max_steps = 50;
  o.summary_freq = 25;
  o.threads = 1;
  o.sample_images = 1;
  o.progress = false;
  o.seed = 3;
  o.logdir = dir / "run";

  eval_options e;
  e.net = o.net;
  e.synthetic_test = o.synthetic_test;
  e.synthetic_w = o.crop_w;
  e.synthetic_h = o.crop_h;
  e.seed = o.seed;
  e.threads = 1;
  e.progress = false;
  e.sample_images = 1;
  e.out = dir / "before";
  e.random_weights = true;
  REQUIRE(run_eval(e) == 0);  // untrained network (no checkpoint)
  const auto before = nlohmann::json::parse(read_text(dir / "before/metrics.json"));

  REQUIRE(run_train(o) == 0);
  CHECK(std::filesystem::exists(dir / "run/final.ckpt"));
  CHECK(std::filesystem::exists(dir / "run/state.pt"));
  CHECK(std::filesystem::exists(dir / "run/samples/epoch000_0_disp.png"));
  const std::string csv = read_text(dir / "run/scalars.csv");
  CHECK(csv.rfind("step,epoch,lr,loss,epe", 0) == 0);
  CHECK(csv.find("\n50,0,") != std::string::npos);

  e.random_weights = false;
  e.loadckpt = dir / "run/final.ckpt";
  e.out = dir / "after";
  REQUIRE(run_eval(e) == 0);
  const auto after = nlohmann::json::parse(read_text(dir / "after/metrics.json"));
  const double epe_before = before["epe"].get<double>(), epe_after = after["epe"].get<double>();
  MESSAGE("test EPE untrained " << epe_before << " -> trained " << epe_after);
  CHECK(epe_after < 0.6 * epe_before);
  // 50 steps teach the uncertainty head its ranking only partly: the untrained σ ranks worse
  // than chance; after training its AUC relative to a random uncertainty must have improved.
  // (Better than chance takes longer: scripts/demo.sh, 600 steps, reaches 0.57 of random.)
  const double rank_before = before["auc_est"].get<double>() / before["auc_random"].get<double>();
  const double rank_after = after["auc_est"].get<double>() / after["auc_random"].get<double>();
  MESSAGE("AUC est / AUC random: untrained " << rank_before << " -> trained " << rank_after);
  CHECK(rank_after < rank_before);
}
