// The programs' progress bar (sedloss::cli, header-only, std-only).
#include <doctest/doctest.h>

#include <cstdio>
#include <string>

#include "sedloss/cli/progress_bar.hpp"

TEST_CASE("progress bar: a line every 10 % when not on a terminal") {
  std::FILE* f = std::tmpfile();
  REQUIRE(f != nullptr);
  {
    sedloss::cli::progress_bar bar(20, "eval", true, f);
    for (std::size_t i = 1; i <= 20; ++i) bar.update(i, "loss 0.1");
    bar.finish();
  }
  std::rewind(f);
  std::string text;
  for (int ch; (ch = std::fgetc(f)) != EOF;) text.push_back(static_cast<char>(ch));
  std::fclose(f);
  std::size_t lines = 0;
  for (char ch : text) lines += ch == '\n';
  CHECK(lines == 10);
  CHECK(text.find("20/20 100%") != std::string::npos);
  CHECK(text.find("loss 0.1") != std::string::npos);
  CHECK(text.find('\r') == std::string::npos);
}
