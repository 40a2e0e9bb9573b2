// The core headers compile and work under C++20 (built with CXX_STANDARD 20).
#include <doctest/doctest.h>

#include "sedloss/fwd.hpp"
#include "sedloss/sedloss.hpp"
#include "sedloss/testing/gradient_check.hpp"

static_assert(__cplusplus >= 202002L, "this test must be compiled as C++20");

TEST_CASE("C++20: the loss runs") {
  const std::vector<float> pred{11, 7, 12.5f, 9}, gt{10, 10, 10, 10}, ls{0, 0.1f, 0.2f, 0.3f};
  CHECK(std::isfinite(sedloss::sed_loss_scale<float>(pred, gt, ls, {}).loss));
}
