// ODR check, part 1: every core header in a second translation unit of the same program.
#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/fused_kernels.hpp"
#include "sedloss/fwd.hpp"
#include "sedloss/sedloss.hpp"
#include "sedloss/testing/gradient_check.hpp"

double odr_loss_a(const std::vector<double>& pred, const std::vector<double>& gt,
                  const std::vector<double>& log_sigma) {
  return sedloss::sed_loss_scale<double>(pred, gt, log_sigma, {}).loss;
}
