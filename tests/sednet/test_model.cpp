// GwcNet / SEDNet model: parameter counts and state-dict layout against the reference lists,
// weight init, forward shapes and modes, the cost volumes against plain loops, the uncertainty
// decoder against a hand computation, and (when Debian's python3-torch is present) the whole
// forward pass against an independent functional implementation (reference_forward.py).
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sedloss/error.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "checkpoint.hpp"
#include "model.hpp"
#include "reference_lists.hpp"
#include "sednet_test_util.hpp"
#include "support/torch_doctest.hpp"

namespace {

using sednet_test::read_reference_list;
using sednet_test::reference_entry;

sednet::ModelConfig config_of(const std::string& name, int64_t maxdisp, int64_t divisor = 1) {
  sednet::ModelConfig c;
  c.name = name;
  c.maxdisp = maxdisp;
  c.width_divisor = divisor;
  return c;
}

void check_layout(const sednet::GwcNet& model, const std::vector<reference_entry>& reference) {
  const auto actual = sednet::state_dict(*model);
  REQUIRE(actual.size() == reference.size());
  for (std::size_t i = 0; i < actual.size(); ++i) {
    INFO("entry " << i << ": " << reference[i].name);
    CHECK(actual[i].first == reference[i].name);
    CHECK((actual[i].second.sizes().vec() == reference[i].shape));
    if (actual[i].first.size() >= 19 &&
        actual[i].first.compare(actual[i].first.size() - 19, 19, "num_batches_tracked") == 0) {
      CHECK((actual[i].second.scalar_type() == torch::kLong));
    } else {
      CHECK((actual[i].second.scalar_type() == torch::kFloat));
    }
  }
}

std::string scratch_dir(const std::string& name) {
  auto dir = std::filesystem::temp_directory_path() /
             ("sednet_test_model_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir.string();
}

// Random affine BN parameters and running statistics that match the activations of `left`:
// one training pass with momentum 1 copies the batch statistics, so eval mode is well-conditioned
// (and not the trivial identity normalisation).
void randomise_batch_norm(sednet::GwcNet& model, const torch::Tensor& left,
                          const torch::Tensor& right) {
  torch::NoGradGuard no_grad;
  for (const auto& m : model->modules()) {
    if (auto* bn2 = m->as<torch::nn::BatchNorm2d>()) {
      bn2->weight.uniform_(0.5, 1.5);
      bn2->bias.uniform_(-0.2, 0.2);
      bn2->options.momentum(1.0);
    } else if (auto* bn3 = m->as<torch::nn::BatchNorm3d>()) {
      bn3->weight.uniform_(0.5, 1.5);
      bn3->bias.uniform_(-0.2, 0.2);
      bn3->options.momentum(1.0);
    }
  }
  model->train();
  model->forward(left, right);
  for (const auto& m : model->modules()) {
    if (auto* bn2 = m->as<torch::nn::BatchNorm2d>()) bn2->options.momentum(0.1);
    if (auto* bn3 = m->as<torch::nn::BatchNorm3d>()) bn3->options.momentum(0.1);
  }
}

}  // namespace

TEST_CASE("parameter counts are those of the paper's Table 3") {
  torch::set_num_threads(2);
  const int64_t g = sednet::count_parameters(*sednet::GwcNet(config_of("gwcnet-g", 192)));
  const int64_t gc = sednet::count_parameters(*sednet::GwcNet(config_of("gwcnet-gc", 192)));
  const int64_t gcs = sednet::count_parameters(*sednet::GwcNet(config_of("gwcnet-gcs", 192)));
  MESSAGE("parameters: gwcnet-g " << g << ", gwcnet-gc " << gc << ", gwcnet-gcs " << gcs);
  CHECK(g == 6518560);
  CHECK(gc == 6909728);
  CHECK(gcs == 6909918);
  CHECK(gcs - gc == 190);  // the uncertainty decoder
  const int64_t reduced =
      sednet::count_parameters(*sednet::GwcNet(sednet::reduced_config("gwcnet-gcs", 32)));
  MESSAGE("reduced gwcnet-gcs (width_divisor 4): " << reduced);
  CHECK(reduced > 300000);
  CHECK(reduced < 500000);
}

TEST_CASE("state dict names, order and shapes equal the reference lists") {
  torch::set_num_threads(2);
  SUBCASE("gwcnet-gc") {
    check_layout(sednet::GwcNet(config_of("gwcnet-gc", 192)),
                 read_reference_list("gwcnet_gc_state_dict.tsv"));
  }
  SUBCASE("gwcnet-gcs") {
    check_layout(sednet::GwcNet(config_of("gwcnet-gcs", 192)),
                 read_reference_list("gwcnet_gcs_state_dict.tsv"));
  }
  SUBCASE("gwcnet-g = gwcnet-gc without lastconv, dres0 sees the 40 groups only") {
    std::vector<reference_entry> expected;
    for (auto e : read_reference_list("gwcnet_gc_state_dict.tsv")) {
      if (e.name.rfind("feature_extraction.lastconv.", 0) == 0) continue;
      if (e.name == "dres0.0.0.weight") e.shape = {32, 40, 3, 3, 3};
      expected.push_back(e);
    }
    check_layout(sednet::GwcNet(config_of("gwcnet-g", 192)), expected);
  }
  SUBCASE("the reduced variant keeps the names") {
    const auto reference = read_reference_list("gwcnet_gcs_state_dict.tsv");
    const auto actual =
        sednet::state_dict(*sednet::GwcNet(sednet::reduced_config("gwcnet-gcs", 32)));
    REQUIRE(actual.size() == reference.size());
    for (std::size_t i = 0; i < actual.size(); ++i) CHECK(actual[i].first == reference[i].name);
  }
}

TEST_CASE("weights are initialised as the reference") {
  torch::set_num_threads(2);
  torch::manual_seed(3);
  sednet::GwcNet model(config_of("gwcnet-gcs", 192));
  std::map<std::string, torch::Tensor> sd;
  for (const auto& [k, v] : sednet::state_dict(*model)) sd[k] = v;
  // conv weights ~ N(0, sqrt(2/n)), n = kernel volume * out_channels
  auto check_std = [&](const std::string& name, double n) {
    const torch::Tensor w = sd.at(name);
    INFO(name);
    CHECK(std::abs(w.mean().item<double>()) < 0.05 * std::sqrt(2.0 / n));
    CHECK(w.std().item<double>() == doctest::Approx(std::sqrt(2.0 / n)).epsilon(0.05));
  };
  check_std("feature_extraction.layer2.5.conv1.0.0.weight", 3 * 3 * 64);
  check_std("feature_extraction.layer2.0.downsample.0.weight", 1 * 1 * 64);
  check_std("dres2.conv4.0.0.weight", 27 * 128);
  check_std("dres0.0.0.weight", 27 * 32);
  // transposed convs keep the framework default, U(-b, b) with b = 1/sqrt(fan_in), fan_in = 64*27
  const torch::Tensor deconv = sd.at("dres3.conv5.0.weight");
  CHECK(deconv.abs().max().item<double>() <= 1.0 / std::sqrt(64.0 * 27.0) + 1e-7);
  CHECK(deconv.std().item<double>() ==
        doctest::Approx(1.0 / std::sqrt(3.0 * 64 * 27)).epsilon(0.05));
  CHECK(torch::all(sd.at("dres4.conv6.1.weight") == 1).item<bool>());
  CHECK(torch::all(sd.at("feature_extraction.firstconv.0.1.bias") == 0).item<bool>());
  CHECK(torch::all(sd.at("uncertdec.fc2.bias") == 0).item<bool>());
  CHECK(sd.at("uncertdec.fc2.weight").abs().max().item<double>() <= 1.0 / std::sqrt(12.0) + 1e-7);
  CHECK(sd.at("classif0.0.1.running_var").sum().item<double>() == 32.0);
  CHECK(sd.at("classif0.0.1.num_batches_tracked").item<int64_t>() == 0);
}

TEST_CASE("cost volumes equal a plain per-pixel loop") {
  torch::manual_seed(5);
  const int64_t B = 2, C = 6, H = 3, W = 5, D = 7, G = 3;  // D > W exercises the all-zero slices
  const torch::Tensor a = torch::randn({B, C, H, W}), b = torch::randn({B, C, H, W});
  const torch::Tensor gwc = sednet::build_gwc_volume(a, b, D, G);
  const torch::Tensor cat = sednet::build_concat_volume(a, b, D);
  REQUIRE(gwc.sizes() == torch::IntArrayRef({B, G, D, H, W}));
  REQUIRE(cat.sizes() == torch::IntArrayRef({B, 2 * C, D, H, W}));
  auto A = a.accessor<float, 4>(), Bt = b.accessor<float, 4>();
  auto V = gwc.accessor<float, 5>(), K = cat.accessor<float, 5>();
  for (int64_t n = 0; n < B; ++n)
    for (int64_t d = 0; d < D; ++d)
      for (int64_t y = 0; y < H; ++y)
        for (int64_t x = 0; x < W; ++x) {
          for (int64_t g = 0; g < G; ++g) {
            double expected = 0.0;
            if (x >= d) {
              for (int64_t c = g * (C / G); c < (g + 1) * (C / G); ++c)
                expected += A[n][c][y][x] * Bt[n][c][y][x - d];
              expected /= static_cast<double>(C / G);
            }
            CHECK(V[n][g][d][y][x] == doctest::Approx(expected).epsilon(1e-5));
          }
          for (int64_t c = 0; c < C; ++c) {
            CHECK(K[n][c][d][y][x] == (x >= d ? A[n][c][y][x] : 0.0f));
            CHECK(K[n][C + c][d][y][x] == (x >= d ? Bt[n][c][y][x - d] : 0.0f));
          }
        }
  CHECK_THROWS_AS(sednet::build_gwc_volume(a, b, D, 4), sedloss::invalid_argument);
}

TEST_CASE("uncertainty decoder: PDV order, ELU MLP, dropout only in training") {
  torch::manual_seed(11);
  const int64_t maxdisp = 48;
  sednet::UncertaintyDecoder decoder(maxdisp, 0.2);
  std::vector<torch::Tensor> disparities;
  for (int i = 0; i < 4; ++i) disparities.push_back(torch::rand({1, 2, 3}) * maxdisp);
  std::map<std::string, torch::Tensor> p;
  for (const auto& [k, v] : sednet::state_dict(*decoder)) p[k] = v.to(torch::kDouble);
  {
    torch::NoGradGuard no_grad;
    for (auto& [k, v] : p) v.uniform_(-1.0, 1.0);
    for (const auto& [k, v] : sednet::state_dict(*decoder)) v.copy_(p.at(k));
    for (const auto& [k, v] : sednet::state_dict(*decoder))
      p[k] = v.to(torch::kDouble);  // the rounded values
  }
  decoder->eval();
  const auto out = decoder->forward(disparities);
  REQUIRE(out.size() == 4);
  auto elu = [](double x) { return x > 0 ? x : std::expm1(x); };
  for (int64_t y = 0; y < 2; ++y)
    for (int64_t x = 0; x < 3; ++x) {
      double pdv[6];
      int k = 0;
      for (int i = 0; i < 4; ++i)
        for (int j = i + 1; j < 4; ++j) {
          const double di = disparities[i][0][y][x].item<double>(),
                       dj = disparities[j][0][y][x].item<double>();
          pdv[k++] = std::pow((di - dj) / maxdisp, 2);
        }
      auto layer = [&](const std::string& name, const std::vector<double>& in, bool act) {
        const torch::Tensor w = p.at(name + ".weight"), b = p.at(name + ".bias");
        std::vector<double> o(static_cast<std::size_t>(w.size(0)));
        for (int64_t r = 0; r < w.size(0); ++r) {
          double s = b[r].item<double>();
          for (int64_t c = 0; c < w.size(1); ++c)
            s += w[r][c].item<double>() * in[static_cast<std::size_t>(c)];
          o[static_cast<std::size_t>(r)] = act ? elu(s) : s;
        }
        return o;
      };
      const auto h1 = layer("fc1", std::vector<double>(pdv, pdv + 6), true);
      const auto h2 = layer("fc2", h1, true);
      const auto s = layer("fc3", h2, false);
      for (int m = 0; m < 4; ++m)
        CHECK(out[m][0][y][x].item<double>() == doctest::Approx(s[m]).epsilon(1e-5));
    }
  decoder->train();
  torch::manual_seed(1);
  const auto a = decoder->forward(disparities);
  torch::manual_seed(2);
  const auto b = decoder->forward(disparities);
  CHECK_FALSE(torch::equal(a[3], b[3]));  // dropout active
}

TEST_CASE("forward: shapes and values in training and eval mode") {
  torch::set_num_threads(2);
  torch::manual_seed(7);
  const int64_t maxdisp = 32;
  const torch::Tensor left = torch::randn({1, 3, 32, 64}), right = torch::randn({1, 3, 32, 64});
  for (const std::string name : {"gwcnet-g", "gwcnet-gc", "gwcnet-gcs"}) {
    INFO(name);
    sednet::GwcNet model(sednet::reduced_config(name, maxdisp));
    const bool uncertainty = name == "gwcnet-gcs";
    CHECK(model->has_uncertainty() == uncertainty);
    CHECK(model->config().width_divisor == 4);
    model->train();
    const sednet::ModelOutput train = model->forward(left, right);
    REQUIRE(train.disparities.size() == 4);
    REQUIRE(train.log_sigmas.size() == (uncertainty ? 4u : 0u));
    for (const auto& d : train.disparities) {
      CHECK(d.sizes() == torch::IntArrayRef({1, 32, 64}));
      CHECK(d.min().item<float>() >= 0.0f);
      CHECK(d.max().item<float>() <= maxdisp - 1);
      CHECK(d.requires_grad());
    }
    for (const auto& s : train.log_sigmas) CHECK(s.sizes() == torch::IntArrayRef({1, 32, 64}));
    model->eval();
    torch::NoGradGuard no_grad;
    const sednet::ModelOutput eval = model->forward(left, right);
    REQUIRE(eval.disparities.size() == 1);
    REQUIRE(eval.log_sigmas.size() == (uncertainty ? 1u : 0u));
    CHECK(eval.disparities[0].sizes() == torch::IntArrayRef({1, 32, 64}));
    if (uncertainty) CHECK(eval.log_sigmas[0].sizes() == torch::IntArrayRef({1, 32, 64}));
    // eval mode is deterministic
    CHECK(torch::equal(model->forward(left, right).disparities[0], eval.disparities[0]));
  }
}

TEST_CASE("forward: full-width SEDNet at 64x128, maxdisp 192") {
  torch::set_num_threads(2);
  torch::manual_seed(8);
  sednet::GwcNet model(config_of("gwcnet-gcs", 192));
  model->eval();
  torch::NoGradGuard no_grad;
  const auto out = model->forward(torch::randn({1, 3, 64, 128}), torch::randn({1, 3, 64, 128}));
  REQUIRE(out.disparities.size() == 1);
  REQUIRE(out.log_sigmas.size() == 1);
  CHECK(out.disparities[0].sizes() == torch::IntArrayRef({1, 64, 128}));
  CHECK(torch::isfinite(out.log_sigmas[0]).all().item<bool>());
}

TEST_CASE("bad configurations and inputs are rejected with clear errors") {
  CHECK_THROWS_WITH_AS(sednet::GwcNet(config_of("gwcnet", 192)),
                       doctest::Contains("unknown model name 'gwcnet'"), sedloss::invalid_argument);
  CHECK_THROWS_WITH_AS(sednet::GwcNet(config_of("gwcnet-g", 100)),
                       doctest::Contains("maxdisp = 100"), sedloss::invalid_argument);
  CHECK_THROWS_AS(sednet::GwcNet(config_of("gwcnet-g", 192, 3)), sedloss::invalid_argument);
  sednet::GwcNet model(sednet::reduced_config("gwcnet-gcs", 16));
  CHECK_THROWS_WITH_AS(model->forward(torch::zeros({1, 3, 24, 64}), torch::zeros({1, 3, 24, 64})),
                       doctest::Contains("24x64"), sedloss::invalid_argument);
  CHECK_THROWS_AS(model->forward(torch::zeros({1, 3, 32, 64}), torch::zeros({1, 3, 32, 48})),
                  sedloss::invalid_argument);
  CHECK_THROWS_AS(model->forward(torch::zeros({1, 1, 32, 64}), torch::zeros({1, 1, 32, 64})),
                  sedloss::invalid_argument);
}

TEST_CASE("forward equals an independent functional implementation (python3-torch)") {
  if (!sednet_test::python_torch_available()) {
    MESSAGE("skipped: /usr/bin/python3 cannot import torch");
    return;
  }
  torch::set_num_threads(2);
  const std::string script =
      (std::filesystem::path(__FILE__).parent_path() / "reference_forward.py").string();
  struct variant {
    std::string name;
    int64_t divisor, maxdisp, height, width;
    bool training;
  };
  // Eval mode is what `sednet infer` runs; training mode (dropout 0, batch statistics) checks all
  // four heads. The last case has maxdisp/4 > W/4 (all-zero volume slices).
  const variant variants[] = {{"gwcnet-gcs", 4, 48, 32, 64, false},
                              {"gwcnet-gcs", 4, 32, 32, 64, true},
                              {"gwcnet-g", 4, 32, 32, 48, false},
                              {"gwcnet-gcs", 1, 192, 32, 64, false}};
  const std::string dir = scratch_dir("oracle");
  std::vector<sednet::ModelOutput> ours;
  std::string arguments;
  for (std::size_t index = 0; index < std::size(variants); ++index) {
    const variant& v = variants[index];
    torch::manual_seed(100 + index);
    sednet::ModelConfig config = config_of(v.name, v.maxdisp, v.divisor);
    config.dropout = 0.0;
    sednet::GwcNet model(config);
    const torch::Tensor left = torch::randn({1, 3, v.height, v.width});
    const torch::Tensor right =
        torch::roll(left, 3, 3) + 0.1 * torch::randn({1, 3, v.height, v.width});
    randomise_batch_norm(model, left, right);
    {
      torch::NoGradGuard no_grad;
      for (const auto& [k, t] : sednet::state_dict(*model)) {
        if (k.rfind("uncertdec.", 0) == 0) t.uniform_(-0.5, 0.5);  // make log σ depend on the PDV
      }
    }
    const std::string stem = dir + "/" + std::to_string(index);
    sednet::save_model_checkpoint(stem + "_model.ckpt", *model, 0);
    sednet::save_torch_dict(
        stem + "_case.pt",
        {{"left", left}, {"right", right}, {"maxdisp", v.maxdisp}, {"training", v.training}});
    arguments += " " + stem + "_model.ckpt " + stem + "_case.pt " + stem + "_out.pt";
    v.training ? model->train() : model->eval();
    torch::NoGradGuard no_grad;
    ours.push_back(model->forward(left, right));
  }
  REQUIRE(std::system(("/usr/bin/python3 " + script + arguments).c_str()) == 0);
  for (std::size_t index = 0; index < std::size(variants); ++index) {
    const variant& v = variants[index];
    const sednet::ModelOutput& out = ours[index];
    const std::string label = v.name + " width_divisor " + std::to_string(v.divisor) + " maxdisp " +
                              std::to_string(v.maxdisp) + (v.training ? " train" : " eval");
    INFO(label);
    std::map<std::string, torch::Tensor> theirs;
    for (const auto& [k, t] :
         sednet::read_torch_save_state_dict(dir + "/" + std::to_string(index) + "_out.pt", "")) {
      theirs[k] = t;
    }
    REQUIRE(theirs.size() == out.disparities.size() + out.log_sigmas.size());
    for (std::size_t i = 0; i < out.disparities.size(); ++i) {
      const double diff =
          (out.disparities[i] - theirs.at("disp" + std::to_string(i))).abs().max().item<double>();
      MESSAGE(label << ": disp" << i << " max |diff| = " << diff << " (values "
                    << out.disparities[i].min().item<float>() << ".."
                    << out.disparities[i].max().item<float>() << ")");
      CHECK(diff <= 1e-4);
    }
    for (std::size_t i = 0; i < out.log_sigmas.size(); ++i) {
      const double diff = (out.log_sigmas[i] - theirs.at("log_sigma" + std::to_string(i)))
                              .abs()
                              .max()
                              .item<double>();
      MESSAGE(label << ": log_sigma" << i << " max |diff| = " << diff);
      CHECK(diff <= 1e-4);
    }
  }
  std::filesystem::remove_all(dir);
}
