// The soft AUC on a network's prediction (tests/data/prediction: spatially structured maps with
// ties from float32 rounding): the exact AUC Est. at a small temperature, the derived bound at
// the default one. Links sedloss::io for the NPY files.

#include <doctest/doctest.h>

#include <cmath>
#include <string>
#include <vector>

#include "sedloss/io/formats.hpp"
#include "sedloss/losses/soft_auc.hpp"
#include "sedloss/metrics/density_curve.hpp"

namespace {
std::vector<float> load(const std::string& name) {
  const sedloss::io::npy_array a =
      sedloss::io::read_npy(std::string(SEDLOSS_PREDICTION_DIR) + "/" + name);
  return std::vector<float>(a.data.begin(), a.data.end());
}
}  // namespace

TEST_CASE("soft AUC on a network's prediction: exact at small tau, close at the default") {
  const std::vector<float> disp = load("disp.npy"), gt = load("gt.npy"),
                           log_sigma = load("log_sigma.npy");
  REQUIRE(disp.size() == 64 * 128);
  REQUIRE(gt.size() == disp.size());
  // The exact AUC Est. of the metric (σ = e^s in double, the tie rule of ranking.hpp).
  std::vector<double> error, sigma;
  for (std::size_t i = 0; i < gt.size(); ++i)
    if (gt[i] > 0.0f && gt[i] < 192.0f) {
      error.push_back(std::fabs(double(disp[i]) - double(gt[i])));
      sigma.push_back(std::exp(double(log_sigma[i])));
    }
  REQUIRE(error.size() > 4000);
  const double exact =
      sedloss::metrics::curve_auc(sedloss::metrics::density_curve(sigma, error, 21));
  sedloss::soft_auc_options o;
  o.temperature = 1e-9;
  const double tiny = sedloss::soft_auc<float>(disp, gt, log_sigma, o).auc;
  CHECK(tiny == doctest::Approx(exact).epsilon(1e-6));  // float errors, summed in double
  o.temperature = 0.5;
  const double soft = sedloss::soft_auc<float>(disp, gt, log_sigma, o).auc;
  MESSAGE("exact AUC Est. " << exact << ", soft (tau 0.5) " << soft << ", (tau 1e-9) " << tiny);
  CHECK(std::fabs(soft - exact) < 0.01 * exact);  // 0.17 % on these maps
}
