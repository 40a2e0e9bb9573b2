#pragma once
// Helpers of the checkpoint-reader tests (with and without LibTorch): protocol-2 pickle
// snippets, a zip writer with the layout torch.save uses (one folder, 64-byte aligned data,
// data descriptors, zip64 end records), and the regression inputs of
// fuzz/corpus/fuzz_read_checkpoint/ with the error each must end in.

#include <zlib.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace checkpoint_files {

// --- pickle opcodes
inline std::string le(std::uint64_t v, int bytes) {  // little-endian; bytes past 8 are zero
  std::string s(static_cast<std::size_t>(bytes), '\0');
  for (int i = 0; i < bytes && i < 8; ++i)
    s[static_cast<std::size_t>(i)] = static_cast<char>((v >> (8 * i)) & 0xff);
  return s;
}
inline std::string p_str(const std::string& s) { return "X" + le(s.size(), 4) + s; }
inline std::string p_int(std::int64_t n) {
  if (n >= 0 && n < 256) return std::string("K") + static_cast<char>(n);
  if (n >= INT32_MIN && n <= INT32_MAX) return "J" + le(static_cast<std::uint32_t>(n), 4);
  return std::string("\x8a\x08", 2) + le(static_cast<std::uint64_t>(n), 8);
}
inline std::string p_global(const std::string& module, const std::string& name) {
  return "c" + module + "\n" + name + "\n";
}
inline std::string p_tuple(const std::vector<std::int64_t>& values) {
  if (values.empty()) return ")";
  std::string s = "(";
  for (const std::int64_t v : values) s += p_int(v);
  return s + "t";
}
/// _rebuild_tensor_v2(storage `key` of `numel` `dtype` elements, offset, sizes, strides)
inline std::string p_tensor(const std::string& key, const std::string& dtype, std::int64_t numel,
                            std::int64_t offset, const std::vector<std::int64_t>& sizes,
                            const std::vector<std::int64_t>& strides) {
  return p_global("torch._utils", "_rebuild_tensor_v2") + "((" + p_str("storage") +
         p_global("torch", dtype + "Storage") + p_str(key) + p_str("cpu") + p_int(numel) + "tQ" +
         p_int(offset) + p_tuple(sizes) + p_tuple(strides) + "\x89" +
         p_global("collections", "OrderedDict") + ")RtR";
}
/// {'epoch': 1, 'model': OrderedDict(name -> tensor pickle)}
inline std::string p_checkpoint(const std::vector<std::pair<std::string, std::string>>& tensors) {
  std::string items;
  for (const auto& [name, t] : tensors) items += p_str(name) + t;
  return "\x80\x02}(" + p_str("epoch") + p_int(1) + p_str("model") +
         p_global("collections", "OrderedDict") + ")R" +
         (items.empty() ? std::string() : "(" + items + "u") + "u.";
}

// --- zip
inline std::uint32_t crc(const std::string& data) {
  return static_cast<std::uint32_t>(
      crc32(0L, reinterpret_cast<const Bytef*>(data.data()), static_cast<uInt>(data.size())));
}
inline std::string deflate_raw(const std::string& data) {
  z_stream z{};
  deflateInit2(&z, 9, Z_DEFLATED, -15, 8, Z_DEFAULT_STRATEGY);
  std::string out(deflateBound(&z, static_cast<uLong>(data.size())), '\0');
  z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(data.data()));
  z.avail_in = static_cast<uInt>(data.size());
  z.next_out = reinterpret_cast<Bytef*>(out.data());
  z.avail_out = static_cast<uInt>(out.size());
  deflate(&z, Z_FINISH);
  out.resize(z.total_out);
  deflateEnd(&z);
  return out;
}

struct record {
  std::string name;  // below the folder
  std::string data;  // uncompressed
  std::uint16_t method = 0;
  std::optional<std::uint64_t> declared_size;  // default: data.size()
  std::optional<std::string> compressed;       // default: data, or deflate_raw(data)
  std::optional<std::uint32_t> crc32;          // default: crc(data)

  record(std::string name_, std::string data_, std::uint16_t method_ = 0,
         std::optional<std::uint64_t> declared_size_ = std::nullopt,
         std::optional<std::string> compressed_ = std::nullopt,
         std::optional<std::uint32_t> crc32_ = std::nullopt)
      : name(std::move(name_)),
        data(std::move(data_)),
        method(method_),
        declared_size(declared_size_),
        compressed(std::move(compressed_)),
        crc32(crc32_) {}
};

/// A central directory entry (no extra field, no comment).
inline std::string central_entry(const std::string& name, std::uint16_t flags, std::uint16_t method,
                                 std::uint32_t crc32, std::uint64_t compressed, std::uint64_t size,
                                 std::uint64_t offset) {
  return le(0x02014b50, 4) + le(0, 4) + le(flags, 2) + le(method, 2) + le(0, 4) + le(crc32, 4) +
         le(compressed, 4) + le(size, 4) + le(name.size(), 2) + le(0, 12) + le(offset, 4) + name;
}

/// A local header without data descriptor, followed by `data` (stored).
inline std::string local_record(const std::string& name, const std::string& data) {
  return le(0x04034b50, 4) + le(0, 2) + le(0x0800, 2) + le(0, 2) + le(0, 4) + le(crc(data), 4) +
         le(data.size(), 4) + le(data.size(), 4) + le(name.size(), 2) + le(0, 2) + name + data;
}

/// The zip64 end of central directory record, its locator and the end of central directory
/// record, for a central directory of `n` entries at `cd_offset`, followed by them.
inline std::string end_records(std::uint64_t cd_offset, std::uint64_t cd_size, std::uint64_t n) {
  const std::uint64_t z64 = cd_offset + cd_size;
  return le(0x06064b50, 4) + le(44, 8) + le(0x031e, 2) + le(0x2d, 2) + le(0, 8) + le(n, 8) +
         le(n, 8) + le(cd_size, 8) + le(cd_offset, 8) + le(0x07064b50, 4) + le(0, 4) + le(z64, 8) +
         le(1, 4) + le(0x06054b50, 4) + le(0, 4) + le(n, 2) + le(n, 2) + le(cd_size, 4) +
         le(cd_offset, 4) + le(0, 2);
}

/// Records under `folder`/ (empty: at the top), laid out as torch.save writes them; 'version'
/// added if absent.
inline std::string zip(std::vector<record> records, const std::string& folder = "archive",
                       bool descriptor = true) {
  if (std::none_of(records.begin(), records.end(),
                   [](const record& r) { return r.name == "version"; }))
    records.push_back({"version", "3\n"});
  std::string out, central;
  const std::uint16_t flags = descriptor ? 0x0808 : 0x0800;
  for (const record& r : records) {
    const std::string name = folder.empty() ? r.name : folder + "/" + r.name;
    const std::string compressed =
        r.compressed ? *r.compressed : (r.method == 8 ? deflate_raw(r.data) : r.data);
    const std::uint64_t size = r.declared_size ? *r.declared_size : r.data.size();
    const std::uint32_t c = r.crc32 ? *r.crc32 : crc(r.data);
    const std::size_t offset = out.size();
    const std::size_t pad = (64 - (offset + 30 + name.size() + 4) % 64) % 64;
    const std::string extra = le(0x4246, 2) + le(pad, 2) + std::string(pad, 'Z');
    out += le(0x04034b50, 4) + le(0, 2) + le(flags, 2) + le(r.method, 2) + le(0, 4) +
           (descriptor ? le(0, 12) : le(c, 4) + le(compressed.size(), 4) + le(size, 4)) +
           le(name.size(), 2) + le(extra.size(), 2) + name + extra + compressed;
    if (descriptor) out += le(0x08074b50, 4) + le(c, 4) + le(compressed.size(), 4) + le(size, 4);
    central += central_entry(name, flags, r.method, c, compressed.size(), size, offset);
  }
  const std::size_t cd_offset = out.size();
  return out + central + end_records(cd_offset, central.size(), records.size());
}

/// A checkpoint {'epoch': 1, 'model': {'w': tensor_pickle}} with `storage` as record data/0.
inline std::string one_tensor(const std::string& tensor_pickle, const std::string& storage) {
  return zip({{"data.pkl", p_checkpoint({{"w", tensor_pickle}})}, {"data/0", storage}});
}

inline std::string floats(std::initializer_list<float> values) {
  std::string s(values.size() * sizeof(float), '\0');
  std::memcpy(s.data(), values.begin(), s.size());
  return s;
}

inline std::vector<unsigned char> bytes_of(const std::string& s) {
  return std::vector<unsigned char>(s.begin(), s.end());
}

inline std::string read_binary(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

inline void write_binary(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary)
      .write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// --- the regression inputs (fuzz/make_checkpoint_regressions.py) and the error each ends in;
// files not listed (seeds) must load or end in an io_error.
inline const std::map<std::string, std::string>& expected_errors() {
  static const std::map<std::string, std::string> errors = {
      {"deep_tuples.ckpt", "containers nested more than 1000 deep"},
      {"deep_marks.ckpt", "more than 1000 MARKs open at once"},
      {"deep_rebuild_from_type.ckpt", "containers nested more than 1000 deep"},
      {"wrapped_offset.ckpt", "overflows 64 bits"},
      {"wrapped_stride.ckpt", "overflows 64 bits"},
      {"flipped_crc.ckpt", "record 'archive/data/0' fails its CRC-32 check"},
      {"deflate_bomb.ckpt", "records declare 33554"},
      {"deflate_bomb_2g.ckpt", "records declare 2147"},
      {"huge_numel.ckpt", "has a storage of 2305843009213693952 Float elements"},
      {"expanded_view.ckpt", "the tensors need more than"},
      {"size_mismatch.ckpt", "data descriptor size declares 20, the central directory 16"},
      {"duplicate_record.ckpt", "appears twice in the central directory"},
      {"storage_type_clash.ckpt",
       "declares storage '0' as 4 Long elements, an earlier tensor as 4 Float"},
      {"self_reference.ckpt", "a list that contains itself"},
  };
  return errors;
}

/// Every file of the corpus folder, sorted.
inline std::vector<std::filesystem::path> corpus_files(const std::string& folder) {
  std::vector<std::filesystem::path> files;
  for (const auto& e : std::filesystem::directory_iterator(folder)) {
    if (e.is_regular_file()) files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  return files;
}

}  // namespace checkpoint_files
