// Minimal sedloss consumer: the SEDNet loss of one synthetic 64×32 disparity map, with the
// gradients a training loop would back-propagate. Exit status 0 when every number is finite.

#include <cmath>
#include <cstdio>
#include <sedloss/sedloss.hpp>
#include <vector>

int main() {
  const int width = 64, height = 32;
  const std::size_t n = std::size_t(width) * height;
  std::vector<float> pred(n), gt(n), log_sigma(n);
  for (std::size_t i = 0; i < n; ++i) {
    const float x = float(i % width), y = float(i / width);
    gt[i] = i % 17 == 0 ? 0.0f : 20.0f + 0.5f * x + 0.2f * y;  // 0 = no ground truth
    const float error =
        0.8f * std::sin(0.37f * x) * std::cos(0.21f * y) + (i % 53 == 0 ? 9.0f : 0.0f);
    pred[i] = gt[i] + error;
    log_sigma[i] = std::log(0.2f + std::fabs(error));
  }

  sedloss::sed_loss_options options;  // reference defaults: UC loss, 11 log bins, 3·std inliers
  std::vector<float> grad_pred(n), grad_log_sigma(n);
  const sedloss::scale_breakdown loss =
      sedloss::sed_loss_scale<float>(pred, gt, log_sigma, options, grad_pred, grad_log_sigma);

  double grad_norm = 0.0;
  for (std::size_t i = 0; i < n; ++i)
    grad_norm +=
        double(grad_pred[i]) * grad_pred[i] + double(grad_log_sigma[i]) * grad_log_sigma[i];
  grad_norm = std::sqrt(grad_norm);

  std::printf("loss %.6f = nll %.6f + kl %.6f\n", loss.loss, loss.nll, loss.kl);
  std::printf("valid %zu, inliers %.1f %%, error mean %.4f std %.4f, |grad| %.6g\n", loss.n_valid,
              100.0 * loss.inlier_fraction, loss.mean, loss.std, grad_norm);
  return std::isfinite(loss.loss) && std::isfinite(grad_norm) && loss.n_valid > 0 ? 0 : 1;
}
