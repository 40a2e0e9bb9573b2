// sedloss-eval end to end: files written here (NPY, PFM, KITTI PNG), the CLI run with
// std::system, its JSON checked against metrics computed independently in this file.
#include <doctest/doctest.h>
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numeric>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "sedloss/evaluation/evaluation.hpp"
#include "sedloss/io/formats.hpp"
#include "support/png_header.hpp"
#include "support/scratch_dir.hpp"

namespace fs = std::filesystem;
using sedloss::io::image;
using json = nlohmann::json;

namespace {

/// Kept after the run when SEDLOSS_KEEP_TEST_FILES is set (to look at the plots).
fs::path work_dir() {
  static const scratch_dir d("sedloss_test_eval_");
  return d.path;
}
std::string at(const std::string& name) { return (work_dir() / name).string(); }

struct scene {
  image<float> pred, gt, sigma;
};

/// A synthetic stereo result: a slanted, wavy ground truth (multiples of 1/256 so that every
/// format stores it exactly), holes and far pixels without ground truth, Laplace errors whose
/// scale σ is larger near "edges".
scene make_scene(int w, int h, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-0.5f, 0.5f);
  scene s{{w, h, 1, {}}, {w, h, 1, {}}, {w, h, 1, {}}};
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      float g = 10.0f + 40.0f * static_cast<float>(x) / static_cast<float>(w) +
                6.0f * std::sin(0.15f * static_cast<float>(y));
      g = std::round(g * 256.0f) / 256.0f;
      if (x < 8 && y < 20) g = 0.0f;  // no ground truth
      if (y > h - 4) g = 230.0f;      // beyond max_disp
      const bool edge = (x / 16 + y / 16) % 3 == 0;
      const float sigma = edge ? 2.5f : 0.4f;
      const float lap = -sigma * std::copysign(std::log(1.0f - 2.0f * std::fabs(u(rng))), u(rng));
      s.gt.data.push_back(g);
      s.pred.data.push_back(std::max(0.0f, (g > 0 && g < 200 ? g : 30.0f) + lap));
      // + a global counter · 1e-5: no two pixels of any scene share a σ (no ties to rank)
      static int counter = 0;
      s.sigma.data.push_back(sigma * std::exp(0.3f * u(rng)) +
                             1e-5f * static_cast<float>(counter++));
    }
  return s;
}

int run(const std::string& args, const std::string& log = "cli.log") {
  const std::string cmd = std::string(SEDLOSS_EVAL_EXE) + " " + args + " > " + at(log) + " 2>&1";
  const int status = std::system(cmd.c_str());
  return status;
}
/// The exit status of a run(), or 128 + the signal that ended it.
int exit_code(int status) {
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}
std::string text_of(const std::string& path) {
  std::ifstream f(path);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}
json json_of(const std::string& path) { return json::parse(text_of(path)); }

// ---------------------------------------------------------------- independent reference metrics

struct reference {
  std::size_t n = 0;
  double epe = 0, d1 = 0, thres1 = 0, thres3 = 0, ape_mean = 0, ape_median = 0, auc_opt = 0,
         auc_est = 0, auc_d1_opt = 0, pearson = 0;
  std::vector<double> curve_opt, curve_est;
};

reference compute_reference(const std::vector<scene>& scenes, double max_disp = 192) {
  std::vector<double> e, g, s;
  for (const scene& sc : scenes)
    for (std::size_t i = 0; i < sc.gt.data.size(); ++i) {
      const float gt = sc.gt.data[i];
      if (!(gt > 0 && gt < max_disp)) continue;
      e.push_back(std::fabs(sc.pred.data[i] - gt));
      g.push_back(gt);
      s.push_back(sc.sigma.data[i]);
    }
  reference r;
  r.n = e.size();
  const double n = static_cast<double>(r.n);
  std::size_t outliers = 0, t1 = 0, t3 = 0;
  double ape = 0, me = 0, ms = 0;
  for (std::size_t i = 0; i < r.n; ++i) {
    r.epe += e[i] / n;
    outliers += e[i] > 3 && e[i] / g[i] > 0.05;
    t1 += e[i] > 1;
    t3 += e[i] > 3;
    ape += std::fabs(e[i] - s[i]);
    me += e[i] / n;
    ms += s[i] / n;
  }
  r.d1 = static_cast<double>(outliers) / n;
  r.thres1 = static_cast<double>(t1) / n;
  r.thres3 = static_cast<double>(t3) / n;
  r.ape_mean = ape / n;
  double sxy = 0, sxx = 0, syy = 0;
  for (std::size_t i = 0; i < r.n; ++i) {
    sxy += (e[i] - me) * (s[i] - ms);
    sxx += (e[i] - me) * (e[i] - me);
    syy += (s[i] - ms) * (s[i] - ms);
  }
  r.pearson = sxy / std::sqrt(sxx * syy);
  // density curves by full sort (σ has no ties here: continuous noise)
  const auto curve = [&](const std::vector<double>& key) {
    std::vector<std::size_t> order(r.n);
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(),
                     [&](std::size_t a, std::size_t b) { return key[a] < key[b]; });
    std::vector<double> c{0.0};
    for (int i = 1; i <= 20; ++i) {
      const std::size_t k = static_cast<std::size_t>(i) * r.n / 20;
      double sum = 0;
      for (std::size_t j = 0; j < k; ++j) sum += e[order[j]];
      c.push_back(sum / static_cast<double>(k));
    }
    return c;
  };
  r.curve_opt = curve(e);
  r.curve_est = curve(s);
  const auto trapz = [](const std::vector<double>& c) {
    double a = 0;
    for (std::size_t i = 1; i < c.size(); ++i) a += 0.5 * (c[i - 1] + c[i]) / 20.0;
    return 100 * a;
  };
  r.auc_opt = trapz(r.curve_opt);
  r.auc_est = trapz(r.curve_est);
  r.auc_d1_opt = 100 * (r.d1 + (1 - r.d1) * std::log(1 - r.d1));
  // APE median over the int(0.95 n) smallest errors
  std::vector<std::size_t> order(r.n);
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return e[a] < e[b]; });
  std::vector<double> m;
  for (std::size_t j = 0; j < static_cast<std::size_t>(0.95 * n); ++j)
    m.push_back(std::fabs(e[order[j]] - s[order[j]]));
  std::sort(m.begin(), m.end());
  r.ape_median = m.size() % 2 ? m[m.size() / 2] : 0.5 * (m[m.size() / 2 - 1] + m[m.size() / 2]);
  return r;
}

void check_against(const json& j, const reference& r) {
  CHECK(j.at("n_pixels").get<std::size_t>() == r.n);
  CHECK(j.at("epe").get<double>() == doctest::Approx(r.epe).epsilon(1e-9));
  CHECK(j.at("d1").get<double>() == doctest::Approx(r.d1).epsilon(1e-12));
  CHECK(j.at("thres1").get<double>() == doctest::Approx(r.thres1).epsilon(1e-12));
  CHECK(j.at("thres3").get<double>() == doctest::Approx(r.thres3).epsilon(1e-12));
  CHECK(j.at("ape_mean").get<double>() == doctest::Approx(r.ape_mean).epsilon(1e-9));
  CHECK(j.at("ape_median").get<double>() == doctest::Approx(r.ape_median).epsilon(1e-9));
  CHECK(j.at("auc_opt").get<double>() == doctest::Approx(r.auc_opt).epsilon(1e-9));
  CHECK(j.at("auc_est").get<double>() == doctest::Approx(r.auc_est).epsilon(1e-9));
  CHECK(j.at("auc_d1_opt").get<double>() == doctest::Approx(r.auc_d1_opt).epsilon(1e-9));
  CHECK(j.at("pearson").get<double>() == doctest::Approx(r.pearson).epsilon(1e-9));
  const auto co = j.at("curve_opt").get<std::vector<double>>();
  const auto ce = j.at("curve_est").get<std::vector<double>>();
  REQUIRE(co.size() == 21);
  REQUIRE(ce.size() == 21);
  for (std::size_t i = 0; i < 21; ++i) {
    CHECK(co[i] == doctest::Approx(r.curve_opt[i]).epsilon(1e-9));
    CHECK(ce[i] == doctest::Approx(r.curve_est[i]).epsilon(1e-9));
  }
  for (const char* key : {"thres2", "auc_d1_est", "ause", "aurg", "kl"})
    CHECK(j.at(key).is_number());
}

}  // namespace

TEST_CASE(
    "sedloss-eval: one image from NPY, PFM and KITTI PNG ground truth gives the reference "
    "numbers") {
  const scene s = make_scene(160, 96, 1);
  sedloss::io::write_npy(at("pred.npy"), s.pred);
  sedloss::io::write_npy(at("sigma.npy"), s.sigma);
  sedloss::io::write_npy(at("gt.npy"), s.gt);
  sedloss::io::write_pfm(at("gt.pfm"), s.gt, false);
  sedloss::io::write_kitti_disparity(at("gt.png"), s.gt);
  const reference r = compute_reference({s});
  for (const char* gt : {"gt.npy", "gt.pfm", "gt.png"}) {
    CAPTURE(gt);
    REQUIRE(run("--disp " + at("pred.npy") + " --gt " + at(gt) + " --uncert " + at("sigma.npy") +
                " --json " + at("one.json")) == 0);
    check_against(json_of(at("one.json")), r);
  }
  // the table on stdout
  const std::string table = text_of(at("cli.log"));
  CHECK(table.find("EPE") != std::string::npos);
  CHECK(table.find("AUC EPE est.") != std::string::npos);
  // the same through log σ and a confidence (1/σ): same ranking
  std::vector<float> log_sigma, conf;
  for (float v : s.sigma.data) {
    log_sigma.push_back(std::log(v));
    conf.push_back(1.0f / v);
  }
  sedloss::io::write_npy(at("log_sigma.npy"), image<float>{160, 96, 1, log_sigma});
  sedloss::io::write_pfm(at("conf.pfm"), image<float>{160, 96, 1, conf});
  REQUIRE(run("--disp " + at("pred.npy") + " --gt " + at("gt.npy") + " --log-uncert " +
              at("log_sigma.npy") + " --json " + at("log.json")) == 0);
  CHECK(json_of(at("log.json")).at("auc_est").get<double>() ==
        doctest::Approx(r.auc_est).epsilon(1e-6));
  REQUIRE(run("--disp " + at("pred.npy") + " --gt " + at("gt.npy") + " --conf " + at("conf.pfm") +
              " --json " + at("conf.json")) == 0);
  const json jc = json_of(at("conf.json"));
  CHECK(jc.at("auc_est").get<double>() == doctest::Approx(r.auc_est).epsilon(1e-6));
  CHECK(jc.at("ape_mean").is_null());  // no σ for a confidence
  // the histogram accumulator agrees within its reported bound
  REQUIRE(run("--disp " + at("pred.npy") + " --gt " + at("gt.npy") + " --uncert " +
              at("sigma.npy") + " --accumulator histogram --json " + at("hist.json")) == 0);
  const json jh = json_of(at("hist.json"));
  CHECK(std::fabs(jh.at("auc_est").get<double>() - r.auc_est) <=
        jh.at("auc_error_bounds").at("auc_est").get<double>() + 1e-9);
  CHECK(jh.at("epe").get<double>() == doctest::Approx(r.epe).epsilon(1e-9));
}

TEST_CASE("sedloss-eval: directories, a list file, --per-image, CSV, --max-disp, --crop, plots") {
  fs::create_directories(at("pred"));
  fs::create_directories(at("gt"));
  fs::create_directories(at("unc"));
  std::vector<scene> scenes;
  std::ofstream list(at("list.txt"));
  list << "# prediction ground_truth sigma\n";
  for (int i = 0; i < 3; ++i) {
    scenes.push_back(make_scene(120 + 8 * i, 64, 10 + static_cast<unsigned>(i)));
    const std::string name = "img" + std::to_string(i);
    sedloss::io::write_npy(at("pred/" + name + ".npy"), scenes.back().pred);
    sedloss::io::write_kitti_disparity(at("gt/" + name + ".png"), scenes.back().gt);
    sedloss::io::write_pfm(at("unc/" + name + ".pfm"), scenes.back().sigma);
    list << "pred/" << name << ".npy gt/" << name << ".png unc/" << name << ".pfm\n";
  }
  list.close();
  const reference r = compute_reference(scenes);
  REQUIRE(run("--disp " + at("pred") + " --gt " + at("gt") + " --uncert " + at("unc") +
              " --per-image --json " + at("dir.json") + " --csv " + at("dir.csv") + " --plots " +
              at("plots")) == 0);
  const json j = json_of(at("dir.json"));
  check_against(j, r);
  REQUIRE(j.at("images").size() == 3);
  CHECK(j.at("images")[1].at("name") == "img1");
  check_against(j.at("images")[2], compute_reference({scenes[2]}));
  CHECK(j.at("per_image_mean").at("n_images") == 3);
  const double mean_epe = (compute_reference({scenes[0]}).epe + compute_reference({scenes[1]}).epe +
                           compute_reference({scenes[2]}).epe) /
                          3;
  CHECK(j.at("per_image_mean").at("epe").get<double>() == doctest::Approx(mean_epe).epsilon(1e-9));
  const std::string csv = text_of(at("dir.csv"));
  CHECK(std::count(csv.begin(), csv.end(), '\n') == 5);  // header, 3 images, ALL
  CHECK(csv.find("\nALL,") != std::string::npos);
  for (const char* f : {"img0_disp.png", "img0_error.png", "img0_uncert.png", "img2_overview.png",
                        "density.dat", "density_epe.gp", "distribution.gp", "sparsification.gp",
                        "calibration.dat", "calibration.gp"})
    CHECK_MESSAGE(fs::exists(at(std::string("plots/") + f)), f);
  if (std::system("gnuplot --version > /dev/null 2>&1") == 0)
    for (const char* f : {"density_epe.png", "density_d1.png", "distribution.png",
                          "sparsification.png", "calibration.png"})
      CHECK_MESSAGE(fs::exists(at(std::string("plots/") + f)), f);
  // no legend inside a plot area, where it could cover a curve: every key is placed outside
  for (const char* f : {"density_epe.gp", "density_d1.gp", "distribution.gp", "sparsification.gp",
                        "calibration.gp"}) {
    std::istringstream script(text_of(at(std::string("plots/") + f)));
    int placed = 0;
    for (std::string line; std::getline(script, line);)
      if (line.rfind("set key ", 0) == 0 && line.find(" box ") == std::string::npos) {
        ++placed;
        CHECK_MESSAGE(line.find("outside") != std::string::npos, f << ": " << line);
      }
    CHECK_MESSAGE(placed > 0, f);
  }
  // the list file (paths relative to --root) gives the same pooled numbers
  REQUIRE(run("--list " + at("list.txt") + " --root " + work_dir().string() + " --json " +
              at("list.json")) == 0);
  check_against(json_of(at("list.json")), r);
  // --max-disp moves the validity rule
  REQUIRE(run("--list " + at("list.txt") + " --root " + work_dir().string() +
              " --max-disp 40 --json " + at("md.json")) == 0);
  CHECK(json_of(at("md.json")).at("n_pixels").get<std::size_t>() ==
        compute_reference(scenes, 40).n);
  // --crop W,H keeps the bottom-left window of the prediction (and of a same-size ground truth)
  REQUIRE(run("--disp " + at("pred/img0.npy") + " --gt " + at("gt/img0.png") +
              " --crop 100,50 --json " + at("crop.json")) == 0);
  scene c{{100, 50, 1, {}}, {100, 50, 1, {}}, {100, 50, 1, {}}};
  for (int y = 14; y < 64; ++y)
    for (int x = 0; x < 100; ++x) {
      c.pred.data.push_back(scenes[0].pred.at(x, y));
      c.gt.data.push_back(scenes[0].gt.at(x, y));
      c.sigma.data.push_back(scenes[0].sigma.at(x, y));
    }
  const json jc = json_of(at("crop.json"));
  CHECK(jc.at("n_pixels").get<std::size_t>() == compute_reference({c}).n);
  CHECK(jc.at("epe").get<double>() == doctest::Approx(compute_reference({c}).epe).epsilon(1e-9));
  CHECK(jc.at("auc_est").is_null());  // no uncertainty given
}

TEST_CASE("sedloss-eval: unreadable or mismatched input -> non-zero exit naming the file") {
  const scene s = make_scene(40, 30, 3);
  const scene t = make_scene(41, 30, 4);
  sedloss::io::write_npy(at("p.npy"), s.pred);
  sedloss::io::write_npy(at("g.npy"), s.gt);
  sedloss::io::write_npy(at("other.npy"), t.gt);
  {
    std::ofstream f(at("corrupt.pfm"));
    f << "Pf\n40 30\n-1\nshort";
  }
  const auto fails_naming = [&](const std::string& args, const std::string& file) {
    CAPTURE(args);
    CHECK(run(args, "err.log") != 0);
    const std::string msg = text_of(at("err.log"));
    CHECK_MESSAGE(msg.find(file) != std::string::npos, msg);
  };
  fails_naming("--disp " + at("p.npy") + " --gt " + at("missing.png"), "missing.png");
  fails_naming("--disp " + at("p.npy") + " --gt " + at("other.npy"), "other.npy");
  fails_naming("--disp " + at("p.npy") + " --gt " + at("corrupt.pfm"), "corrupt.pfm");
  fails_naming("--disp " + at("p.npy") + " --gt " + at("g.npy") + " --uncert " + at("other.npy"),
               "other.npy");
  fails_naming("--disp " + at("p.npy") + " --gt " + at("g.npy") + " --gt-format kitti", "g.npy");
  CHECK(run("--disp " + at("p.npy"), "err.log") != 0);
  CHECK(run("--disp " + at("p.npy") + " --gt " + at("g.npy") + " --uncert a --conf b", "err.log") !=
        0);
}

TEST_CASE("sedloss-eval agrees with a numpy/torch re-statement of the reference evaluation") {
  if (std::system("/usr/bin/python3 -c 'import numpy, torch' > /dev/null 2>&1") != 0) {
    MESSAGE("/usr/bin/python3 with numpy and torch not available: skipped");
    return;
  }
  scene s = make_scene(200, 120, 42);
  std::vector<float> log_sigma;
  for (float v : s.sigma.data) log_sigma.push_back(std::log(v));
  sedloss::io::write_npy(at("ref_pred.npy"), s.pred);
  sedloss::io::write_npy(at("ref_gt.npy"), s.gt);
  sedloss::io::write_npy(at("ref_log_sigma.npy"), image<float>{200, 120, 1, log_sigma});
  REQUIRE(run("--disp " + at("ref_pred.npy") + " --gt " + at("ref_gt.npy") + " --log-uncert " +
              at("ref_log_sigma.npy") + " --json " + at("ref.json")) == 0);
  const std::string cmd = std::string("/usr/bin/python3 ") + SEDLOSS_REFERENCE_EVAL + " " +
                          at("ref_pred.npy") + " " + at("ref_gt.npy") + " " +
                          at("ref_log_sigma.npy") + " " + at("ref.json") + " 1e-5 > " +
                          at("ref.log") + " 2>&1";
  const int status = std::system(cmd.c_str());
  CHECK_MESSAGE(status == 0, text_of(at("ref.log")));
}

TEST_CASE(
    "sedloss-eval: a --crop that overflows int is refused naming --crop, the map and the file") {
  const scene s = make_scene(40, 30, 5);
  sedloss::io::write_npy(at("crop_p.npy"), s.pred);
  sedloss::io::write_npy(at("crop_g.npy"), s.gt);
  for (const char* crop :
       {"2147483647,0,2,2", "1,1,2147483647,2147483647", "0,2147483647,1,1", "2147483647,2"}) {
    CAPTURE(crop);
    CHECK(exit_code(
              run("--disp " + at("crop_p.npy") + " --gt " + at("crop_g.npy") + " --crop " + crop,
                  "crop.log")) == 1);
    const std::string msg = text_of(at("crop.log"));
    CHECK_MESSAGE(msg.find("crop_p.npy: --crop " + std::string(crop) +
                           " does not fit the 40x30 map") != std::string::npos,
                  msg);
  }
}

TEST_CASE("sedloss-eval: file names that are not UTF-8 give valid JSON and CSV, bytes as \\xNN") {
  const scene s = make_scene(40, 30, 6);
  const std::string bad = "bad\xff\xfe", good = "gr\xc3\xbcn";  // not UTF-8, and UTF-8
  sedloss::io::write_npy(at(bad + ".npy"), s.pred);
  sedloss::io::write_npy(at(good + ".npy"), s.pred);
  sedloss::io::write_npy(at("names_gt.npy"), s.gt);
  {
    std::ofstream list(at("names.txt"));
    list << at(bad + ".npy") << " " << at("names_gt.npy") << "\n"
         << at(good + ".npy") << " " << at("names_gt.npy") << "\n";
  }
  std::ofstream(at("names.json")) << "{\"an\": \"earlier run\"}\n";  // replaced by this run
  REQUIRE(exit_code(run("--list " + at("names.txt") + " --per-image --quiet --json " +
                        at("names.json") + " --csv " + at("names.csv"))) == 0);
  const json j = json_of(at("names.json"));  // throws unless valid JSON (and valid UTF-8)
  REQUIRE(j.at("images").size() == 2);
  CHECK(j.at("images")[0].at("name") == "bad\\xff\\xfe");
  CHECK(j.at("images")[0].at("prediction") == at("bad\\xff\\xfe.npy"));
  CHECK(j.at("images")[1].at("name") == good);  // valid UTF-8 is kept as it is
  const std::string csv = text_of(at("names.csv"));
  CHECK(csv.find("\nbad\\xff\\xfe,") != std::string::npos);
  CHECK(csv.find("\n" + good + ",") != std::string::npos);
}

TEST_CASE("sedloss-eval: a failed run leaves an existing JSON as it was") {
  const scene s = make_scene(40, 30, 7);
  sedloss::io::write_npy(at("keep_p.npy"), s.pred);
  sedloss::io::write_npy(at("keep_g.npy"), s.gt);
  sedloss::io::write_npy(at("keep_s.npy"), s.sigma);
  const std::string before = "{\"an\": \"earlier run\"}\n";
  std::ofstream(at("keep.json")) << before;
  const std::string args = "--disp " + at("keep_p.npy") + " --gt " + at("keep_g.npy") +
                           " --uncert " + at("keep_s.npy") + " --per-image --quiet --json " +
                           at("keep.json");
  // an input error: no output is written
  CHECK(exit_code(run("--disp " + at("keep_p.npy") + " --gt " + at("missing.npy") + " --json " +
                      at("keep.json"))) == 1);
  CHECK(text_of(at("keep.json")) == before);
  // a write that fails half-way (a file size limit of 2 KiB, like a full disk)
  const std::string limited = "sh -c \"trap '' XFSZ; ulimit -f 4; exec " +
                              std::string(SEDLOSS_EVAL_EXE) + " " + args + "\" > /dev/null 2> " +
                              at("keep.log");
  CHECK(exit_code(std::system(limited.c_str())) == 1);
  const std::string msg = text_of(at("keep.log"));
  CHECK_MESSAGE(msg.find(at("keep.json") + ": write error") != std::string::npos, msg);
  CHECK(text_of(at("keep.json")) == before);
  for (const auto& e : fs::directory_iterator(work_dir()))
    CHECK_MESSAGE(e.path().filename().string().find("keep.json.tmp") == std::string::npos,
                  e.path());
  // and without the limit the same run replaces it whole
  REQUIRE(exit_code(run(args)) == 0);
  CHECK(json_of(at("keep.json")).at("n_pixels").get<std::size_t>() > 0);
}

TEST_CASE(
    "sedloss-eval: a prediction declaring another size than the ground truth is refused "
    "from its header") {
  const scene s = make_scene(40, 30, 8);
  sedloss::io::write_npy(at("hdr_g.npy"), s.gt);
  sedloss::io::write_kitti_disparity(at("hdr_p.png"), s.pred);
  // the same file declaring 4096 x 4096 (32 MiB of 16-bit values to decode): not decoded
  std::ifstream in(at("hdr_p.png"), std::ios::binary);
  const std::vector<std::uint8_t> png{std::istreambuf_iterator<char>(in),
                                      std::istreambuf_iterator<char>()};
  std::ofstream out(at("hdr_big.png"), std::ios::binary);
  const std::vector<std::uint8_t> big = png_header::with_declared_size(png, 4096, 4096);
  out.write(reinterpret_cast<const char*>(big.data()), static_cast<std::streamsize>(big.size()));
  out.close();
  CHECK(exit_code(run("--disp " + at("hdr_big.png") + " --gt " + at("hdr_g.npy"), "hdr.log")) == 1);
  std::string msg = text_of(at("hdr.log"));
  CHECK_MESSAGE(msg.find(at("hdr_big.png") +
                         ": declared image size 4096 x 4096 differs from the expected 40 x 30 of "
                         "the ground truth " +
                         at("hdr_g.npy")) != std::string::npos,
                msg);
  // an uncertainty map is checked against the prediction
  CHECK(exit_code(run("--disp " + at("hdr_p.png") + " --gt " + at("hdr_g.npy") + " --uncert " +
                          at("hdr_big.png"),
                      "hdr.log")) == 1);
  msg = text_of(at("hdr.log"));
  CHECK_MESSAGE(msg.find("differs from the expected 40 x 30 of the prediction " +
                         at("hdr_p.png")) != std::string::npos,
                msg);
}

TEST_CASE("sedloss-eval --report agrees with a numpy re-statement of the reference's report") {
  if (std::system("/usr/bin/python3 -c 'import numpy' > /dev/null 2>&1") != 0) {
    MESSAGE("/usr/bin/python3 with numpy not available: skipped");
    return;
  }
  const scene s = make_scene(160, 96, 21);
  sedloss::io::write_npy(at("rp_pred.npy"), s.pred);
  sedloss::io::write_npy(at("rp_gt.npy"), s.gt);
  sedloss::io::write_npy(at("rp_sigma.npy"), s.sigma);
  // σ on a 0.25 grid: large tie groups at every cut (the tie rule on both sides)
  image<float> coarse = s.sigma, log_sigma = s.sigma, conf = s.sigma;
  for (std::size_t i = 0; i < s.sigma.data.size(); ++i) {
    coarse.data[i] = std::max(0.25f, std::round(s.sigma.data[i] * 4.0f) / 4.0f);
    log_sigma.data[i] = std::log(s.sigma.data[i]);
    conf.data[i] = 1.0f / (1.0f + s.sigma.data[i]);
  }
  sedloss::io::write_npy(at("rp_coarse.npy"), coarse);
  sedloss::io::write_npy(at("rp_log.npy"), log_sigma);
  sedloss::io::write_npy(at("rp_conf.npy"), conf);
  struct variant {
    const char *file, *flag, *kind, *rule, *k;
  };
  for (const variant& v : {variant{"rp_sigma.npy", "--uncert", "sigma", "soft", "3"},
                           variant{"rp_coarse.npy", "--uncert", "sigma", "fixed", "5"},
                           variant{"rp_log.npy", "--log-uncert", "log_sigma", "none", "3"},
                           variant{"rp_conf.npy", "--conf", "confidence", "soft", "3"}}) {
    CAPTURE(v.file);
    REQUIRE(run("--disp " + at("rp_pred.npy") + " --gt " + at("rp_gt.npy") + " " + v.flag + " " +
                at(v.file) + " --inlier-rule " + v.rule + " --inlier-k " + v.k + " --json " +
                at("rp.json") + " --report " + at("rp.txt")) == 0);
    const std::string cmd = std::string("/usr/bin/python3 ") + SEDLOSS_REFERENCE_REPORT + " " +
                            at("rp_pred.npy") + " " + at("rp_gt.npy") + " " + at(v.file) + " " +
                            v.kind + " " + at("rp.json") + " " + at("rp.txt") + " " + v.rule + " " +
                            v.k + " 1e-6 > " + at("rp_py.log") + " 2>&1";
    const int status = std::system(cmd.c_str());
    CHECK_MESSAGE(exit_code(status) == 0, text_of(at("rp_py.log")));
  }
}

TEST_CASE("sedloss-eval --report: hand-computed values of a four-pixel map") {
  // gt 10 everywhere; errors 0.5, 1, 2, 8 (the last a D1 outlier); σ 1, 1, 1, 1
  const image<float> gt{4, 1, 1, {10, 10, 10, 10}}, pred{4, 1, 1, {10.5f, 9, 12, 18}},
      sigma{4, 1, 1, {1, 1, 1, 1}};
  sedloss::io::write_npy(at("h4_pred.npy"), pred);
  sedloss::io::write_npy(at("h4_gt.npy"), gt);
  sedloss::io::write_npy(at("h4_sigma.npy"), sigma);
  REQUIRE(run("--disp " + at("h4_pred.npy") + " --gt " + at("h4_gt.npy") + " --uncert " +
              at("h4_sigma.npy") + " --inlier-rule fixed --inlier-k 5 --json " + at("h4.json") +
              " --report " + at("h4.txt")) == 0);
  const json o = json_of(at("h4.json")).at("offline_report");
  // mean ε = 11.5 / 4; numpy's std: sqrt(mean(ε²) − mean²) = sqrt(69.25/4 − 2.875²)
  CHECK(o.at("global").at("error").at("mean").get<double>() == doctest::Approx(2.875));
  CHECK(o.at("global").at("error").at("std").get<double>() ==
        doctest::Approx(std::sqrt(69.25 / 4 - 2.875 * 2.875)));
  // signed d − d̂: −0.5, 1, −2, −8
  CHECK(o.at("global").at("signed_error").at("mean").get<double>() == doctest::Approx(-9.5 / 4));
  CHECK(o.at("global").at("d1").get<double>() == doctest::Approx(0.25));
  CHECK(o.at("inlier_fraction").get<double>() == doctest::Approx(0.75));  // ε < 5
  // keypoints: cuts ⌊4i/20⌋ = 0 for i < 5 (the largest, as the reference's index −1), then 1…
  const auto& kp = o.at("keypoints").at("error");
  CHECK(kp[0].get<double>() == 0.0);
  CHECK(kp[1].get<double>() == 8.0);
  CHECK(kp[5].get<double>() == 0.5);
  CHECK(kp[10].get<double>() == 1.0);
  CHECK(kp[20].get<double>() == 8.0);
  CHECK(o.at("keypoints").at("error_inliers")[20].get<double>() == 2.0);
  // ε ≤ kσ: k = 1 → 2 pixels, mean 0.75; k = 2 → 3 pixels; k = 8 → all
  CHECK(o.at("s_vs_prediction").at("fraction")[0].get<double>() == doctest::Approx(0.5));
  CHECK(o.at("s_vs_prediction").at("epe")[0].get<double>() == doctest::Approx(0.75));
  CHECK(o.at("s_vs_prediction").at("fraction")[1].get<double>() == doctest::Approx(0.75));
  CHECK(o.at("s_vs_prediction").at("fraction")[4].get<double>() == doctest::Approx(1.0));
  const std::string txt = text_of(at("h4.txt"));
  CHECK(txt.rfind("inliers def: epe< 5\ninliers pct: 0.7500\n", 0) == 0);
  // PrettyTable's centring: an odd slack goes left of even-length text ("0.25" in a 5-wide
  // column), right of odd-length text ("<= 1s" in a 6-wide one); the EPE column is 6 wide for
  // "1.1667" (k = 2: the mean of 0.5, 1, 2)
  CHECK_MESSAGE(txt.find("|      D1      |  0.25 |   -    |") != std::string::npos, txt);
  CHECK_MESSAGE(txt.find("| <= 1s  |   50.0  |  0.75  |") != std::string::npos, txt);
  CHECK_MESSAGE(txt.find("| <= 2s  |   75.0  | 1.1667 |") != std::string::npos, txt);
  // the histogram accumulator does not store the pixels: --report is refused, naming both
  CHECK(exit_code(run("--disp " + at("h4_pred.npy") + " --gt " + at("h4_gt.npy") + " --uncert " +
                          at("h4_sigma.npy") + " --accumulator histogram --report " + at("h4h.txt"),
                      "h4h.log")) == 1);
  CHECK(text_of(at("h4h.log")).find("--report needs --accumulator exact") != std::string::npos);
}

TEST_CASE("sedloss-eval --gt-noc --obj-map: KITTI D1-bg / D1-fg / D1-all on a hand-made map") {
  // 8 pixels, gt 20 except pixel 2 (100: ε = 4 is under 5 % of it) and pixel 7 (230: beyond
  // --max-disp 192, but a valid KITTI pixel); pixels 6, 7 occluded (0 in disp_noc);
  // foreground = pixels 3, 4, 5, 7. Errors 0, 4, 4, 10, 0.5, 5, 7, 1: outliers 1, 3, 5, 6.
  const image<float> gt{8, 1, 1, {20, 20, 100, 20, 20, 20, 20, 230}},
      pred{8, 1, 1, {20, 24, 104, 30, 20.5f, 25, 27, 231}},
      noc{8, 1, 1, {20, 20, 100, 20, 20, 20, 0, 0}};
  const sedloss::io::image<std::uint8_t> obj{8, 1, 1, {0, 0, 0, 1, 1, 1, 0, 1}};
  sedloss::io::write_kitti_disparity(at("k_pred.png"), pred);
  sedloss::io::write_kitti_disparity(at("k_gt.png"), gt);
  sedloss::io::write_kitti_disparity(at("k_noc.png"), noc);
  sedloss::io::write_png8(at("k_obj.png"), obj);
  const std::string common = "--disp " + at("k_pred.png") + " --gt " + at("k_gt.png") +
                             " --gt-noc " + at("k_noc.png") + " --obj-map " + at("k_obj.png");
  REQUIRE(run(common + " --json " + at("k.json")) == 0);
  json k = json_of(at("k.json")).at("kitti");
  // noc: bg {0, 1, 2} → 1 of 3; fg {3, 4, 5} → 2 of 3; all 3 of 6
  CHECK(k.at("noc").at("d1_bg").get<double>() == doctest::Approx(1.0 / 3));
  CHECK(k.at("noc").at("d1_fg").get<double>() == doctest::Approx(2.0 / 3));
  CHECK(k.at("noc").at("d1_all").get<double>() == doctest::Approx(0.5));
  // all, gt < 192: bg {0, 1, 2, 6} → 2 of 4; fg {3, 4, 5} → 2 of 3; all 4 of 7
  CHECK(k.at("all").at("d1_bg").get<double>() == doctest::Approx(0.5));
  CHECK(k.at("all").at("d1_fg").get<double>() == doctest::Approx(2.0 / 3));
  CHECK(k.at("all").at("d1_all").get<double>() == doctest::Approx(4.0 / 7));
  CHECK(k.at("all").at("n_all").get<int>() == 7);
  const std::string table = text_of(at("cli.log"));
  CHECK_MESSAGE(table.find("D1-bg") != std::string::npos, table);
  // one unit with the JSON: fractions (4 / 7 = 0.571428…), in the KITTI rows and the D1 row
  CHECK_MESSAGE(table.find(" 0.5714\n") != std::string::npos, table);  // all: D1-all
  CHECK_MESSAGE(table.find(" 0.57143") != std::string::npos, table);   // pooled D1
  CHECK_MESSAGE(table.find("57.14") == std::string::npos, table);      // no longer in %
  CHECK_MESSAGE(table.find("fractions") != std::string::npos, table);
  // --protocol kitti: the devkit counts every gt > 0, so pixel 7 joins fg and all
  REQUIRE(run(common + " --protocol kitti --json " + at("kp.json")) == 0);
  const json jp = json_of(at("kp.json"));
  k = jp.at("kitti");
  CHECK(k.at("all").at("d1_fg").get<double>() == doctest::Approx(0.5));
  CHECK(k.at("all").at("d1_all").get<double>() == doctest::Approx(0.5));
  CHECK(jp.at("n_pixels").get<int>() == 8);
  CHECK(jp.contains("thres5"));  // KITTI 2012's 2, 3, 4, 5 px
  // a mask narrows both regions: pixels 0..3 only
  const sedloss::io::image<std::uint8_t> half{8, 1, 1, {255, 255, 255, 255, 0, 0, 0, 0}};
  sedloss::io::write_png8(at("k_mask.png"), half);
  REQUIRE(run(common + " --mask " + at("k_mask.png") + " --json " + at("km.json")) == 0);
  const json jm = json_of(at("km.json"));
  CHECK(jm.at("n_pixels").get<int>() == 4);
  CHECK(jm.at("epe").get<double>() == doctest::Approx((0 + 4 + 4 + 10) / 4.0));
  CHECK(jm.at("kitti").at("noc").at("d1_fg").get<double>() == doctest::Approx(1.0));  // pixel 3
  // an object map of another size is refused naming it
  const sedloss::io::image<std::uint8_t> small{4, 1, 1, {0, 0, 0, 0}};
  sedloss::io::write_png8(at("k_small.png"), small);
  CHECK(exit_code(run(common + " --mask " + at("k_small.png"), "ks.log")) == 1);
  CHECK_MESSAGE(text_of(at("ks.log")).find(at("k_small.png")) != std::string::npos,
                text_of(at("ks.log")));
}

TEST_CASE("sedloss-eval --protocol middlebury: bad-0.5/1/2/4, rms and A50..A99 against numpy") {
  const scene s = make_scene(160, 96, 31);
  sedloss::io::write_npy(at("mb_pred.npy"), s.pred);
  sedloss::io::write_npy(at("mb_gt.npy"), s.gt);
  // mask0nocc-like: 255 non-occluded, 128 occluded, 0 invalid
  image<float> m{160, 96, 1, {}};
  for (int y = 0; y < 96; ++y)
    for (int x = 0; x < 160; ++x) m.data.push_back(x < 20 ? 0.0f : (y < 30 ? 128.0f : 255.0f));
  sedloss::io::write_npy(at("mb_mask.npy"), m);
  for (const std::string hist : {"exact", "histogram"}) {
    CAPTURE(hist);
    REQUIRE(run("--disp " + at("mb_pred.npy") + " --gt " + at("mb_gt.npy") +
                " --protocol middlebury --accumulator " + hist + " --json " + at("mb.json")) == 0);
    if (std::system("/usr/bin/python3 -c 'import numpy' > /dev/null 2>&1") != 0) {
      MESSAGE("/usr/bin/python3 with numpy not available: skipped");
      return;
    }
    // the histogram accumulator locates a quantile inside one bucket (≤ 2^-7 relative)
    const std::string cmd = std::string("/usr/bin/python3 ") + SEDLOSS_REFERENCE_QUANTILES + " " +
                            at("mb_pred.npy") + " " + at("mb_gt.npy") + " " + at("mb.json") +
                            " inf 0.5,1,2,4 " + (hist == "exact" ? "1e-9" : "8e-3") + " > " +
                            at("mb_py.log") + " 2>&1";
    CHECK_MESSAGE(exit_code(std::system(cmd.c_str())) == 0, text_of(at("mb_py.log")));
  }
  // --mask-min 255 keeps the non-occluded pixels only: the same numbers on the masked maps
  REQUIRE(run("--disp " + at("mb_pred.npy") + " --gt " + at("mb_gt.npy") + " --mask " +
              at("mb_mask.npy") + " --mask-min 255 --bad 0.5,3 --json " + at("mbm.json")) == 0);
  image<float> gt_masked = s.gt;
  for (std::size_t i = 0; i < m.data.size(); ++i)
    if (m.data[i] < 255) gt_masked.data[i] = 0;
  sedloss::io::write_npy(at("mb_gtm.npy"), gt_masked);
  const std::string cmd = std::string("/usr/bin/python3 ") + SEDLOSS_REFERENCE_QUANTILES + " " +
                          at("mb_pred.npy") + " " + at("mb_gtm.npy") + " " + at("mbm.json") +
                          " 192 0.5,3 1e-9 > " + at("mb_py.log") + " 2>&1";
  CHECK_MESSAGE(exit_code(std::system(cmd.c_str())) == 0, text_of(at("mb_py.log")));
  // a threshold that is not a positive number is refused naming --bad and the item
  CHECK(exit_code(run("--disp " + at("mb_pred.npy") + " --gt " + at("mb_gt.npy") + " --bad 1,x",
                      "bad.log")) == 1);
  CHECK(text_of(at("bad.log")).find("--bad: 'x' (item 2") != std::string::npos);
}

TEST_CASE("sedloss-eval: 8-bit ground truth (png8), a float16 NPY and PNG uncertainty maps") {
  // ground truth on a 1/4 px grid, stored as value = 4·d in an 8-bit PNG (Middlebury style)
  const int w = 40, h = 20;
  image<float> gt{w, h, 1, {}}, pred{w, h, 1, {}}, conf{w, h, 1, {}};
  sedloss::io::image<std::uint8_t> gt8{w, h, 1, {}}, conf8{w, h, 1, {}};
  for (int i = 0; i < w * h; ++i) {
    const int v = i % 7 == 0 ? 0 : 20 + (i * 37) % 200;  // 0 = no ground truth
    gt8.data.push_back(static_cast<std::uint8_t>(v));
    gt.data.push_back(static_cast<float>(v) / 4.0f);
    pred.data.push_back(static_cast<float>(v) / 4.0f + 0.25f * static_cast<float>(i % 5));
    conf8.data.push_back(static_cast<std::uint8_t>(255 - 50 * (i % 5)));
    conf.data.push_back(static_cast<float>(255 - 50 * (i % 5)) / 255.0f);
  }
  sedloss::io::write_png8(at("m8_gt.png"), gt8);
  sedloss::io::write_png8(at("m8_conf.png"), conf8);
  sedloss::io::write_npy(at("m8_gt.npy"), gt);
  sedloss::io::write_npy(at("m8_pred.npy"), pred);
  sedloss::io::write_npy(at("m8_conf.npy"), conf);
  REQUIRE(run("--disp " + at("m8_pred.npy") + " --gt " + at("m8_gt.png") +
              " --gt-format png8 --gt-scale 4 --conf " + at("m8_conf.png") + " --json " +
              at("m8a.json")) == 0);
  REQUIRE(run("--disp " + at("m8_pred.npy") + " --gt " + at("m8_gt.npy") + " --conf " +
              at("m8_conf.npy") + " --json " + at("m8b.json")) == 0);
  const json a = json_of(at("m8a.json")), b = json_of(at("m8b.json"));
  for (const char* key : {"n_pixels", "epe", "d1", "auc_est", "auc_opt"}) {
    CAPTURE(key);
    CHECK(a.at(key).get<double>() == doctest::Approx(b.at(key).get<double>()).epsilon(1e-12));
  }
  // without png8, an 8-bit PNG is refused naming the format to use
  CHECK(exit_code(run("--disp " + at("m8_pred.npy") + " --gt " + at("m8_gt.png"), "m8.log")) == 1);
  CHECK_MESSAGE(text_of(at("m8.log")).find("png8") != std::string::npos, text_of(at("m8.log")));
  // a log σ cannot be stored in a PNG
  CHECK(exit_code(run("--disp " + at("m8_pred.npy") + " --gt " + at("m8_gt.npy") +
                          " --log-uncert " + at("m8_conf.png"),
                      "m8l.log")) == 1);
  CHECK_MESSAGE(text_of(at("m8l.log")).find("log sigma map cannot be a PNG") != std::string::npos,
                text_of(at("m8l.log")));
  // a float16 prediction (what a half-precision network writes): '<f2' values read exactly
  {
    std::vector<std::uint8_t> bytes{0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0};
    const std::string dict = "{'descr': '<f2', 'fortran_order': False, 'shape': (20, 40), }\n";
    bytes.push_back(static_cast<std::uint8_t>(dict.size()));
    bytes.push_back(0);
    bytes.insert(bytes.end(), dict.begin(), dict.end());
    for (float v : pred.data) {  // every value k/4 with k < 2048: exact in binary16
      const int k = static_cast<int>(v * 4.0f);
      std::uint16_t half = 0;
      if (k > 0) {
        int e = 0;
        while ((k >> e) >= 2) ++e;  // k = 1.m · 2^e, value = 1.m · 2^(e − 2)
        half = static_cast<std::uint16_t>(((e - 2 + 15) << 10) | (((k << 10) >> e) & 0x3ff));
      }
      bytes.push_back(static_cast<std::uint8_t>(half & 0xff));
      bytes.push_back(static_cast<std::uint8_t>(half >> 8));
    }
    std::ofstream(at("m8_pred16.npy"), std::ios::binary)
        .write(reinterpret_cast<const char*>(bytes.data()),
               static_cast<std::streamsize>(bytes.size()));
  }
  REQUIRE(run("--disp " + at("m8_pred16.npy") + " --gt " + at("m8_gt.npy") + " --json " +
              at("m8c.json")) == 0);
  CHECK(json_of(at("m8c.json")).at("epe").get<double>() ==
        doctest::Approx(b.at("epe").get<double>()).epsilon(1e-12));
}

TEST_CASE("sedloss-eval --plot-images N: colour maps of the first N images only") {
  fs::create_directories(at("pi_pred"));
  fs::create_directories(at("pi_gt"));
  for (int i = 0; i < 3; ++i) {
    const scene s = make_scene(32, 24, 40 + static_cast<unsigned>(i));
    sedloss::io::write_npy(at("pi_pred/im" + std::to_string(i) + ".npy"), s.pred);
    sedloss::io::write_npy(at("pi_gt/im" + std::to_string(i) + ".npy"), s.gt);
  }
  REQUIRE(run("--disp " + at("pi_pred") + " --gt " + at("pi_gt") + " --plots " + at("pi_plots") +
              " --plot-images 1") == 0);
  CHECK(fs::exists(at("pi_plots/im0_overview.png")));
  CHECK_FALSE(fs::exists(at("pi_plots/im1_overview.png")));
  CHECK_FALSE(fs::exists(at("pi_plots/im2_overview.png")));
  CHECK(fs::exists(at("pi_plots/density_epe.gp")));
  if (std::system("gnuplot --version > /dev/null 2>&1") == 0)  // progress while rendering
    CHECK(text_of(at("cli.log")).find("plotting 1/") != std::string::npos);
}

TEST_CASE("evaluator: the exact pool planned from the first image, or refused above the limit") {
  namespace ev = sedloss::evaluation;
  std::vector<scene> scenes;
  for (unsigned i = 0; i < 3; ++i) scenes.push_back(make_scene(40, 30, 60 + i));
  const auto evaluate_all = [&](ev::evaluation_options options) {
    options.accumulator.kind = sedloss::metrics::uncertainty_kind::sigma;
    ev::evaluator e(options);
    for (std::size_t i = 0; i < scenes.size(); ++i)
      e.add("im" + std::to_string(i), scenes[i].pred, scenes[i].gt, scenes[i].sigma);
    return ev::to_json(e.report(), /*per_image=*/true);
  };
  ev::evaluation_options unplanned, planned;
  planned.expected_images = scenes.size();
  planned.memory_limit_bytes = std::uint64_t{1} << 30;
  CHECK(evaluate_all(planned) == evaluate_all(unplanned));  // a reservation changes no value

  ev::evaluation_options tight = planned;
  tight.memory_limit_bytes = 1000;  // 3 images of ~1100 valid pixels × 17 bytes need ~56 kB
  std::string message;
  try {
    evaluate_all(tight);
  } catch (const sedloss::invalid_argument& e) {
    message = e.what();
  }
  CHECK(message.find("for 3 images") != std::string::npos);
  CHECK(message.find("17 bytes each") != std::string::npos);
  CHECK(message.find("--accumulator histogram") != std::string::npos);

  tight.accumulator.mode = sedloss::metrics::accumulator_mode::histogram;  // stores no pixel
  CHECK_NOTHROW(evaluate_all(tight));
}

TEST_CASE("sedloss-eval --threads: the same bytes for any count; the first bad image is named") {
  fs::create_directories(at("th_pred"));
  fs::create_directories(at("th_gt"));
  fs::create_directories(at("th_unc"));
  for (int i = 0; i < 7; ++i) {
    const scene s = make_scene(48 + 4 * i, 32, 80 + static_cast<unsigned>(i));
    const std::string name = "im" + std::to_string(i);
    sedloss::io::write_npy(at("th_pred/" + name + ".npy"), s.pred);
    sedloss::io::write_kitti_disparity(at("th_gt/" + name + ".png"), s.gt);
    sedloss::io::write_npy(at("th_unc/" + name + ".npy"), s.sigma);
  }
  const std::string inputs = "--disp " + at("th_pred") + " --gt " + at("th_gt") + " --uncert " +
                             at("th_unc") + " --per-image --quiet";
  for (const std::string mode : {"exact", "histogram"}) {
    CAPTURE(mode);
    const std::string args = inputs + " --accumulator " + mode;
    REQUIRE(run(args + " --threads 1 --json " + at("th1.json") + " --csv " + at("th1.csv")) == 0);
    for (const std::string threads : {"2", "3", "0"}) {
      CAPTURE(threads);
      REQUIRE(run(args + " --threads " + threads + " --json " + at("thn.json") + " --csv " +
                  at("thn.csv")) == 0);
      CHECK(text_of(at("thn.json")) == text_of(at("th1.json")));
      CHECK(text_of(at("thn.csv")) == text_of(at("th1.csv")));
    }
  }
  // Two bad images, im2 and im5 (truncated files): every thread count names im2 only.
  for (const std::string& bad : {at("th_pred/im2.npy"), at("th_gt/im5.png")}) {
    const std::string bytes = text_of(bad);
    std::ofstream(bad, std::ios::binary | std::ios::trunc) << bytes.substr(0, bytes.size() / 2);
  }
  for (const std::string threads : {"1", "3"}) {
    CAPTURE(threads);
    CHECK(exit_code(run(inputs + " --threads " + threads, "th_err.log")) == 1);
    const std::string log = text_of(at("th_err.log"));
    CHECK_MESSAGE(log.find("im2.npy") != std::string::npos, log);
    CHECK_MESSAGE(log.find("im5.png") == std::string::npos, log);
  }
}

TEST_CASE("log_histogram::bin_of: the bin whose edges hold the value, at and beside every edge") {
  using sedloss::evaluation::log_histogram;
  // the definition: the number of edges edge(1..61) at or below v, 0 below the range and
  // bins + 1 at or above its top
  const auto by_definition = [](double v) {
    if (!(v >= log_histogram::lo)) return 0;
    if (v >= log_histogram::hi) return log_histogram::bins + 1;
    int below = 0;
    for (int i = 1; i <= log_histogram::bins + 1; ++i) below += log_histogram::edge(i) <= v;
    return std::clamp(below, 1, log_histogram::bins);
  };
  std::vector<double> values = {0.0, -1.0, 1e-300, 1e300, std::nan(""), INFINITY};
  for (int i = 1; i <= log_histogram::bins + 1; ++i) {
    const double e = log_histogram::edge(i);
    values.insert(values.end(), {e, std::nextafter(e, 0.0), std::nextafter(e, INFINITY)});
  }
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> exponent(-3.5, 3.5);
  for (int k = 0; k < 100000; ++k) values.push_back(std::pow(10.0, exponent(rng)));
  for (double v : values) {
    CAPTURE(v);
    CHECK(log_histogram::bin_of(v) == by_definition(v));
  }
}
