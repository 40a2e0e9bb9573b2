// `sednet compare`: the protocol of the paper's Table 1. Four systems are trained on identical
// data, seeds and step budgets and evaluated on the same test pairs:
//   GwcNet        gwcnet-gc with smooth-L1 (no uncertainty: EPE and D1 only)
//   GwcNet + LAF  LAF-Net trained with BCE on the frozen GwcNet above (a confidence)
//   KG            the SEDNet network trained with L_log only (loss KG)
//   SEDNet        the same network with the full loss (UC: L_log + λ1·KL of the soft histograms)
// plus, on request, SEDNet variants of the supplement's ablations. The report folder holds a
// table (Markdown, CSV, JSON), the density–EPE curves of every system with their optima, and
// the distributions of the errors and uncertainties per system.
#include "compare.hpp"

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sedloss/error.hpp>
#include <sedloss/io/formats.hpp>
#include <sstream>
#include <utility>

#include "checkpoint.hpp"
#include "inference.hpp"

namespace sednet {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

/// One row of the comparison.
struct system_spec {
  std::string label;  ///< as in the table
  std::string slug;   ///< its folder under the report
  train_options train;
  bool laf = false;  ///< LAF-Net on the frozen GwcNet of the first system
};

std::vector<system_spec> systems_of(const compare_options& o) {
  train_options base = o.train;
  base.max_steps = o.steps;
  base.evaluate_each_epoch = false;
  std::vector<system_spec> systems;
  auto add = [&](const std::string& label, const std::string& slug, const std::string& model,
                 const std::string& loss) {
    system_spec s{label, slug, base, false};
    s.train.net.model = model;
    s.train.loss_type = loss;
    s.train.logdir = o.out + "/" + slug + "/train";
    // A rerun continues: finished systems resume to nothing, interrupted ones where they stopped.
    s.train.resume = fs::exists(s.train.logdir + "/state.pt");
    systems.push_back(s);
    return &systems.back();
  };
  add("GwcNet", "gwcnet", "gwcnet-gc", "smooth_l1");
  system_spec* laf = add("GwcNet + LAF", "laf", "lafnet", "smooth_l1");
  laf->laf = true;
  laf->train.disp_model = "gwcnet-gc";
  laf->train.disp_ckpt = o.out + "/gwcnet/train/final.ckpt";
  add("KG", "kg", "gwcnet-gcs", "KG");
  add("SEDNet", "sednet", "gwcnet-gcs", "UC");
  for (const std::string& axis : o.ablations) {
    if (axis == "bins") {
      for (int bins : {20, 50})
        add("SEDNet, " + std::to_string(bins) + " bins", "sednet_bins" + std::to_string(bins),
            "gwcnet-gcs", "UC")
            ->train.n_bins = bins;
    } else if (axis == "scale") {
      const std::string other = o.train.bin_scale == "log" ? "line" : "log";
      add("SEDNet, " + other + " bins", "sednet_" + other, "gwcnet-gcs", "UC")->train.bin_scale =
          other;
    } else if (axis == "inliers") {
      add("SEDNet, no inlier filter", "sednet_all_pixels", "gwcnet-gcs", "UC")->train.inlier_rule =
          "none";
      system_spec* fixed = add("SEDNet, inliers ε < 3 px", "sednet_fixed_k", "gwcnet-gcs", "UC");
      fixed->train.inlier_rule = "hard";
      fixed->train.inlier_k = 3;
    } else if (axis == "auc") {
      std::ostringstream label;
      label << "SEDNet + soft AUC (λ = " << o.lambda_auc << ")";
      add(label.str(), "sednet_auc", "gwcnet-gcs", "UC")->train.lambda_auc = o.lambda_auc;
    } else {
      SEDLOSS_CHECK(false,
                    "compare: --ablation '" << axis << "' must be bins, scale, inliers or auc");
    }
  }
  return systems;
}

eval_options eval_options_of(const compare_options& o, const system_spec& s) {
  eval_options e;
  e.net = s.train.net;
  if (s.laf) e.net.model = s.train.disp_model;
  e.dataset = o.train.dataset;
  e.datapath = o.train.datapath;
  e.testlist = o.train.testlist;
  e.zoom = o.train.zoom;
  e.synthetic_test = o.train.synthetic_test;
  e.synthetic_w = o.train.synthetic_test_w > 0 ? o.train.synthetic_test_w : o.train.crop_w;
  e.synthetic_h = o.train.synthetic_test_h > 0 ? o.train.synthetic_test_h : o.train.crop_h;
  e.seed = o.train.seed;  // the test stream of the training runs' seed: never a training pair
  e.out = o.out + "/" + s.slug + "/eval";
  e.sample_images = 2;
  e.threads = o.train.threads;
  e.progress = o.train.progress;
  return e;
}

std::string cell(double v, int precision) {
  if (!std::isfinite(v)) return "–";
  std::ostringstream s;
  s << std::fixed << std::setprecision(precision) << v;
  return s.str();
}

json number(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

struct column {
  const char* header;
  int precision;
  double (*value)(const sedloss::metrics::metrics_report&);
};

const column columns[] = {
    {"EPE (px)", 3, [](const auto& r) { return r.epe; }},
    {"D1 (%)", 2, [](const auto& r) { return 100 * r.d1; }},
    {"APE avg (px)", 3, [](const auto& r) { return r.has_sigma ? r.ape_mean : NAN; }},
    {"APE median (px)", 3, [](const auto& r) { return r.has_sigma ? r.ape_median : NAN; }},
    {"AUC Opt.", 2, [](const auto& r) { return r.auc_opt; }},
    {"AUC Est.", 2, [](const auto& r) { return r.has_uncertainty ? r.auc_est : NAN; }},
    {"AUC D1 Opt.", 2, [](const auto& r) { return r.auc_d1_opt; }},
    {"AUC D1 Est.", 2, [](const auto& r) { return r.has_uncertainty ? r.auc_d1_est : NAN; }},
    {"AUSE", 3, [](const auto& r) { return r.has_uncertainty ? r.sparsification_epe.ause : NAN; }},
    {"AURG", 3, [](const auto& r) { return r.has_uncertainty ? r.sparsification_epe.aurg : NAN; }},
};

std::string caption(const compare_options& o) {
  const train_options& t = o.train;
  std::ostringstream s;
  s << "The paper's four systems" << (o.ablations.empty() ? "" : " and SEDNet ablations") << ", "
    << o.steps << " training steps each (batch " << t.batch_size << ", " << t.crop_w << "×"
    << t.crop_h << " crops, lr " << t.lr << ", seed " << t.seed << ") on "
    << (t.dataset == "synthetic" ? "the built-in synthetic stereo data" : "'" + t.dataset + "'")
    << ", network width divided by " << t.net.width_divisor << ", maxdisp " << t.net.maxdisp
    << "; SEDNet: " << t.n_bins << " " << t.bin_scale << " bins, inliers " << t.inlier_rule
    << " (k = " << t.inlier_k
    << "). AUCs: ×100, of the density–EPE and density–D1 curves (paper §4.1, tools/README.md); "
    << "\"–\": not defined for that system (GwcNet has no uncertainty; a LAF confidence is not "
       "in pixels, so it has no APE).";
  return s.str();
}

std::string markdown_table(const compare_options& o, const std::vector<system_spec>& systems,
                           const std::vector<evaluation_summary>& results) {
  std::ostringstream t;
  t << "| Method |";
  for (const column& c : columns) t << " " << c.header << " |";
  t << "\n|---|";
  for (std::size_t i = 0; i < std::size(columns); ++i) t << "---:|";
  t << "\n";
  for (std::size_t k = 0; k < systems.size(); ++k) {
    t << "| " << systems[k].label << " |";
    for (const column& c : columns)
      t << " " << cell(c.value(results[k].report.pooled), c.precision) << " |";
    t << "\n";
  }
  t << "\n" << caption(o) << "\n";
  return t.str();
}

std::string csv_table(const std::vector<system_spec>& systems,
                      const std::vector<evaluation_summary>& results) {
  std::ostringstream t;
  t << std::setprecision(10) << "method";
  for (const column& c : columns) t << ",\"" << c.header << "\"";
  t << "\n";
  for (std::size_t k = 0; k < systems.size(); ++k) {
    t << "\"" << systems[k].label << "\"";
    for (const column& c : columns) {
      const double v = c.value(results[k].report.pooled);
      t << ",";
      if (std::isfinite(v)) t << v;
    }
    t << "\n";
  }
  return t.str();
}

json results_json(const compare_options& o, const std::vector<system_spec>& systems,
                  const std::vector<evaluation_summary>& results) {
  json j;
  j["caption"] = caption(o);
  j["steps_per_system"] = o.steps;
  j["systems"] = json::array();
  for (std::size_t k = 0; k < systems.size(); ++k) {
    const auto& r = results[k].report.pooled;
    const train_options& t = systems[k].train;
    json s{{"method", systems[k].label},
           {"model", t.net.model},
           {"loss_type", systems[k].laf ? std::string("BCE") : t.loss_type},
           {"n_bins", t.n_bins},
           {"bin_scale", t.bin_scale},
           {"inlier_rule", t.inlier_rule},
           {"inlier_k", t.inlier_k},
           {"lambda_auc", t.lambda_auc},
           {"weights", t.logdir + (systems[k].laf ? "/final.pth" : "/final.ckpt")},
           {"pixels", r.n_pixels}};
    for (const column& c : columns) s[c.header] = number(c.value(r));
    s["curve_opt"] = r.curve_opt;
    s["curve_est"] = r.has_uncertainty ? json(r.curve_est) : json(nullptr);
    j["systems"].push_back(s);
  }
  return j;
}

const char* const colours[] = {"#7f7f7f", "#9467bd", "#1f77b4", "#d62728",
                               "#2ca02c", "#ff7f0e", "#8c564b", "#e377c2"};

/// density_epe.png (every system's estimated curve, solid, and its optimum, dashed, as in the
/// paper's Fig. 6) and distributions.png (ε and σ histograms per system). Returns whether
/// gnuplot ran; the data and scripts are written either way.
bool write_figures(const std::string& dir, const std::vector<system_spec>& systems,
                   const std::vector<evaluation_summary>& results) {
  const std::string terminal =
      "set terminal pngcairo size 1100,760 enhanced font 'Sans,13' linewidth 1.5\n"
      "set grid back lc rgb '#dddddd'\nset border 3 lc rgb '#444444'\nset tics nomirror\n"
      "set key outside right top box lc rgb '#bbbbbb' samplen 2.5 spacing 1.2\n";
  std::ostringstream data, plot;
  data << std::setprecision(10) << "# density_percent, then per system: epe_opt epe_est\n";
  const std::size_t points = results.front().report.pooled.curve_opt.size();
  for (std::size_t i = 0; i < points; ++i) {
    data << 100.0 * static_cast<double>(i) / static_cast<double>(points - 1);
    for (const auto& r : results) {
      const auto& m = r.report.pooled;
      data << " " << m.curve_opt[i] << " "
           << (m.has_uncertainty ? std::to_string(m.curve_est[i]) : std::string("NaN"));
    }
    data << "\n";
  }
  sedloss::io::write_file_atomically(dir + "/density_epe.dat", data.str());
  plot << terminal << "set output 'density_epe.png'\n"
       << "set key outside below center horizontal maxrows 4 box lc rgb '#bbbbbb' height 1\n"
       << "set title 'Density-EPE curves: pixels kept most certain first (solid), optimum "
          "(dashed)'\n"
       << "set xlabel 'density [% of pixels kept]'\nset ylabel 'EPE of the kept pixels [px]'\n"
       << "set xrange [0:100]\nset xtics 10\nset yrange [0:*]\nplot ";
  const char* separator = "";
  for (std::size_t k = 0; k < systems.size(); ++k) {
    const auto& m = results[k].report.pooled;
    const std::string colour = colours[k % std::size(colours)];
    const int column_opt = static_cast<int>(2 + 2 * k);
    // LAF-Net ranks GwcNet's disparities: its optimum is GwcNet's, drawn once.
    if (!systems[k].laf)
      plot << std::exchange(separator, ", ") << "'density_epe.dat' u 1:" << column_opt
           << " w l lw 2 dt 2 lc rgb '" << colour << "' t '" << systems[k].label << " opt. (AUC "
           << cell(m.auc_opt, 2) << ")'";
    if (m.has_uncertainty)
      plot << std::exchange(separator, ", ") << "'density_epe.dat' u 1:" << column_opt + 1
           << " w lp lw 2.5 pt 7 ps 0.8 lc rgb '" << colour << "' t '" << systems[k].label
           << " est. (AUC " << cell(m.auc_est, 2) << ")'";
  }
  plot << "\n";
  sedloss::io::write_file_atomically(dir + "/density_epe.gp", plot.str());

  // Distributions: fraction of pixels per log-spaced bin.
  using sedloss::evaluation::log_histogram;
  std::ostringstream hist, hplot;
  hist << std::setprecision(10)
       << "# bin_centre_px, then per system: error_fraction sigma_fraction\n";
  for (int b = 1; b <= log_histogram::bins; ++b) {
    hist << std::sqrt(log_histogram::edge(b) * log_histogram::edge(b + 1));
    for (const auto& r : results) {
      const auto& h = r.report.distribution;
      double total_error = 0, total_sigma = 0;
      for (double c : h.error) total_error += c;
      for (double c : h.sigma) total_sigma += c;
      hist << " " << (total_error > 0 ? h.error[b] / total_error : 0.0) << " "
           << (total_sigma > 0 ? std::to_string(h.sigma[b] / total_sigma) : std::string("NaN"));
    }
    hist << "\n";
  }
  sedloss::io::write_file_atomically(dir + "/distributions.dat", hist.str());
  hplot << terminal << "set output 'distributions.png'\nset multiplot layout 1,2 title "
        << "'Distributions of the errors {/Symbol e} and of the predicted {/Symbol s} (log "
           "bins)'\n"
        << "set logscale x\nset format x '10^{%L}'\nset xrange [1e-3:1e3]\n"
        << "set ylabel 'fraction of pixels'\n"
        << "set key inside left top Left reverse\n"  // the mass lies right of 0.1 px
        << "set title 'errors {/Symbol e} = |d - d_{gt}| [px]'\nplot ";
  separator = "";
  for (std::size_t k = 0; k < systems.size(); ++k) {
    if (systems[k].laf) continue;  // GwcNet's disparities, drawn once
    hplot << std::exchange(separator, ", ") << "'distributions.dat' u 1:" << 2 + 2 * k
          << " w steps lw 2 lc rgb '" << colours[k % std::size(colours)] << "' t '"
          << systems[k].label << "'";
  }
  hplot << "\nset title 'uncertainties {/Symbol s} [px]'\nplot ";
  bool any_sigma = false;
  for (std::size_t k = 0; k < systems.size(); ++k) {
    if (!results[k].report.pooled.has_sigma) continue;
    hplot << (any_sigma ? ", " : "") << "'distributions.dat' u 1:" << 3 + 2 * k
          << " w steps lw 2 lc rgb '" << colours[k % std::size(colours)] << "' t '"
          << systems[k].label << "'";
    any_sigma = true;
  }
  if (!any_sigma) hplot << "NaN notitle";
  hplot << "\nunset multiplot\n";
  sedloss::io::write_file_atomically(dir + "/distributions.gp", hplot.str());

  bool ok = true;
  for (const std::string script : {"density_epe.gp", "distributions.gp"}) {
    const bool ran = sedloss::evaluation::render_gnuplot(dir, script);
    if (ran) fs::remove(dir + "/" + script + ".log");  // kept only to say why a figure is missing
    ok = ok && ran;
  }
  return ok;
}

}  // namespace

int run_compare(const compare_options& o) {
  SEDLOSS_CHECK(o.steps > 0, "compare: --steps " << o.steps << " must be > 0");
  SEDLOSS_CHECK(o.out.find('\'') == std::string::npos,
                "compare: --out '" << o.out << "' must not contain a quote");
  const std::vector<system_spec> systems = systems_of(o);
  fs::create_directories(o.out);
  std::vector<evaluation_summary> results;
  for (std::size_t k = 0; k < systems.size(); ++k) {
    const system_spec& s = systems[k];
    std::cout << "== " << k + 1 << "/" << systems.size() << " " << s.label << ": training"
              << std::endl;
    const int status = run_train(s.train);
    if (status != 0) return status;  // interrupted: the state is saved, rerun to continue
    std::cout << "== " << k + 1 << "/" << systems.size() << " " << s.label << ": evaluating"
              << std::endl;
    const eval_options e = eval_options_of(o, s);
    configure_threads(e.threads);
    GwcNet model = make_model(e.net, default_zoom(e.dataset, e.zoom));
    load_model_weights(*model, s.laf ? s.train.disp_ckpt : s.train.logdir + "/final.ckpt");
    model->eval();
    LafNet laf = s.laf ? load_lafnet(s.train.logdir + "/final.pth") : LafNet(nullptr);
    results.push_back(evaluate_test_set(e, model, s.laf ? &laf : nullptr));
    write_evaluation(e.out, results.back());
  }
  const std::string table = markdown_table(o, systems, results);
  sedloss::io::write_file_atomically(o.out + "/table.md", table);
  sedloss::io::write_file_atomically(o.out + "/table.csv", csv_table(systems, results));
  sedloss::io::write_file_atomically(o.out + "/results.json",
                                     results_json(o, systems, results).dump(2) + "\n");
  const bool plotted = write_figures(o.out, systems, results);
  std::cout << "\n" << table << "\n";
  std::cout << "wrote " << o.out << "/table.md, table.csv, results.json, "
            << (plotted ? "density_epe.png, distributions.png"
                        : "the figures' data and gnuplot scripts (gnuplot did not run)")
            << std::endl;
  return 0;
}

}  // namespace sednet
