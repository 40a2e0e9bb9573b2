// Plots of the evaluation: gnuplot scripts + data for the curves, colour-mapped PNGs per image.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "sedloss/evaluation/evaluation.hpp"
#include "sedloss/io/colormap.hpp"

#ifndef SEDLOSS_GNUPLOT_EXECUTABLE
#define SEDLOSS_GNUPLOT_EXECUTABLE "gnuplot"
#endif

namespace sedloss::evaluation {

namespace fs = std::filesystem;
using metrics::metrics_report;
using metrics::uncertainty_kind;

namespace {

/// A data file or gnuplot script, built in memory and written whole by save()
/// (io::write_file_atomically): a failed run leaves the previous one as it was.
struct text_file : std::ostringstream {
  explicit text_file(fs::path p) : path(std::move(p)) { precision(10); }
  void save() const { io::write_file_atomically(path.string(), str()); }
  fs::path path;
};

std::string num(double v) {
  if (!std::isfinite(v)) return "NaN";
  std::ostringstream s;
  s.precision(10);
  s << v;
  return s.str();
}

std::string safe_name(const std::string& name) {
  std::string s;
  for (char c : name)
    s +=
        (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.') ? c : '_';
  return s.empty() ? "image" : s;
}

std::string shell_quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

const char* terminal =
    "set terminal pngcairo size 1100,650 enhanced font 'Sans,13' linewidth 1.5\n";
/// Every key sits outside the plot area (below it), so that no legend covers a curve whatever
/// the data.
const char* style =
    "set grid back lc rgb '#dddddd' lw 1\n"
    "set border 3 lc rgb '#444444'\nset tics nomirror\n"
    "set key box lc rgb '#bbbbbb' opaque samplen 2.5 spacing 1.3 Left reverse\n"
    "set style line 1 lc rgb '#1f77b4' lw 2.5 pt 7 ps 1.1\n"  // opt / oracle: blue
    "set style line 2 lc rgb '#ff7f0e' lw 2.5 pt 5 ps 1.1\n"  // est / estimated: orange
    "set style line 3 lc rgb '#7f7f7f' lw 2 dt 2\n"           // random / closed form: gray dashed
    "set style line 4 lc rgb '#2ca02c' lw 2.5\n";

}  // namespace

bool write_plots(const std::string& dir, const evaluation_report& r,
                 const std::function<void(int, int, const std::string&)>& progress) {
  fs::create_directories(dir);
  const fs::path d(dir);
  const metrics_report& m = r.pooled;
  const bool est = m.has_uncertainty && !m.curve_est.empty();
  const std::size_t points = m.curve_opt.size();
  const std::string est_label = r.kind == uncertainty_kind::confidence
                                    ? "Est. (sorted by confidence)"
                                    : "Est. (sorted by {/Symbol s})";
  {  // density curves: EPE and D1
    text_file f(d / "density.dat");
    f << "# density_percent epe_opt epe_est d1_opt_percent d1_est_percent d1_optimal_percent\n";
    for (std::size_t i = 0; i < points; ++i) {
      const double p = points > 1 ? static_cast<double>(i) / static_cast<double>(points - 1) : 0.0;
      const double optimal =
          p > 0 ? std::max(0.0, 1.0 - (1.0 - m.d1) / p) : 0.0;  // closed-form optimum
      f << num(100 * p) << " " << num(m.curve_opt[i]) << " " << num(est ? m.curve_est[i] : NAN)
        << " " << num(100 * m.curve_d1_opt[i]) << " " << num(est ? 100 * m.curve_d1_est[i] : NAN)
        << " " << num(100 * optimal) << "\n";
    }
    text_file g(d / "density_epe.gp");
    g << terminal << style << "set output 'density_epe.png'\n"
      << "set title \"Density-EPE curves (" << m.n_pixels << " px)\"\n"
      << "set xlabel 'density: % of pixels kept, most certain first'\nset ylabel 'EPE of the kept "
         "pixels [px]'\n"
      << "set xrange [0:100]\nset xtics 10\nset yrange [0:*]\nset key outside below center "
         "horizontal noopaque nobox\n"
      << "plot 'density.dat' u 1:2 w lp ls 1 t sprintf('Opt. (sorted by error)  AUC %.3f', "
      << num(m.auc_opt) << ")";
    if (est)
      g << ", '' u 1:3 w lp ls 2 t sprintf('" << est_label << "  AUC %.3f', " << num(m.auc_est)
        << ")";
    g << "\n";
    text_file h(d / "density_d1.gp");
    h << terminal << style << "set output 'density_d1.png'\n"
      << "set title \"Density-D1 curves (D1 = " << num(std::round(1e4 * m.d1) / 100) << " %)\"\n"
      << "set xlabel 'density: % of pixels kept, most certain first'\nset ylabel 'D1 of the kept "
         "pixels [%]'\n"
      << "set xrange [0:100]\nset xtics 10\nset yrange [0:*]\nset key outside below center "
         "horizontal noopaque nobox\n"
      << "b = " << num(m.d1) << "\nset samples 1000\n"
      << "optimum(x) = x / 100.0 > 1 - b ? 100 * (1 - (1 - b) / (x / 100.0)) : 0\n"
      << "plot 'density.dat' u 1:4 w lp ls 1 t sprintf('Opt. (sorted by error)  AUC %.3f', "
      << num(m.auc_d1_opt_curve) << ")";
    if (est)
      h << ", '' u 1:5 w lp ls 2 t sprintf('" << est_label << "  AUC %.3f', " << num(m.auc_d1_est)
        << ")";
    // the closed form last, dashed black on top: the sampled Opt. curve lies almost on it
    h << ", optimum(x) w l lc rgb '#000000' lw 2 dt 2 t sprintf('optimum (closed form)  AUC %.3f', "
      << num(m.auc_d1_opt) << ")\n";
    f.save();
    g.save();
    h.save();
  }
  {  // error vs σ distributions (paper Fig. 5): soft histograms at the KL bins, and log-binned
     // counts
    text_file f(d / "distribution_bins.dat");
    f << "# bin centre H_error H_sigma\n";
    for (std::size_t j = 0; j < m.kl.centres.size(); ++j)
      f << j << " " << num(m.kl.centres[j]) << " " << num(m.kl.hist_error[j]) << " "
        << num(m.kl.hist_sigma[j]) << "\n";
    text_file c(d / "distribution_log.dat");
    c << "# lower upper centre fraction_error fraction_sigma\n";
    double ne = 0, ns = 0;
    for (int i = 0; i < log_histogram::bins + 2; ++i) {
      ne += r.distribution.error[static_cast<std::size_t>(i)];
      ns += r.distribution.sigma[static_cast<std::size_t>(i)];
    }
    for (int i = 1; i <= log_histogram::bins; ++i) {
      const double lo = log_histogram::edge(i), hi = log_histogram::edge(i + 1);
      c << num(lo) << " " << num(hi) << " " << num(std::sqrt(lo * hi)) << " "
        << num(ne > 0 ? r.distribution.error[static_cast<std::size_t>(i)] / ne : 0.0) << " "
        << num(ns > 0 ? r.distribution.sigma[static_cast<std::size_t>(i)] / ns : 0.0) << "\n";
    }
    text_file g(d / "distribution.gp");
    g << "set terminal pngcairo size 1400,600 enhanced font 'Sans,13' linewidth 1.5\n"
      << style
      << "set output 'distribution.png'\nset multiplot layout 1,2 title \"Distribution of error "
         "and predicted "
         "uncertainty\"\n";
    if (m.has_sigma && !m.kl.centres.empty()) {
      g << "set title sprintf('Soft histograms on the SEDNet bins (KL = %.4f)', " << num(m.kl.value)
        << ")\n"
        << "set style fill transparent solid 0.45 noborder\nset boxwidth 0.4\n"
        << "set xlabel 'bin j (centre C_j = {/Symbol m} + {/Symbol a}_j b, px)'\nset ylabel "
           "'H(j)'\n"
        << "set yrange [0:*]\nset key outside below center horizontal noopaque nobox\n"
        << "set xtics (";
      for (std::size_t j = 0; j < m.kl.centres.size(); ++j)
        g << (j ? ", " : "") << "'" << num(std::round(m.kl.centres[j] * 100) / 100) << "' " << j;
      g << ") rotate by -45\n"
        << "plot 'distribution_bins.dat' u ($1-0.2):3 w boxes lc rgb '#1f77b4' t 'error {/Symbol "
           "e}', "
           "'' u ($1+0.2):4 w boxes lc rgb '#ff7f0e' t 'uncertainty {/Symbol s}', "
           "'' u 1:3 w lp ls 1 notitle, '' u 1:4 w lp ls 2 dt 4 notitle\n";
    } else {
      g << "set title 'no {/Symbol s}: no soft histograms'\nunset key\nset xrange [0:1]\nset "
           "yrange [0:1]\n"
           "plot NaN notitle\n";
    }
    g << "set title 'Fraction of pixels per log-spaced bin'\nset logscale x\nset format x "
         "'10^{%T}'\n"
         "set xtics auto\nset xrange [1e-3:1e3]\nset yrange [0:*]\nset xlabel 'value [px]'\n"
         "set ylabel 'fraction of pixels'\nset key outside below center horizontal noopaque "
         "nobox\nset style fill transparent solid "
         "0.35 noborder\n"
         "plot 'distribution_log.dat' u 3:4 w fillsteps lc rgb '#1f77b4' notitle, '' u 3:4 w steps "
         "ls 1 t "
         "'error {/Symbol e}'";
    if (m.has_sigma)
      g << ", '' u 3:5 w fillsteps lc rgb '#ff7f0e' notitle, '' u 3:5 w steps ls 2 t 'uncertainty "
           "{/Symbol s}'";
    g << "\nunset multiplot\n";
    f.save();
    c.save();
    g.save();
  }
  const bool sparsification = est && !m.sparsification_epe.curve.empty();
  if (sparsification) {
    text_file f(d / "sparsification.dat");
    f << "# removed_fraction epe_curve epe_oracle d1_curve_percent d1_oracle_percent\n";
    const std::size_t n = m.sparsification_epe.curve.size();
    for (std::size_t t = 0; t < n; ++t)
      f << num(static_cast<double>(t) / static_cast<double>(n - 1)) << " "
        << num(m.sparsification_epe.curve[t]) << " " << num(m.sparsification_epe.oracle[t]) << " "
        << num(100 * m.sparsification_d1.curve[t]) << " "
        << num(100 * m.sparsification_d1.oracle[t]) << "\n";
    // The last point (x = 1, "all removed") is the 0 the definition appends: it counts in AUSE
    // and AURG (and stays in the .dat file) but is not drawn, so no curve drops to 0 at the end.
    const std::string drawn = "every ::0::" + std::to_string(n >= 2 ? n - 2 : 0);
    text_file g(d / "sparsification.gp");
    g << "set terminal pngcairo size 1400,600 enhanced font 'Sans,13' linewidth 1.5\n"
      << style
      << "set output 'sparsification.png'\nset multiplot layout 1,2 title 'Sparsification curves "
         "(Poggi et "
         "al. 2020): most uncertain pixels removed first'\n"
      << "set xlabel 'fraction of pixels removed'\nset xrange [0:1]\nset yrange [0:*]\n"
      << "set key outside bottom center horizontal maxrows 1 noopaque nobox\nset bmargin 6\n"
      << "set title sprintf('EPE   AUSE %.4f   AURG %.4f', " << num(m.sparsification_epe.ause)
      << ", " << num(m.sparsification_epe.aurg)
      << ")\nset ylabel 'EPE of the remaining pixels [px]'\n"
      << "plot " << num(m.sparsification_epe.metric_all) << " w l ls 3 t 'random', "
      << "'sparsification.dat' " << drawn << " u 1:3 w l ls 1 t 'oracle (by error)', '' " << drawn
      << " u 1:2 w l ls 2 t 'by uncertainty'\n"
      << "set title sprintf('D1   AUSE %.4f   AURG %.4f', " << num(m.sparsification_d1.ause) << ", "
      << num(m.sparsification_d1.aurg) << ")\nset ylabel 'D1 of the remaining pixels [%]'\n"
      << "plot " << num(100 * m.sparsification_d1.metric_all) << " w l ls 3 t 'random', "
      << "'sparsification.dat' " << drawn << " u 1:5 w l ls 1 t 'oracle (by error)', '' " << drawn
      << " u 1:4 w l ls 2 t 'by uncertainty'\n"
      << "unset multiplot\n";
    f.save();
    g.save();
  }
  const metrics::calibration_result& cal = m.calibration;
  if (m.has_sigma && !cal.coverage.empty() && !std::isnan(cal.calibration_error)) {
    // reliability diagram: coverage of the Laplace interval ε ≤ −ln(1 − p)·σ against p
    text_file f(d / "calibration.dat");
    f << "# level_percent coverage_percent\n0 0\n";
    for (std::size_t j = 0; j < cal.levels.size(); ++j)
      f << num(100 * cal.levels[j]) << " " << num(100 * cal.coverage[j]) << "\n";
    f << "100 100\n";
    text_file g(d / "calibration.gp");
    g << "set terminal pngcairo size 750,700 enhanced font 'Sans,13' linewidth 1.5\n"
      << style << "set output 'calibration.png'\n"
      << "set title sprintf('Reliability of the Laplace {/Symbol s}: calibration error %.2f %%, "
         "NLL %.3f', "
      << num(100 * cal.calibration_error) << ", " << num(cal.nll) << ")\n"
      << "set xlabel 'interval probability p [%] (interval: {/Symbol e} <= -ln(1-p) {/Symbol s})'"
         "\nset ylabel 'pixels inside the interval [%]'\n"
      << "set xrange [0:100]\nset yrange [0:100]\nset xtics 10\nset ytics 10\nset size square\n"
      << "set key outside below center horizontal noopaque nobox\n"
      << "plot 'calibration.dat' u 1:2 w lp ls 2 t 'measured', x w l ls 3 t 'calibrated'\n";
    f.save();
    g.save();
  }
  bool ok = true;
  std::vector<std::string> scripts;
  for (const char* script : {"density_epe.gp", "density_d1.gp", "distribution.gp",
                             "sparsification.gp", "calibration.gp"})
    if (fs::exists(d / script)) scripts.emplace_back(script);
  for (std::size_t k = 0; k < scripts.size(); ++k) {
    if (progress) progress(static_cast<int>(k + 1), static_cast<int>(scripts.size()), scripts[k]);
    if (!render_gnuplot(dir, scripts[k])) ok = false;
  }
  return ok;
}

bool render_gnuplot(const std::string& dir, const std::string& script) {
  const std::string cmd = "cd " + shell_quote(dir) + " && " SEDLOSS_GNUPLOT_EXECUTABLE " " +
                          shell_quote(script) + " 2> " + shell_quote(script + ".log");
  return std::system(cmd.c_str()) == 0;
}

void write_image_maps(const std::string& dir, const std::string& name,
                      const io::image<float>& disparity, const io::image<float>& ground_truth,
                      const io::image<float>& uncertainty, uncertainty_kind kind, double max_disp) {
  fs::create_directories(dir);
  const std::string base = (fs::path(dir) / safe_name(name)).string();
  // one disparity scale for the prediction and the ground truth
  std::vector<float> valid_gt;
  for (float g : ground_truth.data)
    if (g > 0.0f && g < max_disp) valid_gt.push_back(g);
  double scale = io::detail::robust_max(valid_gt.empty() ? disparity.data : valid_gt);
  if (!(scale > 0.0)) scale = max_disp;
  const io::image<std::uint8_t> disp_rgb = io::colorize_disparity(disparity, scale * 1.05);
  io::image<float> gt_valid = ground_truth;
  for (float& g : gt_valid.data)
    if (!(g > 0.0f && g < max_disp)) g = 0.0f;
  const io::image<std::uint8_t> gt_rgb = io::colorize_disparity(gt_valid, scale * 1.05);
  const io::image<std::uint8_t> err_rgb = io::colorize_error(disparity, ground_truth, max_disp);
  io::write_png8(base + "_disp.png", disp_rgb);
  io::write_png8(base + "_gt.png", gt_rgb);
  io::write_png8(base + "_error.png", err_rgb);
  std::vector<const io::image<std::uint8_t>*> panels{&disp_rgb, &gt_rgb, &err_rgb};
  io::image<std::uint8_t> unc_rgb;
  if (uncertainty.width > 0 && kind != uncertainty_kind::none) {
    io::image<float> u = uncertainty;
    if (kind == uncertainty_kind::log_sigma)
      for (float& v : u.data) v = std::exp(v);
    if (kind == uncertainty_kind::confidence) {  // show "lack of confidence": bright = uncertain
      float hi = -INFINITY;
      for (float v : u.data)
        if (std::isfinite(v)) hi = std::max(hi, v);
      for (float& v : u.data) v = hi - v;
    }
    unc_rgb = io::colorize_uncertainty(u);
    io::write_png8(base + "_uncert.png", unc_rgb);
    panels.push_back(&unc_rgb);
  }
  // overview: the panels stacked with a thin separator
  const int gap = 4, w = disparity.width;
  io::image<std::uint8_t> all{w, 0, 3, {}};
  for (std::size_t k = 0; k < panels.size(); ++k) {
    if (k) all.data.insert(all.data.end(), static_cast<std::size_t>(gap * w * 3), 40);
    all.data.insert(all.data.end(), panels[k]->data.begin(), panels[k]->data.end());
    all.height += panels[k]->height + (k ? gap : 0);
  }
  io::write_png8(base + "_overview.png", all);
}

}  // namespace sedloss::evaluation
