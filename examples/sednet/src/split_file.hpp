#pragma once
/// \file split_file.hpp
/// Split files: one sample per line, `left right [disparity]`, paths relative to a data root
/// (`--datapath`), as the reference trainer's `filenames/*.txt`.

#include <string>
#include <vector>

namespace sednet {

/// One line of a split file: paths as written (relative to the data root).
struct split_entry {
  std::string left, right, disparity;  ///< disparity empty when the line has two fields
};

/// Reads a split file. Blank lines and lines starting with '#' are skipped.
/// \throws sedloss::io_error if the file cannot be read;
///         sedloss::invalid_argument naming the file and line for a line with other than 2 or 3
///         fields, or when some lines have ground truth and others not.
std::vector<split_entry> read_split_file(const std::string& path);

}  // namespace sednet
