// Writes a small seed corpus for every fuzz target: valid files of each format (both PFM byte
// orders, 1 and 3 channels, NPY float32/float64/Fortran order, 8- and 16-bit PNGs) and
// serialised accumulators. Usage: sedloss_fuzz_seeds OUTPUT_DIR
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "sedloss/io/formats.hpp"
#include "sedloss/metrics/accumulator.hpp"

namespace fs = std::filesystem;
using namespace sedloss;

int main(int argc, char** argv) {
  if (argc != 2) return 2;
  const fs::path out = argv[1];
  for (const char* t : {"fuzz_read_pfm", "fuzz_read_npy", "fuzz_read_png8", "fuzz_read_kitti_disparity",
                        "fuzz_read_vkitti2_disparity", "fuzz_accumulator"})
    fs::create_directories(out / t);
  io::image<float> small{3, 2, 1, {0, 1.5f, 2, 3, 64, 200}};
  io::image<float> rgb{2, 2, 3, {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12}};
  io::write_pfm((out / "fuzz_read_pfm/le1.pfm").string(), small, true);
  io::write_pfm((out / "fuzz_read_pfm/be3.pfm").string(), rgb, false);
  io::write_npy((out / "fuzz_read_npy/hw.npy").string(), small);
  io::write_npy((out / "fuzz_read_npy/hwc.npy").string(), rgb);
  {
    const std::string dict = "{'descr': '>f8', 'fortran_order': True, 'shape': (2, 2), }          \n";
    std::vector<char> b = {'\x93', 'N', 'U', 'M', 'P', 'Y', 1, 0, static_cast<char>(dict.size()), 0};
    b.insert(b.end(), dict.begin(), dict.end());
    b.resize(b.size() + 32, 0);
    std::ofstream((out / "fuzz_read_npy/f8_fortran.npy").string(), std::ios::binary).write(b.data(),
                                                                                      static_cast<std::streamsize>(b.size()));
  }
  io::write_png8((out / "fuzz_read_png8/gray.png").string(), io::image<std::uint8_t>{2, 2, 1, {0, 80, 160, 255}});
  io::write_png8((out / "fuzz_read_png8/rgba.png").string(),
                 io::image<std::uint8_t>{1, 2, 4, {1, 2, 3, 4, 5, 6, 7, 8}});
  io::write_kitti_disparity((out / "fuzz_read_kitti_disparity/disp.png").string(), small);
  io::write_png16((out / "fuzz_read_vkitti2_disparity/depth.png").string(),
                  io::image<std::uint16_t>{2, 2, 1, {0, 100, 5000, 65535}});
  for (auto mode : {metrics::accumulator_mode::histogram, metrics::accumulator_mode::exact}) {
    metrics::accumulator_options o;
    o.mode = mode;
    metrics::accumulator a(o);
    const std::vector<float> pred{1, 2, 3, 10}, gt{1.5f, 2, 7, 4}, sigma{0.1f, 0.2f, 2, 3};
    a.add<float>(pred, gt, sigma);
    const auto bytes = a.serialize();
    std::ofstream((out / ("fuzz_accumulator/" + std::string(mode == metrics::accumulator_mode::exact ? "exact" : "histogram")))
                      .string(),
                  std::ios::binary)
        .write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  }
  return 0;
}
