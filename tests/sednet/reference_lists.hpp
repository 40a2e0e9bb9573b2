#pragma once
// The state-dict lists of the reference checkpoints (tests/data/state_dicts/*.tsv).

#include <cstdint>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "support/torch_doctest.hpp"

namespace sednet_test {

struct reference_entry {
  std::string name;
  std::vector<int64_t> shape;  ///< empty for a scalar buffer
};

/// The rows of tests/data/state_dicts/<file>, in order, after an optional "key<TAB>shape" header.
inline std::vector<reference_entry> read_reference_list(const std::string& file) {
  std::ifstream in(std::string(SEDNET_REFERENCE_DIR) + "/" + file);
  REQUIRE_MESSAGE(in.good(), "cannot open reference list " << file);
  std::vector<reference_entry> entries;
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line == "key\tshape") continue;
    const auto tab = line.find('\t');
    REQUIRE(tab != std::string::npos);
    reference_entry e{line.substr(0, tab), {}};
    std::stringstream dims(line.substr(tab + 1));
    for (std::string d; std::getline(dims, d, 'x');)
      if (d != "scalar") e.shape.push_back(std::stoll(d));
    entries.push_back(e);
  }
  return entries;
}

}  // namespace sednet_test
