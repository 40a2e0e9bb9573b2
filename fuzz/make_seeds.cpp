// Writes a small seed corpus for every fuzz target: valid files of each format (both PFM byte
// orders, 1 and 3 channels, NPY float32/float64/Fortran order, 8- and 16-bit PNGs), serialised
// accumulators and a torch.save-format checkpoint (more checkpoints, and the regression inputs,
// are in fuzz/corpus/fuzz_read_checkpoint/). Usage: sedloss_fuzz_seeds OUTPUT_DIR
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "sedloss/io/formats.hpp"
#include "sedloss/metrics/accumulator.hpp"

namespace fs = std::filesystem;
using namespace sedloss;

namespace {

std::uint32_t crc32(const std::string& data) {  // the zip polynomial, bit by bit
  std::uint32_t crc = 0xffffffffu;
  for (const unsigned char byte : data) {
    crc ^= byte;
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xedb88320u & (0u - (crc & 1u)));
  }
  return ~crc;
}

std::string le(std::uint64_t v, int bytes) {  // little-endian; bytes past 8 are zero
  std::string s;
  for (int i = 0; i < bytes; ++i) s += static_cast<char>(i < 8 ? (v >> (8 * i)) & 0xff : 0);
  return s;
}

std::string pickle_string(const std::string& s) { return "X" + le(s.size(), 4) + s; }

// {'epoch': 1, 'model': OrderedDict(w=tensor([1., 2., 3.]), n=tensor(5))} as torch.save writes
// it: records in the folder "archive/", data descriptors, zip64 end records.
std::string torch_save_checkpoint() {
  auto tensor = [](const std::string& key, const std::string& type, int numel,
                   const std::string& sizes) {
    return "ctorch._utils\n_rebuild_tensor_v2\n((" + pickle_string("storage") + "ctorch\n" + type +
           "\n" + pickle_string(key) + pickle_string("cpu") + "K" + static_cast<char>(numel) +
           "tQK" + std::string(1, '\0') + sizes +
           "\x89"
           "ccollections\nOrderedDict\n)RtR";
  };
  const std::string pickle = "\x80\x02}(" + pickle_string("epoch") + "K\x01" +
                             pickle_string("model") + "ccollections\nOrderedDict\n)R(" +
                             pickle_string("w") +
                             tensor("0", "FloatStorage", 3, "K\x03\x85K\x01\x85") +
                             pickle_string("n") + tensor("1", "LongStorage", 1, "))") + "uu.";
  const float w[] = {1, 2, 3};
  std::string floats(sizeof w, '\0');
  std::memcpy(floats.data(), w, sizeof w);
  const std::pair<std::string, std::string> records[] = {{"archive/data.pkl", pickle},
                                                         {"archive/data/0", floats},
                                                         {"archive/data/1", le(5, 8)},
                                                         {"archive/version", "3\n"}};
  std::string out, central;
  for (const auto& [name, data] : records) {
    const std::size_t offset = out.size();
    const std::size_t pad = (64 - (offset + 30 + name.size() + 4) % 64) % 64;  // data 64-aligned
    out += le(0x04034b50, 4) + le(0, 2) + le(0x0808, 2) + le(0, 18) + le(name.size(), 2) +
           le(pad + 4, 2) + name + le(0x4246, 2) + le(pad, 2) + std::string(pad, 'Z') + data +
           le(0x08074b50, 4) + le(crc32(data), 4) + le(data.size(), 4) + le(data.size(), 4);
    central += le(0x02014b50, 4) + le(0, 4) + le(0x0808, 2) + le(0, 6) + le(crc32(data), 4) +
               le(data.size(), 4) + le(data.size(), 4) + le(name.size(), 2) + le(0, 12) +
               le(offset, 4) + name;
  }
  const std::size_t cd = out.size(), n = std::size(records);
  out += central;
  const std::size_t z64 = out.size();
  out += le(0x06064b50, 4) + le(44, 8) + le(0x2d031e, 4) + le(0, 8) + le(n, 8) + le(n, 8) +
         le(central.size(), 8) + le(cd, 8);
  out += le(0x07064b50, 4) + le(0, 4) + le(z64, 8) + le(1, 4);
  out += le(0x06054b50, 4) + le(0, 4) + le(n, 2) + le(n, 2) + le(central.size(), 4) + le(cd, 4) +
         le(0, 2);
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) return 2;
  const fs::path out = argv[1];
  for (const char* t : {"fuzz_read_pfm", "fuzz_read_npy", "fuzz_read_png8",
                        "fuzz_read_kitti_disparity", "fuzz_read_vkitti2_disparity",
                        "fuzz_read_png_scalar", "fuzz_accumulator", "fuzz_read_checkpoint"})
    fs::create_directories(out / t);
  io::image<float> small{3, 2, 1, {0, 1.5f, 2, 3, 64, 200}};
  io::image<float> rgb{2, 2, 3, {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12}};
  io::write_pfm((out / "fuzz_read_pfm/le1.pfm").string(), small, true);
  io::write_pfm((out / "fuzz_read_pfm/be3.pfm").string(), rgb, false);
  io::write_npy((out / "fuzz_read_npy/hw.npy").string(), small);
  io::write_npy((out / "fuzz_read_npy/hwc.npy").string(), rgb);
  {
    const std::string dict =
        "{'descr': '>f8', 'fortran_order': True, 'shape': (2, 2), }          \n";
    std::vector<char> b = {'\x93', 'N', 'U', 'M', 'P', 'Y', 1, 0, static_cast<char>(dict.size()),
                           0};
    b.insert(b.end(), dict.begin(), dict.end());
    b.resize(b.size() + 32, 0);
    std::ofstream((out / "fuzz_read_npy/f8_fortran.npy").string(), std::ios::binary)
        .write(b.data(), static_cast<std::streamsize>(b.size()));
  }
  io::write_png8((out / "fuzz_read_png8/gray.png").string(),
                 io::image<std::uint8_t>{2, 2, 1, {0, 80, 160, 255}});
  io::write_png8((out / "fuzz_read_png8/rgba.png").string(),
                 io::image<std::uint8_t>{1, 2, 4, {1, 2, 3, 4, 5, 6, 7, 8}});
  io::write_kitti_disparity((out / "fuzz_read_kitti_disparity/disp.png").string(), small);
  io::write_png8((out / "fuzz_read_png_scalar/gray8.png").string(),
                 io::image<std::uint8_t>{2, 2, 1, {0, 80, 160, 255}});
  io::write_png16((out / "fuzz_read_png_scalar/gray16.png").string(),
                  io::image<std::uint16_t>{2, 2, 1, {0, 256, 4096, 65535}});
  {  // float16, little endian: 1, -2, 0.5, inf
    const std::string dict =
        "{'descr': '<f2', 'fortran_order': False, 'shape': (2, 2), }          \n";
    std::vector<char> b = {'\x93', 'N', 'U', 'M', 'P', 'Y', 1, 0, static_cast<char>(dict.size()),
                           0};
    b.insert(b.end(), dict.begin(), dict.end());
    for (std::uint16_t h : {0x3c00, 0xc000, 0x3800, 0x7c00}) {
      b.push_back(static_cast<char>(h & 0xff));
      b.push_back(static_cast<char>(h >> 8));
    }
    std::ofstream((out / "fuzz_read_npy/f2.npy").string(), std::ios::binary)
        .write(b.data(), static_cast<std::streamsize>(b.size()));
  }
  io::write_png16((out / "fuzz_read_vkitti2_disparity/depth.png").string(),
                  io::image<std::uint16_t>{2, 2, 1, {0, 100, 5000, 65535}});
  for (auto mode : {metrics::accumulator_mode::histogram, metrics::accumulator_mode::exact}) {
    metrics::accumulator_options o;
    o.mode = mode;
    metrics::accumulator a(o);
    const std::vector<float> pred{1, 2, 3, 10}, gt{1.5f, 2, 7, 4}, sigma{0.1f, 0.2f, 2, 3};
    a.add<float>(pred, gt, sigma);
    const auto bytes = a.serialize();
    std::ofstream(
        (out / ("fuzz_accumulator/" +
                std::string(mode == metrics::accumulator_mode::exact ? "exact" : "histogram")))
            .string(),
        std::ios::binary)
        .write(reinterpret_cast<const char*>(bytes.data()),
               static_cast<std::streamsize>(bytes.size()));
  }
  {
    const std::string ckpt = torch_save_checkpoint();
    std::ofstream((out / "fuzz_read_checkpoint/state_dict.ckpt").string(), std::ios::binary)
        .write(ckpt.data(), static_cast<std::streamsize>(ckpt.size()));
  }
  return 0;
}
