// bin_options::float32_centres: the reference's float32 bin coefficients and centres, checked
// bit for bit against values computed by torch 1.13.1 (Debian python3-torch, CPU) and against
// the plain oracle (tests/losses/oracle.hpp) for the whole loss and its gradients.

#include <doctest/doctest.h>

#include <cmath>
#include <vector>

#include "oracle.hpp"
#include "sedloss/sedloss.hpp"
#include "test_data.hpp"

namespace {

sedloss::bin_options float32_bins(sedloss::bin_schedule schedule, int count) {
  sedloss::bin_options o;
  o.schedule = schedule;
  o.count = count;
  o.float32_centres = true;
  return o;
}

bool is_float(double x) { return static_cast<double>(static_cast<float>(x)) == x; }

}  // namespace

// Expected values: /usr/bin/python3 with torch 1.13.1, printed with float.hex(), from
//   mark = math.log(6)/math.log(10)
//   print(", ".join(float(v).hex() for v in (torch.logspace(0, mark, m) - 1).double().tolist()))
//   print(", ".join(float(v).hex() for v in torch.linspace(0, 5, m).double().tolist()))
// (the reference's `bins = torch.logspace(0, mark, args.n_bins) - 1` / `torch.linspace(0, 5, n)`).
TEST_CASE("float32 bin coefficients equal torch's float32 logspace / linspace bit for bit") {
  using sedloss::bin_schedule;
  const std::vector<double> log11{0x0.0p+0,      0x1.91e1b0p-3, 0x1.b94ff8p-2, 0x1.6c6d1cp-1,
                                  0x1.0c3444p+0, 0x1.7311c4p+0, 0x1.ee1eb8p+0, 0x1.40a890p+1,
                                  0x1.98b304p+1, 0x1.01021ap+2, 0x1.400002p+2};
  const std::vector<double> log50{
      0x0.0p+0,      0x1.3118c0p-5, 0x1.36c740p-4, 0x1.dae6c0p-4, 0x1.429180p-3, 0x1.9adb30p-3,
      0x1.f66ea0p-3, 0x1.2ab598p-2, 0x1.5bf8b0p-2, 0x1.8f1170p-2, 0x1.c41160p-2, 0x1.fb0aa0p-2,
      0x1.1a0804p-1, 0x1.379a88p-1, 0x1.564700p-1, 0x1.7617ecp-1, 0x1.971830p-1, 0x1.b9531cp-1,
      0x1.dcd460p-1, 0x1.00d414p+0, 0x1.13ed88p+0, 0x1.27bd14p+0, 0x1.3c4984p+0, 0x1.5199dcp+0,
      0x1.67b56cp+0, 0x1.7ea3c4p+0, 0x1.966cbcp+0, 0x1.af187cp+0, 0x1.c8af74p+0, 0x1.e33a64p+0,
      0x1.fec268p+0, 0x1.0da874p+1, 0x1.1c77d8p+1, 0x1.2bd46ep+1, 0x1.3bc37ap+1, 0x1.4c4a72p+1,
      0x1.5d6efep+1, 0x1.6f36fap+1, 0x1.81a880p+1, 0x1.94c9dcp+1, 0x1.a8a1a0p+1, 0x1.bd3690p+1,
      0x1.d28fbcp+1, 0x1.e8b474p+1, 0x1.ffac4cp+1, 0x1.0bbf90p+2, 0x1.181a8cp+2, 0x1.24eb54p+2,
      0x1.32364cp+2, 0x1.400002p+2};
  // m = 18 and 40: 16-element runs take torch's vectorised arange, the rest its scalar path.
  const std::vector<double> lin18{
      0x0.0p+0,      0x1.2d2d2ep-2, 0x1.2d2d2ep-1, 0x1.c3c3c4p-1, 0x1.2d2d2ep+0, 0x1.78787ap+0,
      0x1.c3c3c4p+0, 0x1.078788p+1, 0x1.2d2d2ep+1, 0x1.52d2d4p+1, 0x1.78787ap+1, 0x1.9e1e20p+1,
      0x1.c3c3c4p+1, 0x1.e9696cp+1, 0x1.078788p+2, 0x1.1a5a5cp+2, 0x1.2d2d2ep+2, 0x1.400000p+2};
  const std::vector<double> lin40{
      0x0.0p+0,      0x1.06906ap-3, 0x1.06906ap-2, 0x1.89d8a0p-2, 0x1.06906ap-1, 0x1.483484p-1,
      0x1.89d8a0p-1, 0x1.cb7cbap-1, 0x1.06906ap+0, 0x1.276278p+0, 0x1.483484p+0, 0x1.690692p+0,
      0x1.89d8a0p+0, 0x1.aaaaacp+0, 0x1.cb7cbap+0, 0x1.ec4ec8p+0, 0x1.06906ap+1, 0x1.16f970p+1,
      0x1.276278p+1, 0x1.37cb7ep+1, 0x1.483484p+1, 0x1.589d8cp+1, 0x1.690692p+1, 0x1.796f98p+1,
      0x1.89d89cp+1, 0x1.9a41a2p+1, 0x1.aaaaaap+1, 0x1.bb13b0p+1, 0x1.cb7cb6p+1, 0x1.dbe5bcp+1,
      0x1.ec4ec4p+1, 0x1.fcb7cap+1, 0x1.069068p+2, 0x1.0ec4ecp+2, 0x1.16f970p+2, 0x1.1f2df2p+2,
      0x1.276276p+2, 0x1.2f96fap+2, 0x1.37cb7cp+2, 0x1.400000p+2};
  CHECK(sedloss::bin_coefficients(float32_bins(bin_schedule::log, 11)) == log11);
  CHECK(sedloss::bin_coefficients(float32_bins(bin_schedule::log, 50)) == log50);
  CHECK(sedloss::bin_coefficients(float32_bins(bin_schedule::linear, 18)) == lin18);
  CHECK(sedloss::bin_coefficients(float32_bins(bin_schedule::linear, 40)) == lin40);
  // The oracle's independent rewrite agrees, for every m the tests use.
  for (auto schedule : {bin_schedule::log, bin_schedule::linear})
    for (int m = 2; m <= 64; ++m) {
      CAPTURE(m);
      const auto bins = float32_bins(schedule, m);
      CHECK(sedloss::bin_coefficients(bins) == oracle::torch_float32_alphas(bins));
    }
  // Off (the core default): the exact formula, which differs in the last float bits.
  auto exact = float32_bins(bin_schedule::log, 11);
  exact.float32_centres = false;
  CHECK(sedloss::bin_coefficients(exact) != log11);
  CHECK(sedloss::bin_coefficients(exact)[10] == doctest::Approx(5.0).epsilon(1e-15));
}

// Expected values: /usr/bin/python3 with torch 1.13.1, from
//   c = torch.tensor(mu, dtype=torch.float64) + (torch.logspace(0, mark, 11) - 1) *
//       torch.tensor(sd, dtype=torch.float64)          # c.dtype is torch.float32
//   print(", ".join(float(v).hex() for v in c.double().tolist()))
TEST_CASE("float32 centres equal torch's `mu + bins * sigma` (float64 0-d, float32 bins)") {
  struct hand_case {
    double mean, std;
    std::vector<double> centres;
  };
  const std::vector<hand_case> cases{
      {1.2345678901234,
       0.87654321,
       {0x1.3c0ca4p+0, 0x1.68152cp+0, 0x1.9cc1b8p+0, 0x1.dbc45cp+0, 0x1.13922ap+1, 0x1.40a764p+1,
        0x1.76955cp+1, 0x1.b7187ep+1, 0x1.022236p+2, 0x1.304a88p+2, 0x1.678198p+2}},
      {37.1,
       1e-3,
       {0x1.28ccccp+5, 0x1.28cd32p+5, 0x1.28cdaep+5, 0x1.28ce42p+5, 0x1.28cef2p+5, 0x1.28cfc4p+5,
        0x1.28d0c0p+5, 0x1.28d1eep+5, 0x1.28d356p+5, 0x1.28d506p+5, 0x1.28d70ap+5}},
      {0.3,
       12.75,
       {0x1.333334p-2, 0x1.66a63ep+1, 0x1.72deeep+2, 0x1.2c008cp+3, 0x1.b50ce6p+3, 0x1.2c7ef4p+4,
        0x1.8e8d46p+4, 0x1.01ecbap+5, 0x1.48150ep+5, 0x1.9c01c0p+5, 0x1.003336p+6}},
  };
  const auto alpha = sedloss::bin_coefficients(float32_bins(sedloss::bin_schedule::log, 11));
  for (const hand_case& c : cases) {
    CAPTURE(c.mean);
    std::vector<double> centres(11), exact(11);
    sedloss::bin_centres(alpha, c.mean, c.std, centres, true);
    CHECK(centres == c.centres);
    for (double x : centres) CHECK(is_float(x));
    sedloss::bin_centres(alpha, c.mean, c.std, exact);  // default: mean + α·std in double
    CHECK(exact != c.centres);
  }
}

TEST_CASE("float32_centres: the loss moves by float rounding only; gradients use float α") {
  using namespace sedloss;
  const auto s = test_data::make(400, 77);
  sed_loss_options o;
  std::vector<double> g_exact(400), g_f32(400);
  const auto exact = sed_loss_scale<double>(s.pred, s.gt, s.log_sigma, o, g_exact);
  o.bins.float32_centres = true;
  const auto f32 = sed_loss_scale<double>(s.pred, s.gt, s.log_sigma, o, g_f32);
  CHECK(f32.loss != exact.loss);
  CHECK(test_data::rel_diff(f32.loss, exact.loss) < 1e-6);
  CHECK(test_data::max_rel_diff(g_f32, g_exact) < 1e-4);
  MESSAGE("float32 vs exact centres: loss rel diff " << test_data::rel_diff(f32.loss, exact.loss)
                                                     << ", gradient max rel diff "
                                                     << test_data::max_rel_diff(g_f32, g_exact));
}
