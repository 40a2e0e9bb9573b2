// LAF-Net: state-dict names, order and shapes against the reference list, parameter count,
// initialisation, the forward pass against an independent functional implementation
// (lafnet_reference.py, python3-torch) in eval and training mode, weights exchanged with Python as
// plain state-dict files, the inputs built from GwcNet, and the BCE loss.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sedloss/error.hpp>
#include <sedloss/io/formats.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "checkpoint.hpp"
#include "lafnet.hpp"
#include "model.hpp"
#include "reference_lists.hpp"
#include "sednet_test_util.hpp"
#include "support/torch_doctest.hpp"

namespace {

/// Random BatchNorm affine parameters and running statistics, and a scale head that varies per
/// pixel (at initialisation it is the constant 1), so that every path of the forward matters.
void randomise(sednet::LafNet& net) {
  torch::NoGradGuard no_grad;
  for (const auto& m : net->modules(false)) {
    if (auto* bn = m->as<torch::nn::BatchNorm2d>()) {
      bn->weight.uniform_(0.5, 1.5);
      bn->bias.uniform_(-0.2, 0.2);
      bn->running_mean.uniform_(-0.3, 0.3);
      bn->running_var.uniform_(0.5, 2.0);
    }
  }
  for (const auto& [name, t] : sednet::state_dict(*net))
    if (name.rfind("scale_bn3.", 0) == 0 && t.is_floating_point()) t.uniform_(0.5, 1.0);
}

sednet::LafInput random_input(int64_t batch, int64_t d, int64_t h, int64_t w) {
  sednet::LafInput in;
  in.cost = torch::randn({batch, d, h, w});
  in.cost.index_put_({0, 0, 0, 0}, 0.0);  // make_laf_input territory: plain values here
  in.disp = torch::rand({batch, 1, h, w});
  in.image = torch::randn({batch, 3, h, w});
  return in;
}

/// A LAF-Net with seeded weights, randomised as above.
sednet::LafNet random_lafnet(uint64_t seed) {
  torch::manual_seed(seed);
  sednet::LafNet net;
  randomise(net);
  return net;
}

/// Whether Debian's python3-torch can run the oracle; when not, says that the test is skipped.
bool oracle_available() {
  if (sednet_test::python_torch_available()) {
    torch::set_num_threads(2);
    return true;
  }
  MESSAGE("skipped: /usr/bin/python3 cannot import torch");
  return false;
}

/// Runs lafnet_reference.py with `arguments`; its exit status.
int run_oracle(const std::string& arguments) {
  static const std::string script =
      (std::filesystem::path(__FILE__).parent_path() / "lafnet_reference.py").string();
  return std::system(("/usr/bin/python3 " + script + " " + arguments).c_str());
}

double max_abs_diff(const torch::Tensor& a, const torch::Tensor& b) {
  return (a - b).abs().max().item<double>();
}

torch::Tensor read_confidence(const std::string& path) {
  for (const auto& [k, t] : sednet::read_torch_save_state_dict(path, ""))
    if (k == "confidence") return t;
  FAIL("no 'confidence' in " << path);
  return {};
}

}  // namespace

TEST_CASE("LAF-Net: state dict names, order and shapes equal the reference's; 539,603 parameters") {
  sednet::LafNet net;
  const auto ours = sednet::state_dict(*net);
  const auto reference = sednet_test::read_reference_list("lafnet_state_dict.tsv");
  for (std::size_t i = 0; i < std::max(ours.size(), reference.size()); ++i)
    if (i >= ours.size() || i >= reference.size() || ours[i].first != reference[i].name)
      FAIL_CHECK("entry " << i << ": ours '" << (i < ours.size() ? ours[i].first : "-")
                          << "', reference '" << (i < reference.size() ? reference[i].name : "-")
                          << "'");
  REQUIRE(ours.size() == reference.size());
  CHECK(ours.size() == 191);  // 23 convolutions (weight, bias), 29 BatchNorms (5 entries)
  for (std::size_t i = 0; i < ours.size(); ++i) {
    CAPTURE(i);
    CHECK(ours[i].first == reference[i].name);
    CHECK(ours[i].second.sizes().vec() == reference[i].shape);
  }
  CHECK(sednet::count_parameters(*net) == 539603);
}

TEST_CASE("LAF-Net: initialisation of the reference") {
  torch::manual_seed(3);
  sednet::LafNet net;
  for (const auto& m : net->modules(false)) {
    if (auto* bn = m->as<torch::nn::BatchNorm2d>()) {
      const bool last_scale = bn == net->named_modules()["scale_bn3"]->as<torch::nn::BatchNorm2d>();
      CHECK(bn->weight.eq(last_scale ? 0.0 : 1.0).all().item<bool>());
      CHECK(bn->bias.eq(0.0).all().item<bool>());
    }
  }
  // kaiming normal, fan_out, ReLU gain: std = sqrt(2 / (out · k · k)).
  const auto* c = net->named_modules()["fusion_conv2"]->as<torch::nn::Conv2d>();
  const double expected = std::sqrt(2.0 / (64.0 * 9.0));
  CHECK(c->weight.std().item<double>() == doctest::Approx(expected).epsilon(0.03));
  // scale = 2·sigmoid(0) = 1 at initialisation, so eval confidences are finite and in (0, 1).
  net->eval();
  torch::NoGradGuard no_grad;
  const torch::Tensor out = net->forward(random_input(1, 12, 6, 7));
  CHECK(out.sizes() == torch::IntArrayRef({1, 1, 6, 7}));
  CHECK((out > 0).all().item<bool>());
  CHECK((out < 1).all().item<bool>());
}

TEST_CASE("LAF-Net: bad inputs are refused with their shapes") {
  sednet::LafNet net;
  sednet::LafInput in = random_input(1, 12, 6, 7);
  in.disp = torch::rand({1, 1, 6, 8});
  CHECK_THROWS_WITH_AS(net->forward(in), doctest::Contains("must share batch, height and width"),
                       sedloss::invalid_argument);
  CHECK_THROWS_WITH_AS(net->forward(random_input(1, 6, 6, 7)),
                       doctest::Contains("at least 7 disparities"), sedloss::invalid_argument);
  CHECK_THROWS_AS(net->forward(random_input(1, 12, 1, 7)), sedloss::invalid_argument);
}

TEST_CASE("LAF-Net: inputs from GwcNet's eval outputs (cost3, disparity / maxdisp, left)") {
  torch::manual_seed(5);
  sednet::ModelConfig config = sednet::reduced_config("gwcnet-gc", 32);
  sednet::GwcNet model(config);
  model->eval();
  torch::NoGradGuard no_grad;
  const torch::Tensor left = torch::randn({2, 3, 32, 48}), right = torch::randn({2, 3, 32, 48});
  const sednet::ModelOutput out = model->forward(left, right);
  REQUIRE(out.cost.defined());
  CHECK(out.cost.sizes() == torch::IntArrayRef({2, 32, 32, 48}));
  // The volume is the pre-softmax cost of the returned disparity.
  const torch::Tensor values = torch::arange(0, 32, out.cost.options()).view({1, 32, 1, 1});
  CHECK(max_abs_diff((torch::softmax(out.cost, 1) * values).sum(1), out.disparities.back()) == 0.0);
  model->train();
  CHECK(!model->forward(left, right).cost.defined());

  torch::Tensor cost = out.cost.clone();
  cost.index_put_({0, 3, 4, 5}, 0.0);
  cost.index_put_({1, 0, 0, 0}, 0.0);
  const sednet::LafInput in = sednet::make_laf_input(cost, out.disparities.back(), left, 32);
  CHECK(in.cost[0][3][4][5].item<float>() == cost[0].max().item<float>());
  CHECK(in.cost[1][0][0][0].item<float>() == cost[1].max().item<float>());
  CHECK(in.disp.sizes() == torch::IntArrayRef({2, 1, 32, 48}));
  CHECK(max_abs_diff(in.disp.squeeze(1) * 32, out.disparities.back()) < 1e-5);
  CHECK(in.image.is_same(left));
}

TEST_CASE("LAF-Net: BCE loss against its definition, gradient against central differences") {
  torch::manual_seed(9);
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  torch::Tensor logits = torch::randn({2, 1, 4, 5}, f64).requires_grad_(true);
  const torch::Tensor disparity = torch::rand({2, 4, 5}, f64) * 20 + 7;     // gt > 0 below
  torch::Tensor gt = disparity + (torch::rand({2, 4, 5}, f64) - 0.5) * 12;  // |d̂ − d| up to 6
  gt.index_put_({0, 0}, 0.0);                                               // no ground truth
  auto loss_of = [&](const torch::Tensor& l) {
    return sednet::laf_bce_loss(torch::sigmoid(l), disparity, gt);
  };
  // the definition, written out
  {
    torch::NoGradGuard no_grad;
    double sum = 0;
    int n = 0;
    const torch::Tensor c = torch::sigmoid(logits).squeeze(1);
    for (int b = 0; b < 2; ++b)
      for (int y = 0; y < 4; ++y)
        for (int x = 0; x < 5; ++x) {
          const double g = gt[b][y][x].item<double>();
          if (!(g > 0)) continue;
          const double t = std::abs(disparity[b][y][x].item<double>() - g) <= 3 ? 1 : 0;
          const double p = c[b][y][x].item<double>();
          sum -= t * std::log(p) + (1 - t) * std::log(1 - p);
          ++n;
        }
    CHECK(n == 35);
    CHECK(loss_of(logits).item<double>() == doctest::Approx(sum / n).epsilon(1e-12));
  }
  torch::Tensor loss = loss_of(logits);
  loss.backward();
  const torch::Tensor analytic = logits.grad().clone();
  torch::NoGradGuard no_grad;
  const double h = 1e-6;
  double worst = 0;
  for (int64_t i = 0; i < logits.numel(); ++i) {
    torch::Tensor plus = logits.detach().clone(), minus = logits.detach().clone();
    plus.view({-1})[i] += h;
    minus.view({-1})[i] -= h;
    const double numeric = (loss_of(plus).item<double>() - loss_of(minus).item<double>()) / (2 * h);
    worst = std::max(worst, std::abs(numeric - analytic.view({-1})[i].item<double>()));
  }
  CHECK(worst < 1e-8);
  CHECK(analytic[0][0][0].abs().sum().item<double>() == 0.0);  // the row without ground truth
  // no ground truth at all: a defined 0 with a zero gradient
  const torch::Tensor none = sednet::laf_bce_loss(
      torch::full({1, 2, 2}, 0.3, f64), torch::zeros({1, 2, 2}, f64), torch::zeros({1, 2, 2}, f64));
  CHECK(none.item<double>() == 0.0);
}

TEST_CASE("LAF-Net: forward equals an independent functional implementation (python3-torch)") {
  if (!oracle_available()) return;
  sednet_test::temp_dir dir("lafnet");
  sednet::LafNet net = random_lafnet(11);
  const std::string weights = dir / "laf.pth";
  sednet::save_state_dict_file(weights, *net);

  const sednet::LafInput in = random_input(2, 12, 9, 11);
  for (const bool training : {false, true}) {
    const std::string tag = training ? "train" : "eval";
    INFO(tag);
    sednet::save_torch_dict(
        dir / (tag + "_case.pt"),
        {{"cost", in.cost}, {"disp", in.disp}, {"image", in.image}, {"training", training}});
    const std::string common = " " + weights + " " + (dir / (tag + "_case.pt")) + " ";
    REQUIRE(run_oracle(common + (dir / (tag + "_out.pt"))) == 0);
    REQUIRE(run_oracle("--break-vertical-step" + common + (dir / (tag + "_broken.pt"))) == 0);
    // A fresh copy per mode: training mode updates the running statistics.
    sednet::LafNet copy;
    sednet::load_model_weights(*copy, weights);
    training ? copy->train() : copy->eval();
    torch::NoGradGuard no_grad;
    const torch::Tensor ours = copy->forward(in);
    const double diff = max_abs_diff(ours, read_confidence(dir / (tag + "_out.pt")));
    const double broken = max_abs_diff(ours, read_confidence(dir / (tag + "_broken.pt")));
    MESSAGE(tag << ": max |ours - oracle| = " << diff << ", against the broken oracle " << broken
                << " (confidences " << ours.min().item<float>() << ".." << ours.max().item<float>()
                << ")");
    CHECK(diff <= 1e-5);
    CHECK(broken > 1e-3);  // the oracle can tell the vertical-offset quirk apart
  }
}

TEST_CASE("LAF-Net: weights written by Python's torch.save(state_dict) load and give its output") {
  if (!oracle_available()) return;
  sednet_test::temp_dir dir("lafnet_python");
  sednet::LafNet net = random_lafnet(12);
  sednet::save_state_dict_file(dir / "ours.pth", *net);
  const sednet::LafInput in = random_input(1, 10, 8, 8);
  sednet::save_torch_dict(
      dir / "case.pt",
      {{"cost", in.cost}, {"disp", in.disp}, {"image", in.image}, {"training", false}});
  // Python scales the weights, saves them as torch.save(OrderedDict) and evaluates them.
  REQUIRE(run_oracle("--resave " + (dir / "python.pth") + " " + (dir / "ours.pth") + " " +
                     (dir / "case.pt") + " " + (dir / "out.pt")) == 0);
  sednet::LafNet loaded;
  sednet::load_model_weights(*loaded, dir / "python.pth");
  loaded->eval();
  torch::NoGradGuard no_grad;
  const torch::Tensor theirs = read_confidence(dir / "out.pt");
  CHECK(max_abs_diff(loaded->forward(in), theirs) <= 1e-5);
  net->eval();
  CHECK(max_abs_diff(net->forward(in), theirs) > 1e-4);  // the scaled weights did arrive
}

TEST_CASE("LAF-Net training: the disparity network stays frozen, LAF-Net learns") {
  torch::manual_seed(21);
  torch::set_num_threads(2);
  sednet::GwcNet disparity(sednet::reduced_config("gwcnet-gc", 16));
  disparity->train();  // laf_training_loss must switch it to eval itself
  sednet::LafNet laf;
  laf->train();
  std::map<std::string, torch::Tensor> before;
  for (const auto& [name, t] : sednet::state_dict(*disparity)) before[name] = t.clone();
  const auto laf_before = sednet::state_dict(*laf).front().second.clone();
  torch::optim::Adam optimizer(laf->parameters(), torch::optim::AdamOptions(1e-3));
  const torch::Tensor left = torch::randn({2, 3, 32, 48}), right = torch::randn({2, 3, 32, 48});
  const torch::Tensor gt = torch::rand({2, 32, 48}) * 15;
  for (int step = 0; step < 3; ++step) {
    optimizer.zero_grad();
    auto [loss, disp] = sednet::laf_training_loss(disparity, laf, left, right, gt);
    CHECK(std::isfinite(loss.item<double>()));
    CHECK(!disp.requires_grad());
    loss.backward();
    optimizer.step();
  }
  CHECK(!disparity->is_training());
  for (const auto& [name, t] : sednet::state_dict(*disparity)) {
    CAPTURE(name);
    CHECK(torch::equal(t, before.at(name)));  // weights, running statistics, batch counters
    if (t.is_floating_point() && t.requires_grad()) CHECK(!t.grad().defined());
  }
  CHECK(!torch::equal(sednet::state_dict(*laf).front().second, laf_before));
}

#ifdef SEDNET_CLI
TEST_CASE("sednet: train GwcNet-gc, train LAF-Net on it, infer and evaluate the confidence") {
  using namespace sednet_test;
  temp_dir dir("laf_cli");
  const std::string cli = SEDNET_CLI;
  const std::string common =
      " --reduced --maxdisp 16 --crop_w 64 --crop_h 32 --batch_size 2 --synthetic_train 8"
      " --synthetic_test 2 --epochs 1 --no_progress --threads 2 --workers 1 --seed 3";
  REQUIRE(run_command(cli + " train --model gwcnet-gc --loss_type smooth_l1 --max_steps 2" +
                          common + " --logdir " + (dir / "gwc"),
                      dir / "gwc.log") == 0);
  // lafnet without the frozen network's weights: a clear error
  CHECK(run_command(
            cli + " train --model lafnet --max_steps 2" + common + " --logdir " + (dir / "bad"),
            dir / "bad.log") == 1);
  CHECK(read_text(dir / "bad.log").find("--disp_ckpt") != std::string::npos);
  REQUIRE(run_command(cli + " train --model lafnet --disp_model gwcnet-gc --disp_ckpt " +
                          (dir / "gwc/final.ckpt") + " --max_steps 3 --save_steps 2" + common +
                          " --logdir " + (dir / "laf"),
                      dir / "laf.log") == 0);
  const std::string log = read_text(dir / "laf.log");
  INFO(log);
  CHECK(log.find("BCE on a frozen gwcnet-gc") != std::string::npos);
  CHECK(log.find("AUC opt") != std::string::npos);  // the per-epoch evaluation ranks by confidence
  REQUIRE(fs::exists(dir / "laf/final.pth"));
  // a plain state dict: LAF-Net's own names at the top level
  const auto entries = sednet::read_torch_save_state_dict(dir / "laf/final.pth", "");
  REQUIRE(entries.size() == 191);
  CHECK(entries.front().first == "cost_conv1.weight");
  // resuming a finished LAF run trains nothing
  REQUIRE(run_command(cli + " train --model lafnet --disp_model gwcnet-gc --disp_ckpt " +
                          (dir / "gwc/final.ckpt") + " --max_steps 3 --resume" + common +
                          " --logdir " + (dir / "laf"),
                      dir / "again.log") == 0);
  CHECK(read_text(dir / "again.log").find("nothing to do") != std::string::npos);

  // infer: disparity and a confidence in (0, 1) of the image's size
  const std::string demo = SEDNET_DEMO_DIR;
  REQUIRE(run_command(
              cli + " infer --model gwcnet-gc --reduced --maxdisp 16 --threads 2 --loadckpt " +
                  (dir / "gwc/final.ckpt") + " --laf_ckpt " + (dir / "laf/final.pth") + " --left " +
                  demo + "/left.png --right " + demo + "/right.png --out " + (dir / "out"),
              dir / "infer.log") == 0);
  const auto confidence = sedloss::io::read_npy(dir / "out/confidence.npy");
  REQUIRE(confidence.shape == std::vector<std::size_t>{128, 256});
  for (double c : confidence.data) REQUIRE((c > 0 && c < 1));
  CHECK(fs::exists(dir / "out/confidence.png"));
  CHECK(fs::exists(dir / "out/disp.npy"));

  // eval ranks by the confidence; APE does not apply to it
  REQUIRE(
      run_command(cli + " eval --model gwcnet-gc --reduced --maxdisp 16 --threads 2 --loadckpt " +
                      (dir / "gwc/final.ckpt") + " --laf_ckpt " + (dir / "laf/final.pth") +
                      " --synthetic_test 2 --test_w 64 --test_h 32 --seed 3 --no_progress --out " +
                      (dir / "eval"),
                  dir / "eval.log") == 0);
  const std::string metrics = read_text(dir / "eval/metrics.json");
  INFO(metrics);
  CHECK(metrics.find("\"confidence\"") != std::string::npos);
}
#endif
