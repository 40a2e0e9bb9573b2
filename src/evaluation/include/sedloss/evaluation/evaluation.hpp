#pragma once
/// \file evaluation.hpp
/// The offline evaluation driver behind `sedloss-eval` (and the trainer's `eval` subcommand):
/// images are added one at a time (name, disparity, ground truth, optional σ / log σ /
/// confidence), pooled into a sedloss::metrics::accumulator and also evaluated one by one;
/// the report is written as a table, JSON, CSV and gnuplot-rendered plots. The per-image work
/// (reading, checks, per-image metrics) can run for several images at once (add_all_files());
/// pooling is always in input order.
/// Library target sedloss::evaluation (src/evaluation; links sedloss::io, nlohmann-json stays
/// private).

#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "sedloss/io/formats.hpp"
#include "sedloss/metrics/accumulator.hpp"
#include "sedloss/metrics/offline_report.hpp"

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
/// "0.5,1,2,4": positive, finite thresholds in px (bad-k). \throws sedloss::invalid_argument
/// naming `flag` and the offending item.
std::vector<double> parse_thresholds(const std::string& text, const std::string& flag);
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
  /// Per-image colour maps for the first this many images only (negative: every image).
  int plot_images = 8;
  crop_window crop;
  metrics::offline_report_options offline;  ///< inlier rule of the reference's report
  /// A --mask value v selects the pixel when v >= mask_min (1: every nonzero integer value;
  /// 255: only Middlebury's mask0nocc.png non-occluded pixels).
  double mask_min = 1.0;
  double gt_png8_scale = 1.0;  ///< ground truth in the png8 format: disparity = value / this
  io::png_scalar_scale uncertainty_png;  ///< an uncertainty PNG reads as value / this
  /// The number of images that will be added (0: unknown). In exact mode the first image then
  /// sizes the pooled storage for all of them (one allocation), and a set whose stored pixels
  /// would not fit in the memory available is refused at that first image, not hours later.
  std::size_t expected_images = 0;
  /// The most bytes the exact mode's pooled pixels may take (0: no limit), e.g. the memory
  /// available (sedloss::cli::available_memory_bytes()). Checked with expected_images.
  std::uint64_t memory_limit_bytes = 0;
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
  /// The reference's statistic.txt values over the pooled pixels; only the exact accumulator
  /// (which stores the pixels) gives them.
  bool has_offline = false;
  metrics::offline_report offline;
  /// D1-bg / D1-fg / D1-all over noc and all (KITTI devkit), when images came with a noc ground
  /// truth or an object map.
  bool has_kitti = false;
  metrics::kitti_d1_counts kitti;
};

/// Optional per-image maps beside the prediction, of its size (width 0: not given).
struct image_regions {
  io::image<float> mask;     ///< evaluate where mask >= evaluation_options::mask_min
  io::image<float> gt_noc;   ///< KITTI disp_noc: the non-occluded ground truth
  io::image<float> obj_map;  ///< KITTI obj_map: nonzero = foreground object
};

// ------------------------------------------------------------------------------ inputs
struct input_files {
  std::string name, prediction, ground_truth, uncertainty;
  std::string mask, gt_noc, obj_map;  ///< optional companions (empty: none)
};

/// One image read, checked, gathered and evaluated on its own by evaluator::prepare(), not yet
/// pooled. Preparing touches nothing an evaluator shares, so images can be prepared in parallel
/// and then committed in their order (add_all_files()).
struct prepared_image {
  image_result result;                                    ///< with the per-image report
  io::image<float> disparity, ground_truth, uncertainty;  ///< after the crop
  image_regions regions;
  std::vector<std::uint8_t> mask;  ///< the --mask selection within the gt rule (empty: none)
  metrics::sample_set samples;
  log_histogram distribution;  ///< of this image's ε and σ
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
                                     const std::string& source_uncertainty = {},
                                     const image_regions& regions = {});
  /// Reads the files (ground truth in `gt_format`) and adds them; io_error names the file. The
  /// ground truth is read first: without a crop, a prediction of another size is refused from
  /// its header, as is an uncertainty map of another size than the prediction.
  const metrics::metrics_report& add_files(
      const std::string& name, const std::string& prediction, const std::string& ground_truth,
      const std::string& uncertainty,
      io::disparity_format gt_format = io::disparity_format::automatic);
  /// The same for `in`, with its mask, noc ground truth and object map (each of the
  /// prediction's size, else io_error naming the file).
  const metrics::metrics_report& add_files(
      const input_files& in, io::disparity_format gt_format = io::disparity_format::automatic);

  /// add() in two steps: prepare() does all the per-image work (const, safe to call from
  /// several threads at once), commit() pools the result; commit(prepare(...)) is add(...).
  prepared_image prepare(const std::string& name, io::image<float> disparity,
                         io::image<float> ground_truth, io::image<float> uncertainty = {},
                         const std::string& source_prediction = {},
                         const std::string& source_ground_truth = {},
                         const std::string& source_uncertainty = {},
                         const image_regions& regions = {}) const;
  /// add_files() in two steps, as prepare() / commit().
  prepared_image prepare_files(const input_files& in, io::disparity_format gt_format =
                                                          io::disparity_format::automatic) const;
  const metrics::metrics_report& commit(prepared_image image);
  std::size_t image_count() const noexcept { return images_.size(); }
  evaluation_report report() const;
  /// An uncertainty map for options().accumulator.kind: PFM or NPY values, or a one-channel PNG
  /// as value / options().uncertainty_png (16-bit: / 256, 8-bit: / 255 by default); a log σ PNG
  /// is refused (PNG holds no negative values). \throws sedloss::io_error naming the file.
  io::image<float> read_uncertainty(const std::string& path,
                                    const io::expected_size& expected = {}) const;

 private:
  /// Exact mode, at the first image: reserves the pooled storage for expected_images of its
  /// size, or refuses a set above memory_limit_bytes.
  void plan_pooled_storage(std::size_t first_image_pixels);

  evaluation_options options_;
  metrics::accumulator pooled_;
  std::vector<image_result> images_;
  log_histogram distribution_;
  metrics::kitti_d1_counts kitti_;
};

/// Adds `inputs` to `ev` in their order, with up to `threads` images prepared at a time
/// (reading, checks, the per-image metrics; 0: one per hardware thread). Pooling stays in input
/// order, so every number is the same for any thread count. progress(i, report) runs after the
/// i-th image (0-based) is added. The first failing image in input order stops the run: its
/// exception is rethrown once the workers have stopped, and nothing after it is added.
void add_all_files(
    evaluator& ev, const std::vector<input_files>& inputs, io::disparity_format gt_format,
    int threads,
    const std::function<void(std::size_t, const metrics::metrics_report&)>& progress = {});

// ------------------------------------------------------------------------------ outputs
// Every file below is written whole or not at all (io::write_file_atomically): a failed run
// leaves an existing output as it was. Names and file names that are not valid UTF-8 are
// written with each invalid byte as the four characters \xNN (Python's "backslashreplace"), so
// that the JSON and CSV are always valid UTF-8.
std::string format_table(const evaluation_report& r);
std::string to_json(const evaluation_report& r, bool per_image);
void write_json(const std::string& path, const evaluation_report& r, bool per_image);
/// The reference's statistic.txt (post_process/generate_statistic.py of SEDNet) from
/// r.offline, in its layout (PrettyTable tables, numbers as Python prints them) so that the two
/// files can be compared with diff; see tools/README.md for the differences that remain.
/// \throws sedloss::invalid_argument when the report has no offline values (histogram mode).
std::string format_offline_report(const evaluation_report& r);
void write_offline_report(const std::string& path, const evaluation_report& r);
/// One row per image (when there are per-image results) and a final "ALL" row (pooled).
void write_csv(const std::string& path, const evaluation_report& r);
/// Density–EPE and density–D1 curves (Opt. vs Est.), the error-vs-σ distributions (paper Fig. 5),
/// sparsification curves; gnuplot (pngcairo) renders DIR/*.png from DIR/*.dat + DIR/*.gp.
/// Returns false (after writing the data and scripts) when gnuplot could not be run.
/// `progress` (optional) is called with (k, total, script) before gnuplot renders each figure.
bool write_plots(const std::string& dir, const evaluation_report& r,
                 const std::function<void(int, int, const std::string&)>& progress = {});

/// Runs gnuplot (the one found at configure time) on DIR/`script` inside DIR, its messages in
/// DIR/`script`.log. Returns whether it succeeded.
bool render_gnuplot(const std::string& dir, const std::string& script);
/// Colour-mapped disparity, ground truth, KITTI-colour error and uncertainty PNGs of one image,
/// plus DIR/<name>_overview.png stacking them.
void write_image_maps(const std::string& dir, const std::string& name,
                      const io::image<float>& disparity, const io::image<float>& ground_truth,
                      const io::image<float>& uncertainty, metrics::uncertainty_kind kind,
                      double max_disp);

/// Files or directories: a directory pairs each prediction with the ground truth (and
/// uncertainty) of the same file name, or else of the same stem (name without extension).
/// \throws sedloss::io_error naming the directory / missing counterpart.
std::vector<input_files> match_inputs(const std::string& prediction,
                                      const std::string& ground_truth,
                                      const std::string& uncertainty);
/// Sets `field` of every input from `path`: a directory pairs each prediction with its file of
/// the same name (or stem), a file serves every image. `flag` names the option in messages.
/// \throws sedloss::io_error naming the directory or the missing counterpart.
void attach_companion(std::vector<input_files>& inputs, const std::string& path,
                      std::string input_files::*field, const std::string& flag);
/// A mask or object map: 8-bit PNG (gray; 16-bit scaled to 8 bits), or NPY / PFM values.
io::image<float> read_region_map(const std::string& path, const io::expected_size& expected = {});
/// A list file: one "prediction ground_truth [uncertainty]" per line; '#' starts a comment;
/// relative paths are relative to `root` (if non-empty).
std::vector<input_files> read_list_file(const std::string& path, const std::string& root = {});

}  // namespace sedloss::evaluation
