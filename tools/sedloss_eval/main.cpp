// sedloss-eval: offline evaluation of disparity + uncertainty maps (a thin CLI over the
// evaluation library, sedloss/evaluation/evaluation.hpp).
#include <CLI/CLI.hpp>
#include <cstdio>
#include <iostream>
#include <string>

#include "sedloss/cli/progress_bar.hpp"
#include "sedloss/evaluation/evaluation.hpp"

using namespace sedloss;

int main(int argc, char** argv) {
  CLI::App app{
      "sedloss-eval: EPE, D1, APE, density-EPE AUC, sparsification and KL scores of disparity and "
      "uncertainty maps.\nInputs: --disp/--gt (and an uncertainty) as files, or as directories "
      "with "
      "matching file names, or --list FILE with 'prediction ground_truth [uncertainty]' lines.\n"
      "Formats: .pfm, .npy, 16-bit KITTI .png (value/256); --gt-format vkitti2 for VKITTI2 depth."};
  std::string disp, gt, uncert, log_uncert, conf, list, root, uncert_kind = "sigma";
  std::string gt_format = "auto", crop, json_path, csv_path, plots_dir, accumulator = "exact";
  double max_disp = 192.0;
  bool per_image = false, quiet = false;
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
  app.add_option("--max-disp", max_disp, "valid pixels: 0 < gt < max-disp")->capture_default_str();
  app.add_option("--gt-format", gt_format, "ground-truth format")
      ->check(CLI::IsMember({"auto", "kitti", "pfm", "vkitti2", "npy"}))
      ->capture_default_str();
  app.add_option("--crop", crop,
                 "crop predictions (and same-size ground truth): X,Y,W,H, or W,H = the bottom-left "
                 "window (removes GwcNet-style top/right padding)");
  app.add_flag("--per-image", per_image, "also report every image (table, JSON, CSV)");
  app.add_option("--json", json_path, "write the metrics as JSON");
  app.add_option("--csv", csv_path, "write the metrics as CSV");
  app.add_option("--plots", plots_dir,
                 "write plots (PNG via gnuplot) and per-image colour maps here");
  app.add_option("--accumulator", accumulator,
                 "exact (stores the pixels) or histogram (bounded memory, reported error bounds)")
      ->check(CLI::IsMember({"exact", "histogram"}))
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
    SEDLOSS_CHECK(max_disp > 0.0, "--max-disp must be positive, got " << max_disp);
    options.accumulator.metrics.max_disp = max_disp;
    options.per_image = per_image;
    options.plots_dir = plots_dir;
    if (!crop.empty()) options.crop = evaluation::parse_crop(crop);
    const io::disparity_format format = io::parse_disparity_format(gt_format);

    evaluation::evaluator ev(options);
    cli::progress_bar bar(inputs.size(), "sedloss-eval", !quiet && inputs.size() > 1);
    for (std::size_t i = 0; i < inputs.size(); ++i) {
      const auto& in = inputs[i];
      const auto& r = ev.add_files(in.name, in.prediction, in.ground_truth, in.uncertainty, format);
      char status[96];
      std::snprintf(status, sizeof status, "%s: EPE %.3f", in.name.c_str(), r.epe);
      bar.update(i + 1, status);
    }
    bar.finish();
    const evaluation::evaluation_report report = ev.report();
    std::cout << evaluation::format_table(report);
    if (per_image) {
      std::printf("  %-28s %10s %9s %8s %10s\n", "image", "pixels", "EPE", "D1 %", "AUC est.");
      for (const auto& im : report.images)
        std::printf("  %-28s %10zu %9.4f %8.3f %10.4f\n", im.name.c_str(), im.report.n_pixels,
                    im.report.epe, 100 * im.report.d1, im.report.auc_est);
    }
    if (!json_path.empty()) evaluation::write_json(json_path, report, per_image);
    if (!csv_path.empty()) evaluation::write_csv(csv_path, report);
    if (!plots_dir.empty() && !evaluation::write_plots(plots_dir, report))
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
