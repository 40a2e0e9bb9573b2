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
#include <string>
#include <vector>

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
                        "density.dat", "density_epe.gp", "distribution.gp", "sparsification.gp"})
    CHECK_MESSAGE(fs::exists(at(std::string("plots/") + f)), f);
  if (std::system("gnuplot --version > /dev/null 2>&1") == 0)
    for (const char* f :
         {"density_epe.png", "density_d1.png", "distribution.png", "sparsification.png"})
      CHECK_MESSAGE(fs::exists(at(std::string("plots/") + f)), f);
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
