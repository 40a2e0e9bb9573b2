#include "split_file.hpp"

#include <fstream>
#include <sedloss/error.hpp>
#include <sstream>

namespace sednet {

std::vector<split_entry> read_split_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) sedloss::detail::throw_io_error("read_split_file: cannot open '" + path + "'");
  std::vector<split_entry> entries;
  std::string line;
  int line_number = 0;
  int fields_seen = 0;
  while (std::getline(in, line)) {
    ++line_number;
    std::istringstream words(line);
    std::vector<std::string> fields;
    for (std::string w; words >> w;) fields.push_back(w);
    if (fields.empty() || fields[0][0] == '#') continue;
    const int count = static_cast<int>(fields.size());
    SEDLOSS_CHECK(count == 2 || count == 3,
                  "read_split_file: '" << path << "' line " << line_number << " has " << count
                                       << " fields, expected 'left right [disparity]'");
    SEDLOSS_CHECK(fields_seen == 0 || fields_seen == count,
                  "read_split_file: '" << path << "' line " << line_number << " has " << count
                                       << " fields but earlier lines have " << fields_seen);
    fields_seen = count;
    entries.push_back({fields[0], fields[1], count == 3 ? fields[2] : std::string()});
  }
  SEDLOSS_CHECK(!entries.empty(), "read_split_file: '" << path << "' lists no samples");
  return entries;
}

}  // namespace sednet
