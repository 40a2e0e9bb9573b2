#pragma once
// Independent, deliberately plain implementation of the SEDNet loss and its gradient, written
// straight from the paper's equations (eq. 2–6; semantics in docs/design.md) with explicit n×m
// matrices and the full softmax Jacobian. Slow; used only to check the fused library code.
// Shares nothing with the library but its option enums.

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "sedloss/losses/sed_loss.hpp"

namespace oracle {

struct result {
  double loss = 0, nll = 0, kl = 0, mean = 0, std = 0;
  std::size_t n_valid = 0, n_inliers = 0;
  std::vector<double> hist_error, hist_sigma, grad_pred, grad_log_sigma;
};

// torch 1.13's float32 logspace(0, log(1+α_max)/log(10), m) − 1 and linspace(0, α_max, m) on
// CPU, written from its kernels: the first m/2 from the start, the rest from the end; logspace
// exponents in double; linspace scalar elements by fused multiply-add and, in runs of 16, two
// 8-lane vectors v + fl32(k·Δ) from their first element v.
inline std::vector<double> torch_float32_alphas(const sedloss::bin_options& b) {
  const int m = b.count;
  std::vector<double> a(static_cast<std::size_t>(m));
  if (b.schedule == sedloss::bin_schedule::log) {
    const float end = float(std::log(1.0 + b.alpha_max) / std::log(10.0));
    const double delta = double(end) / double(m - 1);
    for (int j = 0; j < m; ++j) {
      volatile double from_start = delta * j, from_end_offset = delta * (m - 1 - j);
      const double exponent = j < m / 2 ? from_start : double(end) - from_end_offset;
      a[std::size_t(j)] = double(float(std::pow(10.0, exponent)) - 1.0f);
    }
    return a;
  }
  const float end = float(b.alpha_max), delta = end / float(m - 1);
  std::vector<float> v(static_cast<std::size_t>(m));
  for (int j = 0; j < m; ++j)
    v[std::size_t(j)] =
        j < m / 2 ? std::fmaf(delta, float(j), 0.0f) : std::fmaf(-delta, float(m - 1 - j), end);
  for (int first = 0; first + 16 <= m; first += 16)
    for (int lane0 : {first, first + 8}) {
      const float start = v[std::size_t(lane0)];
      for (int k = 1; k < 8; ++k) {
        volatile float step_k = float(k) * delta;
        v[std::size_t(lane0 + k)] = start + step_k;
      }
    }
  for (int j = 0; j < m; ++j) a[std::size_t(j)] = v[std::size_t(j)];
  return a;
}

inline std::vector<double> alphas(const sedloss::bin_options& b) {
  if (b.float32_centres) return torch_float32_alphas(b);
  std::vector<double> a(static_cast<std::size_t>(b.count));
  for (std::size_t j = 0; j < a.size(); ++j) {
    const double u = double(j) / double(a.size() - 1);
    // logspace(0, log10(1 + α_max)) − 1, written as an exponential of a natural log.
    a[j] = b.schedule == sedloss::bin_schedule::log
               ? std::exp(u * std::log(1.0 + b.alpha_max)) - 1.0
               : u * b.alpha_max;
  }
  return a;
}

// Row-wise softmax of W_ij = λ1 exp(−(C_j − x_i)²/λ2).
inline void soft_assign(const std::vector<double>& x, const std::vector<double>& c, double l1,
                        double l2, std::vector<std::vector<double>>& W,
                        std::vector<std::vector<double>>& P) {
  const std::size_t n = x.size(), m = c.size();
  W.assign(n, std::vector<double>(m));
  P.assign(n, std::vector<double>(m));
  for (std::size_t i = 0; i < n; ++i) {
    double z = 0;
    for (std::size_t j = 0; j < m; ++j) {
      W[i][j] = l1 * std::exp(-(c[j] - x[i]) * (c[j] - x[i]) / l2);
      z += std::exp(W[i][j]);
    }
    for (std::size_t j = 0; j < m; ++j) P[i][j] = std::exp(W[i][j]) / z;
  }
}

// Back-propagates dL/dP (n×m) to dL/dx (n) and dL/dC (m, accumulated) with the full Jacobian
// ∂P_ik/∂W_ij = P_ik (δ_kj − P_ij).
inline void soft_assign_backward(const std::vector<double>& x, const std::vector<double>& c,
                                 double l2, const std::vector<std::vector<double>>& W,
                                 const std::vector<std::vector<double>>& P,
                                 const std::vector<std::vector<double>>& dP,
                                 std::vector<double>& dx, std::vector<double>& dc) {
  const std::size_t n = x.size(), m = c.size();
  dx.assign(n, 0.0);
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = 0; j < m; ++j) {
      double dW = 0;
      for (std::size_t k = 0; k < m; ++k)
        dW += dP[i][k] * P[i][k] * ((k == j ? 1.0 : 0.0) - P[i][j]);
      const double dWdx = W[i][j] * 2.0 * (c[j] - x[i]) / l2;
      dx[i] += dW * dWdx;
      dc[j] -= dW * dWdx;
    }
}

inline result sed_loss(const std::vector<double>& pred, const std::vector<double>& gt,
                       const std::vector<double>& log_sigma, const sedloss::sed_loss_options& o,
                       const std::vector<std::uint8_t>& mask = {}) {
  using sedloss::loss_type;
  const std::size_t N = pred.size();
  result r;
  r.grad_pred.assign(N, 0.0);
  r.grad_log_sigma.assign(N, 0.0);
  std::vector<std::size_t> idx;
  for (std::size_t i = 0; i < N; ++i)
    if (mask.empty() ? (gt[i] > 0 && gt[i] < o.max_disp) : mask[i] != 0) idx.push_back(i);
  const std::size_t n = idx.size();
  r.n_valid = n;
  if (n == 0) return r;
  std::vector<double> e(n), s(n), sig(n);
  for (std::size_t t = 0; t < n; ++t) {
    e[t] = std::fabs(pred[idx[t]] - gt[idx[t]]);
    s[t] = log_sigma.empty() ? 0.0 : log_sigma[idx[t]];
    sig[t] = std::exp(s[t]);
  }
  double mu = 0;
  for (double v : e) mu += v;
  mu /= double(n);
  double var = 0;
  for (double v : e) var += (v - mu) * (v - mu);
  const double b = n > 1 ? std::sqrt(var / double(n - 1)) : 0.0;
  r.mean = mu;
  r.std = b;

  // inliers
  std::vector<bool> in(n);
  for (std::size_t t = 0; t < n; ++t) {
    switch (o.inliers.rule) {
      case sedloss::inlier_rule::none:
        in[t] = true;
        break;
      case sedloss::inlier_rule::fixed:
        in[t] = e[t] < o.inliers.k;
        break;
      case sedloss::inlier_rule::adaptive:
        in[t] = std::fabs(e[t] - mu) < o.inliers.k * b;
        break;
      case sedloss::inlier_rule::adaptive_one_sided:
        in[t] = e[t] < mu + o.inliers.k * b;
        break;
    }
    r.n_inliers += in[t];
  }
  const bool fallback = r.n_inliers == 0;
  const double denom = fallback ? double(n) : double(r.n_inliers);
  std::vector<double> de(n, 0.0), ds(n, 0.0);
  for (std::size_t t = 0; t < n; ++t) {
    if (!fallback && !in[t]) continue;
    double l, le, ls;
    if (o.type == loss_type::smooth_l1) {
      l = e[t] < 1 ? 0.5 * e[t] * e[t] : e[t] - 0.5;
      le = e[t] < 1 ? e[t] : 1.0;
      ls = 0;
    } else if (o.nll == sedloss::likelihood::laplace) {
      l = e[t] / sig[t] + s[t];
      le = 1 / sig[t];
      ls = -e[t] / sig[t] + 1;
    } else {
      l = e[t] * e[t] / (2 * sig[t] * sig[t]) + s[t];
      le = e[t] / (sig[t] * sig[t]);
      ls = -e[t] * e[t] / (sig[t] * sig[t]) + 1;
    }
    r.nll += l / denom;
    de[t] += le / denom;
    ds[t] += ls / denom;
  }

  if (o.type == loss_type::uc) {
    const std::vector<double> a = alphas(o.bins);
    const std::size_t m = a.size();
    std::vector<double> c(m);
    for (std::size_t j = 0; j < m; ++j) c[j] = mu + a[j] * b;
    if (o.bins.float32_centres)  // torch: fl32(μ) + fl32(α_j·fl32(b)), each op rounded to float
      for (std::size_t j = 0; j < m; ++j) {
        volatile float product = float(a[j]) * float(b);
        c[j] = float(float(mu) + product);
      }
    std::vector<std::vector<double>> We, Pe, Ws, Ps;
    soft_assign(e, c, o.histogram.lambda1, o.histogram.lambda2, We, Pe);
    soft_assign(sig, c, o.histogram.lambda1, o.histogram.lambda2, Ws, Ps);
    r.hist_error.assign(m, 0.0);
    r.hist_sigma.assign(m, 0.0);
    for (std::size_t t = 0; t < n; ++t)
      for (std::size_t j = 0; j < m; ++j) {
        r.hist_error[j] += Pe[t][j] / double(n);
        r.hist_sigma[j] += Ps[t][j] / double(n);
      }
    if (!fallback && b > 0) {
      for (std::size_t j = 0; j < m; ++j)
        r.kl += r.hist_error[j] * std::log(r.hist_error[j] / r.hist_sigma[j]);
      std::vector<std::vector<double>> dPe(n, std::vector<double>(m)), dPs = dPe;
      for (std::size_t t = 0; t < n; ++t)
        for (std::size_t j = 0; j < m; ++j) {
          dPe[t][j] = (std::log(r.hist_error[j] / r.hist_sigma[j]) + 1) / double(n);
          dPs[t][j] = -(r.hist_error[j] / r.hist_sigma[j]) / double(n);
        }
      std::vector<double> dxe, dxs, dc(m, 0.0);
      soft_assign_backward(e, c, o.histogram.lambda2, We, Pe, dPe, dxe, dc);
      soft_assign_backward(sig, c, o.histogram.lambda2, Ws, Ps, dPs, dxs, dc);
      double dmu = 0, db = 0;
      for (std::size_t j = 0; j < m; ++j) {
        dmu += dc[j];
        db += a[j] * dc[j];
      }
      if (o.detach_centres) dmu = db = 0;
      for (std::size_t t = 0; t < n; ++t) {
        de[t] += dxe[t] + dmu / double(n) + db * (e[t] - mu) / (double(n - 1) * b);
        ds[t] += dxs[t] * sig[t];
      }
    }
  }
  r.loss = r.nll + r.kl;
  for (std::size_t t = 0; t < n; ++t) {
    const double d = pred[idx[t]] - gt[idx[t]];
    r.grad_pred[idx[t]] = de[t] * (d > 0 ? 1.0 : d < 0 ? -1.0 : 0.0);
    r.grad_log_sigma[idx[t]] = o.type == loss_type::smooth_l1 ? 0.0 : ds[t];
  }
  return r;
}

}  // namespace oracle
