// Eigen overloads give exactly the span results, for arrays, maps, expressions and blocks.

#include <doctest/doctest.h>

#include <vector>

#include "sedloss/interop/eigen.hpp"
#include "span_reference.hpp"

TEST_CASE_TEMPLATE("Eigen arrays, maps and expressions match the span API", T, double, float) {
  using Array = Eigen::Array<T, Eigen::Dynamic, Eigen::Dynamic>;
  const auto r = interop_test::make_span_reference<T>(24 * 16, 5);
  const sedloss::sed_loss_options& o = r.options;

  const Eigen::Map<const Array> mp(r.pred.data(), 24, 16), mg(r.gt.data(), 24, 16),
      ms(r.log_sigma.data(), 24, 16);
  const auto v = sedloss::eigen::sed_loss_scale(mp, mg, ms, o);
  CHECK(v.loss == r.result.loss);

  const Array ap = mp, ag = mg, as = ms;
  Array grad_p(24, 16), grad_s(24, 16);
  const auto w = sedloss::eigen::sed_loss_scale(ap, ag, as, o, grad_p, grad_s);
  CHECK(w.loss == r.result.loss);
  for (Eigen::Index i = 0; i < grad_p.size(); ++i) {
    CHECK(grad_p.data()[i] == r.grad_pred[static_cast<std::size_t>(i)]);
    CHECK(grad_s.data()[i] == r.grad_log_sigma[static_cast<std::size_t>(i)]);
  }
  // an expression (evaluated into a temporary) and a strided block (copied) give the same value
  const auto e = sedloss::eigen::sed_loss_scale(ap + T(0), ag, as * T(1), o);
  CHECK(e.loss == r.result.loss);
  Array tall(48, 16);
  tall.topRows(24) = ap;  // outer stride 48: not contiguous, so evaluated into a copy
  const auto b = sedloss::eigen::sed_loss_scale(tall.topRows(24), ag, as, o);
  CHECK(b.loss == r.result.loss);
  // a 1-D vector works the same
  const Eigen::Map<const Eigen::Array<T, Eigen::Dynamic, 1>> vp(r.pred.data(),
                                                                Eigen::Index(r.pred.size())),
      vg(r.gt.data(), Eigen::Index(r.gt.size())),
      vs(r.log_sigma.data(), Eigen::Index(r.log_sigma.size()));
  CHECK(sedloss::eigen::sed_loss_scale(vp, vg, vs, o).loss == r.result.loss);
}

TEST_CASE("Eigen: shape, storage order and contiguity errors") {
  using Array = Eigen::ArrayXXd;
  const Array a = Array::Constant(4, 3, 10.0), b = Array::Constant(3, 4, 10.0);
  CHECK_THROWS_WITH_AS(sedloss::eigen::sed_loss_scale(a, b, a), doctest::Contains("'gt' is 3x4"),
                       sedloss::invalid_argument);
  const Eigen::Array<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> r = a;
  CHECK_THROWS_WITH_AS(sedloss::eigen::sed_loss_scale(a, r, a), doctest::Contains("storage order"),
                       sedloss::invalid_argument);
  Array wide(4, 6), g(4, 3);
  auto first_columns = wide.leftCols(3);  // contiguous in column-major storage
  CHECK_NOTHROW(sedloss::eigen::sed_loss_scale(a, a, a, {}, first_columns, g));
  Array tall(8, 3);
  auto top = tall.topRows(4);  // outer stride 8 ≠ 4 rows
  CHECK_THROWS_WITH_AS(sedloss::eigen::sed_loss_scale(a, a, a, {}, top, g),
                       doctest::Contains("'grad_pred' is not contiguous"),
                       sedloss::invalid_argument);
}
