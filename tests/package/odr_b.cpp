// ODR check, part 2: the same headers and the same instantiations as odr_a.cpp must link.
#include <doctest/doctest.h>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/fused_kernels.hpp"
#include "sedloss/fwd.hpp"
#include "sedloss/sedloss.hpp"
#include "sedloss/testing/gradient_check.hpp"

double odr_loss_a(const std::vector<double>& pred, const std::vector<double>& gt,
                  const std::vector<double>& log_sigma);

TEST_CASE("headers included in two translation units link and agree") {
  const std::vector<double> pred{11, 7, 12.5, 9}, gt{10, 10, 10, 10}, ls{0, 0.1, 0.2, 0.3};
  CHECK(odr_loss_a(pred, gt, ls) == sedloss::sed_loss_scale<double>(pred, gt, ls, {}).loss);
}
