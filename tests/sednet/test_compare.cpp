// `sednet compare` with a budget of seconds: every file of the report, one row per system with
// the metrics each system defines (and "–" where it has none), the same test pairs for all, and
// a rerun that continues instead of retraining.
#include <doctest/doctest.h>

#include <nlohmann/json.hpp>
#include <string>

#include "sednet_test_util.hpp"

#ifdef SEDNET_CLI

using namespace sednet_test;

TEST_CASE("sednet compare: a tiny budget produces the whole report") {
  temp_dir dir("compare");
  const std::string cli = SEDNET_CLI;
  const std::string out = dir / "report";
  const std::string command = cli + " compare --out " + out +
                              " --steps 2 --maxdisp 16 --crop_w 64 --crop_h 32 --synthetic_train 8"
                              " --synthetic_test 2 --no_progress --threads 2 --ablation scale";
  REQUIRE(run_command(command, dir / "first.log") == 0);
  const std::string log = read_text(dir / "first.log");
  INFO(log);
  for (const char* file :
       {"table.md", "table.csv", "results.json", "density_epe.png", "distributions.png",
        "gwcnet/train/final.ckpt", "laf/train/final.pth", "kg/eval/metrics.json",
        "sednet/eval/plots/density.dat", "sednet_line/train/final.ckpt"}) {
    CAPTURE(file);
    CHECK(fs::exists(out + "/" + file));
  }
  const std::string table = read_text(out + "/table.md");
  for (const char* row :
       {"| GwcNet |", "| GwcNet + LAF |", "| KG |", "| SEDNet |", "| SEDNet, line bins |"}) {
    CAPTURE(row);
    CHECK(table.find(row) != std::string::npos);
  }
  CHECK(log.find(table.substr(0, 40)) != std::string::npos);  // the table is printed too

  const auto results = nlohmann::json::parse(read_text(out + "/results.json"));
  const auto& systems = results.at("systems");
  REQUIRE(systems.size() == 5);
  const auto& gwcnet = systems[0];
  const auto& laf = systems[1];
  const auto& sednet = systems[3];
  // LAF-Net ranks GwcNet's own disparities: the same EPE, an estimated AUC, no APE.
  CHECK(laf.at("EPE (px)").get<double>() == gwcnet.at("EPE (px)").get<double>());
  CHECK(gwcnet.at("AUC Est.").is_null());
  CHECK(!laf.at("AUC Est.").is_null());
  CHECK(laf.at("APE avg (px)").is_null());
  CHECK(!sednet.at("APE avg (px)").is_null());
  CHECK(sednet.at("loss_type") == "UC");
  CHECK(laf.at("loss_type") == "BCE");
  for (const auto& s : systems) CHECK(s.at("pixels") == gwcnet.at("pixels"));  // same pairs

  // A rerun finds every system finished and reports again without training.
  REQUIRE(run_command(command, dir / "again.log") == 0);
  const std::string again = read_text(dir / "again.log");
  CHECK(again.find("nothing to do") != std::string::npos);
  CHECK(again.find("done:") == std::string::npos);
  CHECK(read_text(out + "/table.md") == table);
}

#else
TEST_CASE("compare tests need the sednet binary") { MESSAGE("SEDNET_CLI not defined: skipped"); }
#endif
