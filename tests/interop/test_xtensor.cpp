// xtensor overloads give exactly the span results, for containers, adaptors and expressions.

#include <doctest/doctest.h>

#include <vector>
#include <xtensor/xadapt.hpp>
#include <xtensor/xarray.hpp>
#include <xtensor/xtensor.hpp>
#include <xtensor/xview.hpp>

#include "sedloss/interop/xtensor.hpp"
#include "span_reference.hpp"

TEST_CASE_TEMPLATE("xtensor containers, adaptors and expressions match the span API", T, double,
                   float) {
  const auto r = interop_test::make_span_reference<T>(20 * 12, 8);
  const sedloss::sed_loss_options& o = r.options;

  const std::vector<std::size_t> shape{20, 12};
  const auto ap = xt::adapt(r.pred, shape), ag = xt::adapt(r.gt, shape),
             as = xt::adapt(r.log_sigma, shape);
  CHECK(sedloss::xtensor::sed_loss_scale(ap, ag, as, o).loss == r.result.loss);

  xt::xtensor<T, 2> tp = ap, tg = ag, ts = as;
  xt::xtensor<T, 2> grad_p = xt::zeros<T>({20, 12}), grad_s = xt::zeros<T>({20, 12});
  const auto w = sedloss::xtensor::sed_loss_scale(tp, tg, ts, o, grad_p, grad_s);
  CHECK(w.loss == r.result.loss);
  for (std::size_t i = 0; i < grad_p.size(); ++i) {
    CHECK(grad_p.data()[i] == r.grad_pred[i]);
    CHECK(grad_s.data()[i] == r.grad_log_sigma[i]);
  }
  // expressions and a strided view are evaluated first
  CHECK(sedloss::xtensor::sed_loss_scale(tp + T(0), tg, ts * T(1), o).loss == r.result.loss);
  xt::xtensor<T, 2> wide = xt::zeros<T>({20, 24});
  xt::view(wide, xt::all(), xt::range(0, 12)) = tp;
  CHECK(sedloss::xtensor::sed_loss_scale(xt::view(wide, xt::all(), xt::range(0, 12)), tg, ts, o)
            .loss == r.result.loss);
}

TEST_CASE("xtensor: shape mismatch is rejected") {
  xt::xarray<double> a = xt::ones<double>({4, 3}), b = xt::ones<double>({3, 4});
  CHECK_THROWS_WITH_AS(sedloss::xtensor::sed_loss_scale(a, b, a), doctest::Contains("'gt'"),
                       sedloss::invalid_argument);
}
