#pragma once
/// \file tabulated_histogram.hpp
/// Soft histograms of many samples through a grid, instead of 2m exponentials per (sample,
/// pass): sed_loss_scale's path for float inputs (histogram_evaluation::automatic).
///
/// Why it is possible: with the centres fixed for the call, the softmax of one sample,
///   p_j(x) = softmax_j(λ1 e^{−(C_j − x)²/λ2}),
/// is a smooth function of the scalar x alone, and so are the backward's per-sample quantities,
/// with v_j = ∂w_j/∂C_j = −2λ1 (C_j − x)/λ2 · e^{−(C_j − x)²/λ2}, the upstream gradient g and
/// ḡ = Σ_k p_k g_k:
///   G_j(x) = Σ_k g_k ∂p_k/∂C_j = p_j (g_j − ḡ) v_j,
///   F(x) = Σ_k g_k ∂p_k/∂x = −Σ_j G_j(x)    (∂L/∂x of the sample),
///   B(x) = Σ_j α_j G_j(x)                   (its share of ∂L/∂b through the centres; −F(x) is
///                                            its share of ∂L/∂μ).
/// Each is replaced by its 6-point Lagrange interpolant through the grid nodes around x,
/// f̃(x) = Σ_a L_a(x) f(node_{q+a}). Then
/// - the forward never evaluates p per sample: Σ_i p̃_j(x_i) = Σ_q W_q p_j(node_q) with the
///   deposits W_q = Σ_i L_{q−q_i}(x_i) (the transpose of interpolation: 6 integer additions per
///   sample), and p_j is evaluated in double at the nodes only;
/// - the centre gradient is likewise Σ_q W_q (−F, B)(node_q), from the same deposits;
/// - only the per-sample gradient F̃(x_i) is interpolated per sample, from a table of F.
/// The nodes number a few thousand (O(m) exponentials each, in double, independent of n).
///
/// Accuracy: spacing h = √(λ2 / (2 max(|λ1|, 1))) / 32, 1/32 of the width of the softmax's peak
/// (e^{λ1 e^{−u²/λ2}} ∝ e^{−λ1 u²/λ2} near u = 0), i.e. 1/64 px at the defaults. There the
/// interpolation error is ≤ 1.8e-8 relative in p_j and ≤ 5.4e-8 of max |F| in F (a numpy study
/// over 2·10^5 random x; tests/detail/test_tabulated_histogram.cpp checks the loss): below float's
/// rounding (6e-8). Deposits are fixed point with 32 fractional bits in int64, so that they sum
/// exactly and in any order: the result is the same for any thread count. Beyond
/// R = √(λ2 ln(max(|λ1|, 1)·2^32)) from every centre each weight λ1 e^{−(C−x)²/λ2} is below
/// 2^-32, so p = 1/m and F = B = 0 within 2.4e-10; samples out there are clamped to the grid's
/// ends.
///
/// Memory, independent of n: in pass 2, 32 bytes per node and thread (two copies of the
/// deposits of both histograms); then 16 per node (their sum), 16 (F at the nodes, while the
/// polynomials are built) and 64 (the per-cell polynomials of both histograms, in rows of 8
/// floats).

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "sedloss/detail/blocks.hpp"
#include "sedloss/detail/fused_kernels.hpp"
#include "sedloss/detail/vector_math.hpp"

namespace sedloss::detail {

/// Points of the interpolation stencil: nodes q − 2 … q + 3 around x ∈ [q, q + 1) (in grid
/// units).
inline constexpr std::size_t stencil_points = 6;

/// The uniform grid of a call: node i (0 ≤ i < nodes) at origin + (i − 2)·spacing, so that the
/// stencil of any x in [origin, origin + cells·spacing] has nodes first … first + 5, first = q.
struct histogram_grid {
  double origin = 0.0;
  double spacing = 1.0;
  double inv_spacing = 1.0;
  std::size_t cells = 0;
  std::size_t nodes() const noexcept { return cells + stencil_points; }
  double node(std::size_t i) const noexcept {
    return origin + (static_cast<double>(i) - 2.0) * spacing;
  }
};

/// Grid for centres[0, m) and (λ1, λ2), or cells = 0 when it would have more than
/// `max_nodes` nodes.
inline histogram_grid make_histogram_grid(const double* centres, std::size_t m, double lambda1,
                                          double lambda2, std::size_t max_nodes) {
  const double sharpness = std::max(std::fabs(lambda1), 1.0);
  const double reach = std::sqrt(lambda2 * (std::log(sharpness) + 32.0 * std::log(2.0)));
  const auto [lo, hi] = std::minmax_element(centres, centres + m);
  histogram_grid grid;
  grid.spacing = std::sqrt(lambda2 / (2.0 * sharpness)) / 32.0;
  grid.inv_spacing = 1.0 / grid.spacing;
  grid.origin = *lo - reach;
  const double cells = std::ceil((*hi + reach - grid.origin) * grid.inv_spacing);
  if (!(cells + static_cast<double>(stencil_points) <= static_cast<double>(max_nodes)))
    return histogram_grid{};
  grid.cells = static_cast<std::size_t>(cells);
  return grid;
}

/// Fixed-point unit of the deposits: 2^-32.
inline constexpr double deposit_scale = 4294967296.0;
/// A deposit as a weight.
inline double deposited_weight(std::int64_t deposit) noexcept {
  return static_cast<double>(deposit) / deposit_scale;
}

/// Softmax values p_j and centre slopes v_j = ∂w_j/∂C_j (j < m) at a batch of nodes, in double
/// (the reference arithmetic), through the library's vexp: layout [node][bin].
class node_softmax {
 public:
  static constexpr std::size_t batch = 32;
  node_softmax(const double* centres, std::size_t m, double lambda1, double lambda2)
      : p(batch * m),
        v(batch * m),
        distance_(batch * m),
        centres_(centres),
        m_(m),
        lambda1_(lambda1),
        inv_lambda2_(1.0 / lambda2) {}
  /// Nodes first … first + count − 1 of `grid`, count ≤ batch.
  void evaluate(const histogram_grid& grid, std::size_t first, std::size_t count) {
    const std::size_t m = m_, size = count * m;
    for (std::size_t k = 0; k < count; ++k)
      for (std::size_t j = 0; j < m; ++j) distance_[k * m + j] = centres_[j] - grid.node(first + k);
    for (std::size_t i = 0; i < size; ++i) p[i] = -distance_[i] * distance_[i] * inv_lambda2_;
    vexp(p.data(), p.data(), size);
    for (std::size_t i = 0; i < size; ++i) {
      const double w = lambda1_ * p[i];
      v[i] = -2.0 * inv_lambda2_ * w * distance_[i];
      p[i] = w;
    }
    for (std::size_t k = 0; k < count; ++k) {
      double* row = p.data() + k * m;
      const double largest = *std::max_element(row, row + m);
      for (std::size_t j = 0; j < m; ++j) row[j] -= largest;
    }
    vexp(p.data(), p.data(), size);
    for (std::size_t k = 0; k < count; ++k) {
      double* row = p.data() + k * m;
      double sum = 0.0;
      for (std::size_t j = 0; j < m; ++j) sum += row[j];
      const double inv = 1.0 / sum;
      for (std::size_t j = 0; j < m; ++j) row[j] *= inv;
    }
  }
  std::vector<double> p, v;  ///< of the last batch, [node][bin]

 private:
  std::vector<double> distance_;  ///< C_j − node
  const double* centres_;
  std::size_t m_;
  double lambda1_, inv_lambda2_;
};

/// body(q, p, v) for every node q of `grid`, p and v its m softmax values and centre slopes
/// (node_softmax), in node order.
template <class Body>
void for_each_node(const histogram_grid& grid, const double* centres, std::size_t m, double lambda1,
                   double lambda2, Body body) {
  node_softmax at(centres, m, lambda1, lambda2);
  for (std::size_t first = 0; first < grid.nodes(); first += node_softmax::batch) {
    const std::size_t count = std::min(node_softmax::batch, grid.nodes() - first);
    at.evaluate(grid, first, count);
    for (std::size_t k = 0; k < count; ++k)
      body(first + k, at.p.data() + k * m, at.v.data() + k * m);
  }
}

/// Scratch of one thread for the tabulated kernels.
struct stencil_workspace {
  double grid_position[tile_size];  ///< (x − origin)/spacing, clamped to [0, cells]
  double offset[tile_size];         ///< where in its cell, [0, 1]
  float position[tile_size];        ///< the same as a float
  std::int32_t first[tile_size];    ///< first node of each sample's stencil, or `unweighted`
};

/// Cells of samples x[0, cnt) with their weights (1 or 0). A sample of weight 0 gets the first
/// node `unweighted` instead of its own, where the kernels' results do not count: so that they
/// need no multiplication by the weight. Branch-free loops over the tile, so that they
/// vectorise (GCC, with the default -ftrapping-math, vectorises a clamp and a conversion apart,
/// not together); x in double, so that its position in a cell is exact to float's precision for
/// any x.
SEDLOSS_ALWAYS_INLINE void cell_positions(const histogram_grid& grid, const double* x,
                                          const double* weight, std::size_t cnt,
                                          std::int32_t unweighted, stencil_workspace& ws) noexcept {
  const double last = static_cast<double>(grid.cells);
  const double origin = grid.origin, inv_spacing = grid.inv_spacing;
  for (std::size_t t = 0; t < cnt; ++t) {
    const double u = (x[t] - origin) * inv_spacing;
    const double above = u < 0.0 ? 0.0 : u;
    ws.grid_position[t] = above > last ? last : above;
  }
  for (std::size_t t = 0; t < cnt; ++t) {
    const double u = ws.grid_position[t];
    const std::int32_t q = static_cast<std::int32_t>(u);
    ws.first[t] = weight[t] != 0.0 ? q : unweighted;
    ws.offset[t] = u - static_cast<double>(q);
    ws.position[t] = static_cast<float>(ws.offset[t]);
  }
}

/// monomial[a][d]: coefficient of s^d in L_a(s) (offsets a − 2 ∈ {−2, …, 3}), in double.
inline const std::array<std::array<double, stencil_points>, stencil_points>& lagrange_monomials() {
  static const auto table = [] {
    std::array<std::array<double, stencil_points>, stencil_points> l{};
    for (std::size_t a = 0; a < stencil_points; ++a) {
      double poly[stencil_points] = {1.0};  // Π (s − c)/(a − c), built factor by factor
      std::size_t degree = 0;
      for (std::size_t c = 0; c < stencil_points; ++c) {
        if (c == a) continue;
        const double root = static_cast<double>(c) - 2.0;
        const double inv = 1.0 / (static_cast<double>(a) - static_cast<double>(c));
        for (std::size_t d = ++degree; d > 0; --d) poly[d] = (poly[d - 1] - root * poly[d]) * inv;
        poly[0] *= -root * inv;
      }
      for (std::size_t d = 0; d < stencil_points; ++d) l[a][d] = poly[d];
    }
    return l;
  }();
  return table;
}

/// Copies of each histogram's deposits, taken by consecutive samples in turn: samples close in
/// x (most errors are small) share nodes, and with one copy each sample's update would wait for
/// the previous sample's store.
inline constexpr std::size_t deposit_copies = 2;

/// Deposits of one copy: the nodes, 2 more for the unused lanes of the last stencils (which add
/// zeros), and 8 where the samples of weight 0 go (deposit_trash).
inline std::size_t deposit_stride(const histogram_grid& grid) noexcept { return grid.nodes() + 10; }
inline std::int32_t deposit_trash(const histogram_grid& grid) noexcept {
  return static_cast<std::int32_t>(grid.nodes() + 2);
}

/// The stencil's weights as polynomials in s, one lane per node of the stencil (6 of 8 lanes),
/// in units of 2^-32: lagrange_monomials transposed.
struct stencil_polynomials {
  stencil_polynomials() {
    const auto& l = lagrange_monomials();
    for (std::size_t d = 0; d < stencil_points; ++d)
      for (std::size_t a = 0; a < 8; ++a)
        coefficient[d][a] = a < stencil_points ? l[a][d] * deposit_scale : 0.0;
  }
  alignas(64) double coefficient[stencil_points][8];
};
inline const stencil_polynomials& deposit_polynomials() {
  static const stencil_polynomials polynomials;
  return polynomials;
}

/// Pass 2: adds L_a(x_t) in units of 2^-32 to deposits[(t mod copies)·stride + first_t + a],
/// a < 6 (stride = deposit_stride), for x[0, cnt) of weight 1 (weight 0: to the copy's
/// deposit_trash). One vector of the six weights per sample: Horner's rule in double, one
/// integer conversion, one load-add-store.
struct deposit_kernel {
  template <std::size_t Bytes>
  SEDLOSS_ALWAYS_INLINE static void run(const histogram_grid& grid, const double* x,
                                        const double* weight, std::size_t cnt,
                                        stencil_workspace& ws, std::int64_t* deposits) {
    constexpr std::size_t C = deposit_copies;
    const std::size_t stride = deposit_stride(grid);
    cell_positions(grid, x, weight, cnt, deposit_trash(grid), ws);
    const stencil_polynomials& poly = deposit_polynomials();
#if defined(SEDLOSS_VECTOR_EXTENSIONS)
    using lanes = double __attribute__((vector_size(64)));
    using fixed = std::int64_t __attribute__((vector_size(64)));
    lanes c[stencil_points];
    for (std::size_t d = 0; d < stencil_points; ++d) load(c[d], poly.coefficient[d]);
    for (std::size_t t = 0; t < cnt; ++t) {
      const double s = ws.offset[t];
      const lanes v = ((((c[5] * s + c[4]) * s + c[3]) * s + c[2]) * s + c[1]) * s + c[0];
      std::int64_t* target = deposits + (t % C) * stride + static_cast<std::size_t>(ws.first[t]);
      fixed sum;
      load(sum, target);
      sum += __builtin_convertvector(v, fixed);
      store(target, sum);
    }
#else
    for (std::size_t t = 0; t < cnt; ++t) {
      const double s = ws.offset[t];
      std::int64_t* target = deposits + (t % C) * stride + static_cast<std::size_t>(ws.first[t]);
      for (std::size_t a = 0; a < stencil_points; ++a) {
        double v = poly.coefficient[stencil_points - 1][a];
        for (std::size_t d = stencil_points - 1; d-- > 0;) v = v * s + poly.coefficient[d][a];
        target[a] += static_cast<std::int64_t>(v);
      }
    }
#endif
  }
};

/// Floats per cell of a gradient table: the 6 coefficients and 2 zeros, so that a cell is one
/// aligned 32-byte row.
inline constexpr std::size_t table_row = 8;

/// Pass 3: out[t] = weight_t f̃(x_t) for x[0, cnt), f̃ on cell q the polynomial
/// Σ_d coefficients[8q + d] s^d (gradient_tables), by Horner's rule. Samples of weight 0 read
/// the last cell, whose coefficients are 0. Eight samples at a time: their eight rows are
/// loaded and transposed (22 lane shuffles), so that Horner's rule runs on vectors of eight
/// samples instead of once per sample; the rest one by one, with the same operations.
struct interpolate_kernel {
  template <std::size_t Bytes>
  SEDLOSS_ALWAYS_INLINE static void run(const histogram_grid& grid, const float* coefficients,
                                        const double* x, const double* weight, std::size_t cnt,
                                        stencil_workspace& ws, double* out) {
    cell_positions(grid, x, weight, cnt, static_cast<std::int32_t>(grid.nodes() - 1), ws);
    std::size_t t = 0;
#if defined(SEDLOSS_VECTOR_EXTENSIONS)
    using row = float __attribute__((vector_size(32)));
    using wide = double __attribute__((vector_size(64)));
    // (a, b) → pairs of lanes 0, 1 (and 4, 5) / 2, 3 (and 6, 7) of a and b, interleaved; then
    // quadruples; then 128-bit halves (__builtin_shufflevector: GCC ≥ 12 and Clang).
#define SEDLOSS_PAIRS_LOW(a, b) __builtin_shufflevector(a, b, 0, 8, 1, 9, 4, 12, 5, 13)
#define SEDLOSS_PAIRS_HIGH(a, b) __builtin_shufflevector(a, b, 2, 10, 3, 11, 6, 14, 7, 15)
#define SEDLOSS_QUADS_LOW(a, b) __builtin_shufflevector(a, b, 0, 1, 8, 9, 4, 5, 12, 13)
#define SEDLOSS_QUADS_HIGH(a, b) __builtin_shufflevector(a, b, 2, 3, 10, 11, 6, 7, 14, 15)
#define SEDLOSS_HALVES_LOW(a, b) __builtin_shufflevector(a, b, 0, 1, 2, 3, 8, 9, 10, 11)
#define SEDLOSS_HALVES_HIGH(a, b) __builtin_shufflevector(a, b, 4, 5, 6, 7, 12, 13, 14, 15)
    for (; t + 8 <= cnt; t += 8) {
      row r[8];
      for (std::size_t k = 0; k < 8; ++k)
        load(r[k], coefficients + table_row * static_cast<std::size_t>(ws.first[t + k]));
      row p[8], u[8];
      for (std::size_t k = 0; k < 8; k += 2) {
        p[k] = SEDLOSS_PAIRS_LOW(r[k], r[k + 1]);
        p[k + 1] = SEDLOSS_PAIRS_HIGH(r[k], r[k + 1]);
      }
      for (std::size_t k = 0; k < 8; k += 4) {  // u[k + d'] holds d' and d' + 4 of 4 rows
        u[k] = SEDLOSS_QUADS_LOW(p[k], p[k + 2]);
        u[k + 1] = SEDLOSS_QUADS_HIGH(p[k], p[k + 2]);
        u[k + 2] = SEDLOSS_QUADS_LOW(p[k + 1], p[k + 3]);
        u[k + 3] = SEDLOSS_QUADS_HIGH(p[k + 1], p[k + 3]);
      }
      row c[stencil_points];  // c[d] = coefficient d of the 8 samples
      for (std::size_t d = 0; d < 4; ++d) c[d] = SEDLOSS_HALVES_LOW(u[d], u[d + 4]);
      for (std::size_t d = 4; d < stencil_points; ++d) c[d] = SEDLOSS_HALVES_HIGH(u[d - 4], u[d]);
      row s;
      load(s, ws.position + t);
      const row value = ((((c[5] * s + c[4]) * s + c[3]) * s + c[2]) * s + c[1]) * s + c[0];
      store(out + t, __builtin_convertvector(value, wide));
    }
#undef SEDLOSS_PAIRS_LOW
#undef SEDLOSS_PAIRS_HIGH
#undef SEDLOSS_QUADS_LOW
#undef SEDLOSS_QUADS_HIGH
#undef SEDLOSS_HALVES_LOW
#undef SEDLOSS_HALVES_HIGH
#endif
    for (; t < cnt; ++t) {
      const float* c = coefficients + table_row * static_cast<std::size_t>(ws.first[t]);
      const float s = ws.position[t];
      const float value = ((((c[5] * s + c[4]) * s + c[3]) * s + c[2]) * s + c[1]) * s + c[0];
      out[t] = static_cast<double>(value);
    }
  }
};

/// merged[h·nodes + q] = the deposits of histogram h at node q, summed over the copies of
/// `slots` per-thread grids (slot layout [h][copy][deposit_stride]). Integer sums: exact, in
/// any order.
inline void merge_deposits(const std::vector<std::int64_t>& deposits, std::size_t slots,
                           const histogram_grid& grid, std::vector<std::int64_t>& merged) {
  const std::size_t nodes = grid.nodes(), stride = deposit_stride(grid);
  merged.assign(2 * nodes, 0);
  for (std::size_t s = 0; s < slots; ++s)
    for (std::size_t h = 0; h < 2; ++h)
      for (std::size_t c = 0; c < deposit_copies; ++c) {
        const std::int64_t* copy = deposits.data() + ((s * 2 + h) * deposit_copies + c) * stride;
        for (std::size_t q = 0; q < nodes; ++q) merged[h * nodes + q] += copy[q];
      }
}

/// After pass 2: sums[h·m + j] = Σ_q W^h_q p_j(node_q) for the two histograms h (deposits
/// [h·nodes + q], merged), summed in node order.
inline void deposited_histograms(const histogram_grid& grid, const double* centres, std::size_t m,
                                 double lambda1, double lambda2, const std::int64_t* deposits,
                                 double* sums) {
  const std::size_t nodes = grid.nodes();
  std::fill(sums, sums + 2 * m, 0.0);
  for_each_node(grid, centres, m, lambda1, lambda2,
                [&](std::size_t q, const double* p, const double*) {
                  for (std::size_t h = 0; h < 2; ++h) {
                    const double w = deposited_weight(deposits[h * nodes + q]);
                    for (std::size_t j = 0; j < m; ++j) sums[h * m + j] += w * p[j];
                  }
                });
}

/// Before pass 3: for upstream gradients grad[h·m + j] = ∂L/∂(Σ_i p^h_ij) of the two
/// histograms h, the per-cell polynomials of F̃^h (coefficients[(h·nodes + q)·8 + d], floats; see
/// interpolate_kernel), and ∂L/∂μ, ∂L/∂b through the centres, Σ_q W_q (−F, B)(node_q), from
/// the merged deposits.
inline void gradient_tables(const histogram_grid& grid, const double* centres, std::size_t m,
                            double lambda1, double lambda2, const double* alpha, const double* grad,
                            const std::int64_t* deposits, std::vector<float>& coefficients,
                            double& d_mean, double& d_std) {
  const std::size_t nodes = grid.nodes();
  std::vector<double> values(2 * nodes);  // F^h at the nodes
  d_mean = d_std = 0.0;
  // Samples clamped to the grid's ends (u = 0 or cells: the values of nodes 2 and cells + 2)
  // get exactly 0, as the exact kernels give them (|F| < 2^-32 of its scale there): else σ far
  // beyond the bins would turn a negligible F into a large ∂L/∂s = F·σ. So the three end nodes
  // on either side count as 0.
  for_each_node(grid, centres, m, lambda1, lambda2,
                [&](std::size_t q, const double* p, const double* v) {
                  if (q < 3 || q >= grid.cells + 2) return;
                  for (std::size_t h = 0; h < 2; ++h) {
                    const double* g = grad + h * m;
                    double mean = 0.0;
                    for (std::size_t j = 0; j < m; ++j) mean += p[j] * g[j];
                    double f = 0.0, b = 0.0;
                    for (std::size_t j = 0; j < m; ++j) {
                      const double c = p[j] * (g[j] - mean) * v[j];
                      f -= c;
                      b += alpha[j] * c;
                    }
                    values[h * nodes + q] = f;
                    const double w = deposited_weight(deposits[h * nodes + q]);
                    d_mean -= w * f;
                    d_std += w * b;
                  }
                });
  const auto& l = lagrange_monomials();
  coefficients.assign(2 * table_row * nodes, 0.0f);
  for (std::size_t h = 0; h < 2; ++h)
    for (std::size_t q = 0; q + stencil_points <= nodes; ++q)
      for (std::size_t d = 0; d < stencil_points; ++d) {
        double c = 0.0;
        for (std::size_t a = 0; a < stencil_points; ++a) c += l[a][d] * values[h * nodes + q + a];
        coefficients[(h * nodes + q) * table_row + d] = static_cast<float>(c);
      }
}

}  // namespace sedloss::detail
