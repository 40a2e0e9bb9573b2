#pragma once
/// \file evaluation.hpp
/// The offline evaluation driver behind `sedloss-eval` (and the trainer's `eval` subcommand):
/// images are added one at a time (name, disparity, ground truth, optional σ / log σ /
/// confidence), pooled into a sedloss::metrics::accumulator and also evaluated one by one;
/// the report is written as a table, JSON, CSV and gnuplot-rendered plots.
/// Library target sedloss::evaluation (src/evaluation; links sedloss::io, nlohmann-json stays
/// private).

#include <cstddef>
#include <string>
#include <vector>

#include "sedloss/io/formats.hpp"
#include "sedloss/metrics/accumulator.hpp"

namespace sedloss::evaluation {

/// A crop applied to every prediction / uncertainty map (and to a ground truth of the
/// prediction's size), e.g. to remove the padding a network added.
/// `bottom_left`: a width × height window at x = 0 touching the bottom edge (the original image
/// inside GwcNet/PSMNet-style top + right padding); otherwise the window at (x, y).
struct crop_window {
  int x = 0, y = 0, width = 0, height = 0;
  bool bottom_left = false;
  bool enabled() const noexcept { return width > 0 && height > 0; }
};
/// "X,Y,W,H" or "W,H" (bottom-left window). \throws sedloss::invalid_argument.
crop_window parse_crop(const std::string& text);
/// The window as --crop takes it: "X,Y,W,H", or "W,H" for the bottom-left window.
std::string crop_text(const crop_window& crop);
/// The window of `img`; io_error naming `what`, --crop's values and the map's size if it does
/// not fit (checked without overflow for any int values).
io::image<float> apply_crop(const io::image<float>& img, const crop_window& crop,
                            const std::string& what);

/// Counts of ε and σ in 60 log-spaced bins on [1e-3, 1e3] px (plus under/overflow): the
/// error-vs-σ distribution picture, bounded in memory like the accumulator.
struct log_histogram {
  static constexpr int bins = 60;
  static constexpr double lo = 1e-3, hi = 1e3;
  std::vector<double> error = std::vector<double>(bins + 2, 0.0);
  std::vector<double> sigma = std::vector<double>(bins + 2, 0.0);
  static int bin_of(double v);
  static double edge(int i);  ///< lower edge of bin i (1..bins); bin 0 = underflow
};

struct evaluation_options {
  metrics::accumulator_options accumulator;  ///< mode (exact here by default), kind, metric options
  bool per_image = false;                    ///< include per-image entries in JSON / CSV
  std::string plots_dir;                     ///< non-empty: write per-image maps while adding
  crop_window crop;
  evaluation_options() { accumulator.mode = metrics::accumulator_mode::exact; }
};

struct image_result {
  std::string name;
  std::string prediction, ground_truth, uncertainty;  ///< source files (may be empty)
  metrics::metrics_report report;
};

struct evaluation_report {
  metrics::uncertainty_kind kind = metrics::uncertainty_kind::none;
  metrics::accumulator_mode mode = metrics::accumulator_mode::exact;
  double max_disp = 192.0;
  metrics::metrics_report pooled;         ///< over all valid pixels of all images
  metrics::image_average per_image_mean;  ///< mean over images (10 % valid-fraction rule)
  std::vector<image_result> images;
  log_histogram distribution;
};

/// Accumulates images; see the file comment.
class evaluator {
 public:
  explicit evaluator(evaluation_options options = {});
  const evaluation_options& options() const noexcept { return options_; }

  /// Adds one image. `uncertainty` is empty (width 0) or a map of the disparity's size holding
  /// what options().accumulator.kind says. The crop is applied first.
  /// \throws sedloss::invalid_argument on size mismatch (message names `name`), NaN, ...
  const metrics::metrics_report& add(const std::string& name, io::image<float> disparity,
                                     io::image<float> ground_truth,
                                     io::image<float> uncertainty = {},
                                     const std::string& source_prediction = {},
                                     const std::string& source_ground_truth = {},
                                     const std::string& source_uncertainty = {});
  /// Reads the files (ground truth in `gt_format`) and adds them; io_error names the file. The
  /// ground truth is read first: without a crop, a prediction of another size is refused from
  /// its header, as is an uncertainty map of another size than the prediction.
  const metrics::metrics_report& add_files(
      const std::string& name, const std::string& prediction, const std::string& ground_truth,
      const std::string& uncertainty,
      io::disparity_format gt_format = io::disparity_format::automatic);
  std::size_t image_count() const noexcept { return images_.size(); }
  evaluation_report report() const;

 private:
  evaluation_options options_;
  metrics::accumulator pooled_;
  std::vector<image_result> images_;
  log_histogram distribution_;
};

// ------------------------------------------------------------------------------ outputs
// Every file below is written whole or not at all (io::write_file_atomically): a failed run
// leaves an existing output as it was. Names and file names that are not valid UTF-8 are
// written with each invalid byte as the four characters \xNN (Python's "backslashreplace"), so
// that the JSON and CSV are always valid UTF-8.
std::string format_table(const evaluation_report& r);
std::string to_json(const evaluation_report& r, bool per_image);
void write_json(const std::string& path, const evaluation_report& r, bool per_image);
/// One row per image (when there are per-image results) and a final "ALL" row (pooled).
void write_csv(const std::string& path, const evaluation_report& r);
/// Density–EPE and density–D1 curves (Opt. vs Est.), the error-vs-σ distributions (paper Fig. 5),
/// sparsification curves; gnuplot (pngcairo) renders DIR/*.png from DIR/*.dat + DIR/*.gp.
/// Returns false (after writing the data and scripts) when gnuplot could not be run.
bool write_plots(const std::string& dir, const evaluation_report& r);

/// Runs gnuplot (the one found at configure time) on DIR/`script` inside DIR, its messages in
/// DIR/`script`.log. Returns whether it succeeded.
bool render_gnuplot(const std::string& dir, const std::string& script);
/// Colour-mapped disparity, ground truth, KITTI-colour error and uncertainty PNGs of one image,
/// plus DIR/<name>_overview.png stacking them.
void write_image_maps(const std::string& dir, const std::string& name,
                      const io::image<float>& disparity, const io::image<float>& ground_truth,
                      const io::image<float>& uncertainty, metrics::uncertainty_kind kind,
                      double max_disp);

// ------------------------------------------------------------------------------ inputs
struct input_files {
  std::string name, prediction, ground_truth, uncertainty;
};
/// Files or directories: a directory pairs each prediction with the ground truth (and
/// uncertainty) of the same file name, or else of the same stem (name without extension).
/// \throws sedloss::io_error naming the directory / missing counterpart.
std::vector<input_files> match_inputs(const std::string& prediction,
                                      const std::string& ground_truth,
                                      const std::string& uncertainty);
/// A list file: one "prediction ground_truth [uncertainty]" per line; '#' starts a comment;
/// relative paths are relative to `root` (if non-empty).
std::vector<input_files> read_list_file(const std::string& path, const std::string& root = {});

}  // namespace sedloss::evaluation
