// Interrupted training: kill -9 leaves a loadable state (atomic writes) and --resume continues
// from the last saved step with the same losses an uninterrupted run has (data order, model,
// optimiser and RNG restored); SIGINT finishes the step, saves and exits with status 130.
#include <doctest/doctest.h>

#include <chrono>
#include <cmath>
#include <map>
#include <sstream>
#include <string>
#include <thread>

#include "sednet_test_util.hpp"

#ifdef SEDNET_CLI

using namespace sednet_test;

namespace {

const std::string common =
    " train --reduced --maxdisp 16 --crop_w 64 --crop_h 32 --batch_size 2 --synthetic_train 400"
    " --epochs 1 --lr 1e-3 --summary_freq 1 --save_steps 4 --no_eval --no_progress --threads 1"
    " --workers 1 --seed 5";

/// step -> loss from scalars.csv (a later line for the same step wins: the resumed run).
std::map<long, double> losses(const std::string& csv_path) {
  std::map<long, double> out;
  std::istringstream csv(read_text(csv_path));
  std::string line;
  std::getline(csv, line);  // header
  while (std::getline(csv, line)) {
    std::istringstream fields(line);
    std::string step, epoch, lr, loss;
    std::getline(fields, step, ',');
    std::getline(fields, epoch, ',');
    std::getline(fields, lr, ',');
    std::getline(fields, loss, ',');
    if (!loss.empty()) out[std::stol(step)] = std::stod(loss);
  }
  return out;
}

/// Waits until scalars.csv has a line for `step` (or `seconds` pass).
bool wait_for_step(const std::string& csv_path, long step, double seconds) {
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < until) {
    if (fs::exists(csv_path) && losses(csv_path).count(step)) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return false;
}

}  // namespace

TEST_CASE("kill -9 during training, then --resume continues from the last saved step") {
  temp_dir dir("resume");
  const std::string cli = SEDNET_CLI;
  REQUIRE(run_command(cli + common + " --max_steps 14 --logdir " + (dir / "straight"),
                      dir / "straight.log") == 0);
  const auto reference = losses(dir / "straight/scalars.csv");
  REQUIRE(reference.size() == 14);

  const std::string run = dir / "killed";
  const pid_t pid =
      spawn(split(cli + common + " --max_steps 1000 --logdir " + run), dir / "killed.log");
  const bool reached = wait_for_step(run + "/scalars.csv", 9, 120);
  kill(pid, SIGKILL);
  CHECK(wait_for(pid) == 128 + SIGKILL);
  REQUIRE(reached);

  // The state saved at step 8 (or later) must load: resume runs to step 14.
  REQUIRE(run_command(cli + common + " --resume --max_steps 14 --logdir " + run,
                      dir / "resumed.log") == 0);
  const std::string log = read_text(dir / "resumed.log");
  INFO(log);
  const auto at = log.find("at step ");
  REQUIRE(at != std::string::npos);
  const long resumed_step = std::stol(log.substr(at + 8));
  CHECK(resumed_step >= 8);
  CHECK(resumed_step % 4 == 0);
  const auto resumed = losses(run + "/scalars.csv");
  for (long s = resumed_step + 1; s <= 14; ++s) {
    CAPTURE(s);
    REQUIRE(resumed.count(s));
    CHECK(resumed.at(s) == doctest::Approx(reference.at(s)).epsilon(1e-4));
  }
  CHECK(fs::exists(run + "/final.ckpt"));
}

TEST_CASE("SIGINT finishes the step, saves the state and exits with 130") {
  temp_dir dir("sigint");
  const std::string cli = SEDNET_CLI;
  const std::string run = dir / "run";
  const pid_t pid =
      spawn(split(cli + common + " --max_steps 1000 --logdir " + run), dir / "run.log");
  const bool reached = wait_for_step(run + "/scalars.csv", 3, 120);
  kill(pid, SIGINT);
  const int status = wait_for(pid);
  REQUIRE(reached);
  CHECK(status == 130);
  const std::string log = read_text(dir / "run.log");
  INFO(log);
  CHECK(log.find("state saved at step") != std::string::npos);
  const long saved = std::stol(log.substr(log.find("state saved at step") + 20));
  CHECK(saved == losses(run + "/scalars.csv").rbegin()->first);
  REQUIRE(run_command(cli + common + " --resume --max_steps " + std::to_string(saved + 2) +
                          " --logdir " + run,
                      dir / "resumed.log") == 0);
  CHECK(read_text(dir / "resumed.log").find("at step " + std::to_string(saved)) !=
        std::string::npos);
}

TEST_CASE("--resume of a finished run trains nothing; a lost final model is rewritten") {
  temp_dir dir("finished");
  const std::string cli = SEDNET_CLI;
  const std::string run = dir / "run";
  REQUIRE(run_command(cli + common + " --max_steps 6 --logdir " + run, dir / "first.log") == 0);
  REQUIRE(read_text(dir / "first.log").find("done: 6 steps") != std::string::npos);
  const std::string final_model = read_text(run + "/final.ckpt");
  REQUIRE(!final_model.empty());

  for (int attempt = 0; attempt < 2; ++attempt) {
    REQUIRE(run_command(cli + common + " --resume --max_steps 6 --logdir " + run,
                        dir / "again.log") == 0);
    const std::string log = read_text(dir / "again.log");
    INFO(log);
    CHECK(log.find("nothing to do: the run finished at step 6") != std::string::npos);
    CHECK(losses(run + "/scalars.csv").rbegin()->first == 6);
  }
  CHECK(read_text(run + "/final.ckpt") == final_model);

  // A kill during the write of final.ckpt: the file is missing and temporaries are left behind
  // (named after the writer's pid: 2^31 - 1 is above any pid_max, so that writer is gone).
  fs::remove(run + "/final.ckpt");
  for (const char* stale : {".final.ckpt.tmp2147483647.0", ".state.pt.tmp2147483647.3"})
    std::ofstream(run + "/" + stale) << "partial";
  const std::string live = ".state.pt.tmp" + std::to_string(::getpid()) + ".0";  // still writing
  std::ofstream(run + "/" + live) << "in progress";
  std::ofstream(run + "/.keep.tmp.not-ours") << "kept";  // not the temporary pattern
  REQUIRE(run_command(cli + common + " --resume --max_steps 6 --logdir " + run,
                      dir / "recover.log") == 0);
  CHECK(read_text(run + "/final.ckpt") == final_model);  // the 6-step model, not a 7th step
  CHECK(!fs::exists(run + "/.final.ckpt.tmp2147483647.0"));
  CHECK(!fs::exists(run + "/.state.pt.tmp2147483647.3"));
  CHECK(fs::exists(run + "/" + live));
  CHECK(fs::exists(run + "/.keep.tmp.not-ours"));

  // Raising the budget continues the run.
  REQUIRE(run_command(cli + common + " --resume --max_steps 8 --logdir " + run, dir / "more.log") ==
          0);
  CHECK(read_text(dir / "more.log").find("done: 8 steps") != std::string::npos);
  CHECK(losses(run + "/scalars.csv").rbegin()->first == 8);
}

#else
TEST_CASE("resume tests need the sednet binary") { MESSAGE("SEDNET_CLI not defined: skipped"); }
#endif
