// sedloss-eval: offline evaluation of disparity + uncertainty maps (a thin CLI over the
// evaluation library, sedloss/evaluation/evaluation.hpp).
#include <CLI/CLI.hpp>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <limits>
#include <string>
#include <vector>

#include "sedloss/cli/memory.hpp"
#include "sedloss/cli/progress_bar.hpp"
#include "sedloss/evaluation/evaluation.hpp"

using namespace sedloss;

int main(int argc, char** argv) {
  cli::keep_freed_memory();  // each image's few MB of temporaries reused, not faulted again
  CLI::App app{
      "sedloss-eval: EPE, D1, APE, density-EPE AUC, sparsification and KL scores of disparity and "
      "uncertainty maps.\nInputs: --disp/--gt (and an uncertainty) as files, or as directories "
      "with "
      "matching file names, or --list FILE with 'prediction ground_truth [uncertainty]' lines.\n"
      "Formats: .pfm, .npy (float16/32/64, integers), 16-bit KITTI .png (value/256); --gt-format "
      "vkitti2 for VKITTI2 depth, png8 for 8-bit ground truths; an uncertainty .png is 16-bit/256 "
      "or 8-bit/255."};
  std::string disp, gt, uncert, log_uncert, conf, list, root, uncert_kind = "sigma";
  std::string gt_format = "auto", crop, json_path, csv_path, plots_dir, accumulator = "exact";
  std::string report_path, inlier_rule = "soft";
  std::string mask, gt_noc, obj_map, bad, protocol;
  double max_disp = 192.0, inlier_k = 3.0, mask_min = 1.0, gt_scale = 1.0;
  std::vector<double> uncert_png_scale;
  bool per_image = false, quiet = false;
  int plot_images = 8, threads = 0;
  app.add_option("--disp", disp, "predicted disparity: file or directory");
  app.add_option("--gt", gt, "ground-truth disparity: file or directory");
  auto* o_sigma = app.add_option("--uncert", uncert,
                                 "predicted sigma (lower = more certain): file or directory");
  auto* o_log =
      app.add_option("--log-uncert", log_uncert, "predicted log sigma: file or directory");
  auto* o_conf =
      app.add_option("--conf", conf, "confidence (higher = more certain): file or directory");
  o_sigma->excludes(o_log)->excludes(o_conf);
  o_log->excludes(o_conf);
  auto* o_list =
      app.add_option("--list", list, "list file: 'prediction ground_truth [uncertainty]' per line");
  app.add_option("--root", root, "directory that relative paths in --list are relative to");
  app.add_option("--uncert-kind", uncert_kind, "meaning of the third --list column")
      ->check(CLI::IsMember({"sigma", "log_sigma", "confidence"}));
  auto* o_max_disp = app.add_option("--max-disp", max_disp, "valid pixels: 0 < gt < max-disp")
                         ->capture_default_str();
  app.add_option("--mask", mask,
                 "evaluate only where this map (file for every image, or directory of matching "
                 "names; gray PNG, NPY or PFM) is >= --mask-min");
  app.add_option(
         "--mask-min", mask_min,
         "mask values selected: >= this (1: nonzero; 255: Middlebury mask0nocc non-occluded)")
      ->capture_default_str();
  app.add_option(
      "--gt-noc", gt_noc,
      "KITTI disp_noc ground truth (file or directory): adds the noc row of D1-bg/fg/all");
  app.add_option("--obj-map", obj_map,
                 "KITTI obj_map (file or directory; nonzero = foreground): D1-bg / D1-fg / D1-all");
  auto* o_bad =
      app.add_option("--bad", bad, "bad-k thresholds in px, comma-separated (default 1,2,3)");
  app.add_option("--protocol", protocol,
                 "presets: kitti (devkit: every gt > 0, bad 2,3,4,5), middlebury (every gt > 0, "
                 "bad 0.5,1,2,4), sceneflow (gt < 192, bad 1,2,3); explicit flags win")
      ->check(CLI::IsMember({"kitti", "middlebury", "sceneflow"}));
  app.add_option("--gt-format", gt_format, "ground-truth format")
      ->check(CLI::IsMember({"auto", "kitti", "pfm", "vkitti2", "npy", "png8"}))
      ->capture_default_str();
  app.add_option(
         "--gt-scale", gt_scale,
         "--gt-format png8 (8-bit gray PNG, e.g. Middlebury 2001-2006): disparity = value / "
         "this (value 0 = no ground truth)")
      ->capture_default_str();
  app.add_option("--uncert-png-scale", uncert_png_scale,
                 "an uncertainty PNG reads as value / S16 (16-bit) or value / S8 (8-bit); two "
                 "numbers S16 S8 (default 256 255)")
      ->expected(2);
  app.add_option("--crop", crop,
                 "crop predictions (and same-size ground truth): X,Y,W,H, or W,H = the bottom-left "
                 "window (removes GwcNet-style top/right padding)");
  app.add_flag("--per-image", per_image, "also report every image (table, JSON, CSV)");
  app.add_option("--json", json_path, "write the metrics as JSON");
  app.add_option("--csv", csv_path, "write the metrics as CSV");
  app.add_option("--report", report_path,
                 "write the reference's statistic.txt tables (needs --accumulator exact)");
  app.add_option("--inlier-rule", inlier_rule,
                 "inliers of --report: soft = |eps - mean| < k std, fixed = eps < k, none")
      ->check(CLI::IsMember({"soft", "fixed", "none"}))
      ->capture_default_str();
  app.add_option("--inlier-k", inlier_k, "k of --inlier-rule")->capture_default_str();
  app.add_option("--plots", plots_dir,
                 "write plots (PNG via gnuplot) and per-image colour maps here");
  app.add_option("--plot-images", plot_images,
                 "with --plots: colour maps of the first N images only (-1: every image)")
      ->capture_default_str();
  app.add_option("--accumulator", accumulator,
                 "exact (stores the pixels) or histogram (bounded memory, reported error bounds)")
      ->check(CLI::IsMember({"exact", "histogram"}))
      ->capture_default_str();
  app.add_option("--threads", threads,
                 "images read and evaluated at once (0: one per hardware thread); the numbers "
                 "are the same for any count")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_flag("--quiet", quiet, "no progress bar");
  CLI11_PARSE(app, argc, argv);

  try {
    evaluation::evaluation_options options;
    metrics::uncertainty_kind kind = metrics::uncertainty_kind::none;
    std::string uncertainty_path;
    if (!uncert.empty()) kind = metrics::uncertainty_kind::sigma, uncertainty_path = uncert;
    if (!log_uncert.empty())
      kind = metrics::uncertainty_kind::log_sigma, uncertainty_path = log_uncert;
    if (!conf.empty()) kind = metrics::uncertainty_kind::confidence, uncertainty_path = conf;
    std::vector<evaluation::input_files> inputs;
    if (o_list->count() > 0) {
      if (!disp.empty() || !gt.empty())
        throw sedloss::invalid_argument("--list excludes --disp and --gt");
      inputs = evaluation::read_list_file(list, root);
      const bool with_third = !inputs.front().uncertainty.empty();
      for (const auto& in : inputs)
        if (in.uncertainty.empty() == with_third)
          throw sedloss::io_error(list +
                                  ": either every line or no line must name an uncertainty map");
      if (with_third) {
        kind = uncert_kind == "log_sigma"    ? metrics::uncertainty_kind::log_sigma
               : uncert_kind == "confidence" ? metrics::uncertainty_kind::confidence
                                             : metrics::uncertainty_kind::sigma;
      }
    } else {
      if (disp.empty() || gt.empty()) {
        std::cerr << "sedloss-eval: give --disp and --gt, or --list (see --help)\n";
        return 2;
      }
      inputs = evaluation::match_inputs(disp, gt, uncertainty_path);
    }
    options.accumulator.kind = kind;
    options.accumulator.mode = accumulator == "histogram" ? metrics::accumulator_mode::histogram
                                                          : metrics::accumulator_mode::exact;
    std::vector<double> thresholds{1, 2, 3};
    if (protocol == "kitti" || protocol == "middlebury") {
      if (o_max_disp->count() == 0) max_disp = std::numeric_limits<double>::infinity();
      thresholds =
          protocol == "kitti" ? std::vector<double>{2, 3, 4, 5} : std::vector<double>{0.5, 1, 2, 4};
    }
    if (o_bad->count() > 0) thresholds = evaluation::parse_thresholds(bad, "--bad");
    SEDLOSS_CHECK(max_disp > 0.0, "--max-disp must be positive, got " << max_disp);
    options.accumulator.metrics.max_disp = max_disp;
    options.accumulator.metrics.bad_thresholds = thresholds;
    options.mask_min = mask_min;
    SEDLOSS_CHECK(gt_scale > 0.0 && std::isfinite(gt_scale),
                  "--gt-scale must be positive, got " << gt_scale);
    options.gt_png8_scale = gt_scale;
    if (uncert_png_scale.size() == 2) {
      SEDLOSS_CHECK(uncert_png_scale[0] > 0.0 && uncert_png_scale[1] > 0.0,
                    "--uncert-png-scale: both scales must be positive");
      options.uncertainty_png.scale16 = uncert_png_scale[0];
      options.uncertainty_png.scale8 = uncert_png_scale[1];
    }
    evaluation::attach_companion(inputs, mask, &evaluation::input_files::mask, "--mask");
    evaluation::attach_companion(inputs, gt_noc, &evaluation::input_files::gt_noc, "--gt-noc");
    evaluation::attach_companion(inputs, obj_map, &evaluation::input_files::obj_map, "--obj-map");
    options.per_image = per_image;
    options.offline.rule = inlier_rule == "fixed"  ? metrics::inlier_rule::fixed
                           : inlier_rule == "none" ? metrics::inlier_rule::none
                                                   : metrics::inlier_rule::soft;
    SEDLOSS_CHECK(options.offline.rule == metrics::inlier_rule::none || inlier_k > 0.0,
                  "--inlier-k must be positive, got " << inlier_k);
    options.offline.inlier_k = inlier_k;
    SEDLOSS_CHECK(report_path.empty() || accumulator == "exact",
                  "--report needs --accumulator exact (the report ranks the stored pixels)");
    options.plots_dir = plots_dir;
    options.plot_images = plot_images;
    if (!crop.empty()) options.crop = evaluation::parse_crop(crop);
    const io::disparity_format format = io::parse_disparity_format(gt_format);

    options.expected_images = inputs.size();
    options.memory_limit_bytes = cli::available_memory_bytes();
    evaluation::evaluator ev(options);
    cli::progress_bar bar(inputs.size(), "sedloss-eval", !quiet && inputs.size() > 1);
    evaluation::add_all_files(
        ev, inputs, format, threads, [&](std::size_t i, const metrics::metrics_report& r) {
          char status[96];
          std::snprintf(status, sizeof status, "%s: EPE %.3f", inputs[i].name.c_str(), r.epe);
          bar.update(i + 1, status);
        });
    bar.finish();
    const evaluation::evaluation_report report = ev.report();
    std::cout << evaluation::format_table(report);
    if (per_image) {
      std::printf("  %-28s %10s %9s %8s %10s\n", "image", "pixels", "EPE", "D1", "AUC est.");
      for (const auto& im : report.images)
        std::printf("  %-28s %10zu %9.4f %8.5f %10.4f\n", im.name.c_str(), im.report.n_pixels,
                    im.report.epe, im.report.d1, im.report.auc_est);
    }
    if (!json_path.empty()) evaluation::write_json(json_path, report, per_image);
    if (!csv_path.empty()) evaluation::write_csv(csv_path, report);
    if (!report_path.empty()) evaluation::write_offline_report(report_path, report);
    const auto plotting = [&](int k, int total, const std::string& script) {
      if (!quiet)
        std::cerr << "sedloss-eval: plotting " << k << "/" << total << " (" << script << ")\n";
    };
    if (!plots_dir.empty() && !evaluation::write_plots(plots_dir, report, plotting))
      std::cerr << "sedloss-eval: gnuplot failed or is missing; the data and scripts are in "
                << plots_dir << "\n";
  } catch (const sedloss::io_error& e) {
    std::cerr << "sedloss-eval: error: " << e.what() << "\n";
    return 1;
  } catch (const sedloss::invalid_argument& e) {
    std::cerr << "sedloss-eval: error: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "sedloss-eval: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
