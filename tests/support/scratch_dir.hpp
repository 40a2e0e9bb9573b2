#pragma once
// A test process's scratch folder.

#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>
#include <system_error>

/// A fresh folder `<temp>/<prefix><random number>`, removed with its contents at destruction
/// unless the environment sets SEDLOSS_KEEP_TEST_FILES (to look at what a test wrote).
struct scratch_dir {
  std::filesystem::path path;
  explicit scratch_dir(const std::string& prefix)
      : path(std::filesystem::temp_directory_path() /
             (prefix + std::to_string(std::random_device{}()))) {
    std::filesystem::create_directories(path);
  }
  scratch_dir(const scratch_dir&) = delete;
  scratch_dir& operator=(const scratch_dir&) = delete;
  ~scratch_dir() {
    std::error_code ec;  // a destructor must not throw
    if (!std::getenv("SEDLOSS_KEEP_TEST_FILES")) std::filesystem::remove_all(path, ec);
  }
};
