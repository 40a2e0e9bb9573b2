#include "zip_archive.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <limits>
#include <new>
#include <sedloss/error.hpp>
#include <unordered_set>

namespace sednet::zip {

namespace {

constexpr std::uint32_t local_signature = 0x04034b50;
constexpr std::uint32_t central_signature = 0x02014b50;
constexpr std::uint32_t eocd_signature = 0x06054b50;
constexpr std::uint32_t zip64_eocd_signature = 0x06064b50;
constexpr std::uint32_t zip64_locator_signature = 0x07064b50;
constexpr std::uint32_t descriptor_signature = 0x08074b50;
constexpr std::uint64_t local_header_size = 30;
constexpr std::uint64_t central_header_size = 46;
constexpr std::uint64_t eocd_size = 22;
constexpr std::uint64_t zip64_locator_size = 20;
constexpr std::uint64_t zip64_eocd_size = 56;
constexpr std::uint16_t zip64_extra_id = 0x0001;
constexpr std::uint32_t u32_mark = 0xffffffffu;  // "see the zip64 extra field / record"
constexpr std::uint16_t u16_mark = 0xffffu;
// Encrypted (bit 0), strong encryption (bit 6), masked local header (bit 13).
constexpr std::uint16_t encryption_flags = 0x0001 | 0x0040 | 0x2000;
constexpr std::uint16_t descriptor_flag = 0x0008;
// zlib takes 32-bit lengths: feed it at most this much at once.
constexpr std::uint64_t zlib_chunk = std::uint64_t{1} << 30;

std::uint16_t le16(const unsigned char* p) {
  return static_cast<std::uint16_t>(p[0] | (p[1] << 8));
}
std::uint32_t le32(const unsigned char* p) {
  return static_cast<std::uint32_t>(p[0]) | (static_cast<std::uint32_t>(p[1]) << 8) |
         (static_cast<std::uint32_t>(p[2]) << 16) | (static_cast<std::uint32_t>(p[3]) << 24);
}
std::uint64_t le64(const unsigned char* p) {
  return static_cast<std::uint64_t>(le32(p)) | (static_cast<std::uint64_t>(le32(p + 4)) << 32);
}

// [offset, offset + n) lies inside [0, limit).
bool fits(std::uint64_t offset, std::uint64_t n, std::uint64_t limit) {
  return offset <= limit && n <= limit - offset;
}

std::string hex32(std::uint32_t v) {
  char buffer[16];
  std::snprintf(buffer, sizeof buffer, "0x%08x", v);
  return buffer;
}

std::string num(std::uint64_t v) { return std::to_string(v); }

std::uint32_t crc_of(const unsigned char* data, std::size_t size) {
  uLong crc = crc32(0L, Z_NULL, 0);
  for (std::size_t done = 0; done < size;) {
    const auto n = static_cast<uInt>(std::min<std::uint64_t>(size - done, zlib_chunk));
    crc = crc32(crc, data + done, n);
    done += n;
  }
  return static_cast<std::uint32_t>(crc);
}

// The values of a zip64 extended-information field that replace the 32-bit marks, in the
// order the format fixes: size, compressed size, header offset (and disk, ignored).
struct zip64_fields {
  bool present = false;
  std::uint64_t size = 0, compressed_size = 0, header_offset = 0;
};

// Walks an extra-field block; returns false when it is malformed. Fields are read only where
// the fixed header holds the 32-bit mark.
bool parse_extra(const unsigned char* p, std::uint64_t n, bool want_size, bool want_compressed,
                 bool want_offset, zip64_fields& out) {
  std::uint64_t at = 0;
  while (at < n) {
    if (n - at < 4) return false;
    const std::uint16_t id = le16(p + at), length = le16(p + at + 2);
    at += 4;
    if (length > n - at) return false;
    if (id == zip64_extra_id) {
      out.present = true;
      const unsigned char* q = p + at;
      std::uint64_t left = length;
      auto take = [&](std::uint64_t& value) {
        if (left < 8) return false;
        value = le64(q);
        q += 8;
        left -= 8;
        return true;
      };
      if (want_size && !take(out.size)) return false;
      if (want_compressed && !take(out.compressed_size)) return false;
      if (want_offset && !take(out.header_offset)) return false;
    }
    at += length;
  }
  return true;
}

}  // namespace

std::uint64_t expansion_budget(std::uint64_t file_size) {
  if (file_size > (std::numeric_limits<std::uint64_t>::max() - expansion_slack) / expansion_ratio)
    return std::numeric_limits<std::uint64_t>::max();
  return file_size * expansion_ratio + expansion_slack;
}

archive::archive(std::vector<unsigned char> bytes, std::string origin)
    : bytes_(std::move(bytes)), origin_(std::move(origin)) {
  const unsigned char* const data = bytes_.data();
  const std::uint64_t n = bytes_.size();
  auto fail = [this](const std::string& what) { throw sedloss::io_error(origin_ + ": " + what); };
  if (n > max_file_size)
    fail("has " + num(n) + " bytes, more than the " + num(max_file_size) +
         " a checkpoint may have");

  // End of central directory: the last signature whose comment runs exactly to the end.
  if (n < eocd_size) fail("is too short for a zip archive (" + num(n) + " bytes)");
  std::uint64_t eocd = n;
  const std::uint64_t lowest = n - eocd_size > 0xffff ? n - eocd_size - 0xffff : 0;
  for (std::uint64_t p = n - eocd_size + 1; p-- > lowest;) {
    if (le32(data + p) == eocd_signature && p + eocd_size + le16(data + p + 20) == n) {
      eocd = p;
      break;
    }
  }
  if (eocd == n) fail("has no zip end of central directory record (truncated, or not a zip file)");
  const unsigned char* e = data + eocd;
  const std::uint16_t disk = le16(e + 4), cd_disk = le16(e + 6);
  const std::uint16_t disk_entries = le16(e + 8), total_entries = le16(e + 10);
  const std::uint32_t cd_size32 = le32(e + 12), cd_offset32 = le32(e + 16);
  if (disk != 0 || cd_disk != 0 || disk_entries != total_entries)
    fail("is a multi-disk zip archive (not supported)");
  std::uint64_t count = total_entries, cd_size = cd_size32, cd_offset = cd_offset32;
  std::uint64_t cd_limit = eocd;  // the central directory ends at or before this offset

  if (eocd >= zip64_locator_size &&
      le32(data + eocd - zip64_locator_size) == zip64_locator_signature) {
    const std::uint64_t locator = eocd - zip64_locator_size;
    const unsigned char* l = data + locator;
    const std::uint32_t z64_disk = le32(l + 4), disks = le32(l + 16);
    const std::uint64_t z64_offset = le64(l + 8);
    if (z64_disk != 0 || disks > 1) fail("is a multi-disk zip archive (not supported)");
    if (!fits(z64_offset, zip64_eocd_size, locator) ||
        le32(data + z64_offset) != zip64_eocd_signature)
      fail("zip64 end of central directory locator points to offset " + num(z64_offset) +
           ", where there is no zip64 end of central directory record");
    const unsigned char* z = data + z64_offset;
    const std::uint64_t record_size = le64(z + 4);
    if (record_size < zip64_eocd_size - 12 || record_size > locator - z64_offset - 12)
      fail("zip64 end of central directory record at offset " + num(z64_offset) +
           " declares a size of " + num(record_size) + " bytes, inconsistent with the file");
    const std::uint64_t z_entries = le64(z + 32), z_cd_size = le64(z + 40),
                        z_cd_offset = le64(z + 48);
    if (le32(z + 16) != 0 || le32(z + 20) != 0 || le64(z + 24) != z_entries)
      fail("is a multi-disk zip archive (not supported)");
    // The 32-bit fields hold either the same values or the marks that defer to zip64.
    if ((total_entries != u16_mark && total_entries != z_entries) ||
        (cd_size32 != u32_mark && cd_size32 != z_cd_size) ||
        (cd_offset32 != u32_mark && cd_offset32 != z_cd_offset)) {
      fail("end of central directory (" + num(total_entries) + " records, " + num(cd_size32) +
           " bytes at offset " + num(cd_offset32) + ") disagrees with its zip64 record (" +
           num(z_entries) + " records, " + num(z_cd_size) + " bytes at offset " + num(z_cd_offset) +
           ")");
    }
    count = z_entries;
    cd_size = z_cd_size;
    cd_offset = z_cd_offset;
    cd_limit = z64_offset;
  } else if (total_entries == u16_mark || cd_size32 == u32_mark || cd_offset32 == u32_mark) {
    fail("end of central directory defers to a zip64 record that is missing");
  }
  if (!fits(cd_offset, cd_size, cd_limit))
    fail("central directory (" + num(cd_size) + " bytes at offset " + num(cd_offset) +
         ") lies outside the file (truncated?)");
  if (count > cd_size / central_header_size)
    fail("end of central directory declares " + num(count) + " records in a central directory of " +
         num(cd_size) + " bytes");

  // Central directory.
  entries_.reserve(static_cast<std::size_t>(count));
  std::vector<std::uint16_t> central_flags;
  central_flags.reserve(static_cast<std::size_t>(count));
  std::unordered_set<std::string> names;
  const std::uint64_t cd_end = cd_offset + cd_size;
  std::uint64_t p = cd_offset;
  for (std::uint64_t i = 0; i < count; ++i) {
    const std::string at_entry = "central directory entry " + num(i) + " (offset " + num(p) + ")";
    if (cd_end - p < central_header_size || le32(data + p) != central_signature)
      fail(at_entry + " is truncated or has no central directory signature");
    const unsigned char* c = data + p;
    const std::uint16_t flags = le16(c + 8), method = le16(c + 10);
    const std::uint32_t crc = le32(c + 16), compressed32 = le32(c + 20), size32 = le32(c + 24);
    const std::uint16_t name_length = le16(c + 28), extra_length = le16(c + 30);
    const std::uint16_t comment_length = le16(c + 32), start_disk = le16(c + 34);
    const std::uint32_t offset32 = le32(c + 42);
    const std::uint64_t total = central_header_size + name_length + extra_length + comment_length;
    if (total > cd_end - p) fail(at_entry + " runs past the end of the central directory");
    entry r;
    r.name.assign(reinterpret_cast<const char*>(c + central_header_size), name_length);
    const std::string where = "record '" + r.name + "' (" + at_entry + ")";
    if (r.name.empty()) fail(at_entry + " has an empty name");
    zip64_fields z64;
    if (!parse_extra(c + central_header_size + name_length, extra_length, size32 == u32_mark,
                     compressed32 == u32_mark, offset32 == u32_mark, z64))
      fail(where + ": malformed extra field");
    if ((size32 == u32_mark || compressed32 == u32_mark || offset32 == u32_mark) && !z64.present)
      fail(where + ": its sizes defer to a zip64 extra field that is missing");
    r.method = method;
    r.crc32 = crc;
    r.size = size32 == u32_mark ? z64.size : size32;
    r.compressed_size = compressed32 == u32_mark ? z64.compressed_size : compressed32;
    r.header_offset = offset32 == u32_mark ? z64.header_offset : offset32;
    if (start_disk != 0 && start_disk != u16_mark) fail(where + ": lies on another disk");
    if (flags & encryption_flags) fail(where + " is encrypted (not supported)");
    if (method != 0 && method != 8)
      fail(where + " uses compression method " + num(method) +
           " (only stored (0) and deflate (8) are supported)");
    if (r.size > max_record_size)
      fail(where + " declares " + num(r.size) + " bytes, more than the " + num(max_record_size) +
           " a record may have");
    if (method == 0 && r.compressed_size != r.size)
      fail(where + " is stored but declares " + num(r.compressed_size) + " compressed and " +
           num(r.size) + " uncompressed bytes");
    if (!names.insert(r.name).second) fail(where + " appears twice in the central directory");
    entries_.push_back(std::move(r));
    central_flags.push_back(flags);
    p += total;
  }
  if (p != cd_end) fail("central directory has " + num(cd_end - p) + " bytes after its last entry");

  // Deflate bomb guard: what the records declare, before anything is inflated.
  std::uint64_t declared = 0;  // <= 2^31 per record, < 2^30 records: no overflow
  for (const entry& r : entries_) declared += r.size;
  if (declared > expansion_budget(n)) {
    fail("records declare " + num(declared) + " bytes in all, more than the " +
         num(expansion_budget(n)) + " allowed for a file of " + num(n) + " bytes (" +
         num(expansion_ratio) + " x its size + " + num(expansion_slack) + ")");
  }

  // Local headers (and data descriptors) must agree with the central directory.
  struct span {
    std::uint64_t begin, end;
    std::size_t index;
  };
  std::vector<span> spans;
  spans.reserve(entries_.size());
  for (std::size_t i = 0; i < entries_.size(); ++i) {
    entry& r = entries_[i];
    const std::string where = "record '" + r.name + "'";
    const std::uint64_t h = r.header_offset;
    if (!fits(h, local_header_size, cd_offset) || le32(data + h) != local_signature)
      fail(where + ": no local header at offset " + num(h));
    const unsigned char* l = data + h;
    const std::uint16_t flags = le16(l + 6), method = le16(l + 8);
    const std::uint32_t crc = le32(l + 14), compressed32 = le32(l + 18), size32 = le32(l + 22);
    const std::uint16_t name_length = le16(l + 26), extra_length = le16(l + 28);
    if (!fits(h + local_header_size, std::uint64_t{name_length} + extra_length, cd_offset))
      fail(where + ": local header at offset " + num(h) + " is truncated");
    const std::string local_name(reinterpret_cast<const char*>(l + local_header_size), name_length);
    if (local_name != r.name)
      fail(where + ": its local header at offset " + num(h) + " names '" + local_name + "'");
    if (method != r.method)
      fail(where + ": local header says compression method " + num(method) +
           ", the central directory " + num(r.method));
    if (flags & encryption_flags) fail(where + " is encrypted (not supported)");
    if ((flags & descriptor_flag) != (central_flags[i] & descriptor_flag))
      fail(where + ": local header and central directory disagree on the data descriptor flag");
    zip64_fields z64;
    if (!parse_extra(l + local_header_size + name_length, extra_length, size32 == u32_mark,
                     compressed32 == u32_mark, false, z64))
      fail(where + ": malformed extra field in the local header");
    const std::uint64_t local_size = size32 == u32_mark && z64.present ? z64.size : size32;
    const std::uint64_t local_compressed =
        compressed32 == u32_mark && z64.present ? z64.compressed_size : compressed32;
    r.data_offset = h + local_header_size + name_length + extra_length;
    if (!fits(r.data_offset, r.compressed_size, cd_offset))
      fail(where + ": its " + num(r.compressed_size) + " bytes of data at offset " +
           num(r.data_offset) + " run past the records into the central directory (truncated?)");
    std::uint64_t end = r.data_offset + r.compressed_size;
    auto mismatch = [&](const std::string& what, std::uint64_t a, std::uint64_t b) {
      fail(where + ": " + what + " declares " + num(a) + ", the central directory " + num(b));
    };
    // With a data descriptor, the local header may leave CRC and sizes zero.
    const bool descriptor = (flags & descriptor_flag) != 0;
    if (!(descriptor && crc == 0) && crc != r.crc32)
      fail(where + ": local header declares CRC-32 " + hex32(crc) + ", the central directory " +
           hex32(r.crc32));
    if (!(descriptor && local_compressed == 0) && local_compressed != r.compressed_size)
      mismatch("local header compressed size", local_compressed, r.compressed_size);
    if (!(descriptor && local_size == 0) && local_size != r.size)
      mismatch("local header size", local_size, r.size);
    if (descriptor) {
      if (fits(end, 4, cd_offset) && le32(data + end) == descriptor_signature) end += 4;
      const std::uint64_t width = z64.present ? 8 : 4;
      if (!fits(end, 4 + 2 * width, cd_offset))
        fail(where + ": data descriptor at offset " + num(end) +
             " runs into the central directory");
      const unsigned char* d = data + end;
      const std::uint32_t d_crc = le32(d);
      const std::uint64_t d_compressed = width == 8 ? le64(d + 4) : le32(d + 4);
      const std::uint64_t d_size = width == 8 ? le64(d + 12) : le32(d + 8);
      if (d_crc != r.crc32)
        fail(where + ": data descriptor declares CRC-32 " + hex32(d_crc) +
             ", the central directory " + hex32(r.crc32));
      if (d_compressed != r.compressed_size)
        mismatch("data descriptor compressed size", d_compressed, r.compressed_size);
      if (d_size != r.size) mismatch("data descriptor size", d_size, r.size);
      end += 4 + 2 * width;
    }
    spans.push_back({h, end, i});
  }
  std::sort(spans.begin(), spans.end(),
            [](const span& a, const span& b) { return a.begin < b.begin; });
  for (std::size_t i = 1; i < spans.size(); ++i) {
    if (spans[i].begin < spans[i - 1].end)
      fail("records '" + entries_[spans[i - 1].index].name + "' and '" +
           entries_[spans[i].index].name + "' overlap (at offset " + num(spans[i].begin) + ")");
  }
}

const entry* archive::find(const std::string& name) const {
  for (const entry& e : entries_) {
    if (e.name == name) return &e;
  }
  return nullptr;
}

record_bytes archive::read(const entry& e, std::uint64_t max_size) const {
  const std::string where = origin_ + ": record '" + e.name + "'";
  auto fail = [&](const std::string& what) { throw sedloss::io_error(where + " " + what); };
  if (e.size > max_size)
    fail("declares " + num(e.size) + " bytes, more than the " + num(max_size) + " allowed for it");
  record_bytes out;
  const unsigned char* source = bytes_.data() + e.data_offset;
  if (e.method == 0) {
    out.data = source;
    out.size = static_cast<std::size_t>(e.size);
  } else {
    try {
      out.owned.resize(static_cast<std::size_t>(e.size));
    } catch (const std::bad_alloc&) {
      fail("needs " + num(e.size) + " bytes of memory to inflate, which are not available");
    }
    z_stream z{};
    if (inflateInit2(&z, -MAX_WBITS) != Z_OK)
      fail("cannot be inflated (zlib initialisation failed)");
    struct end_guard {
      z_stream& z;
      ~end_guard() { inflateEnd(&z); }
    } guard{z};
    std::uint64_t in_left = e.compressed_size, out_left = e.size;
    unsigned char beyond = 0;  // one byte past the declared size: inflating into it is an error
    z.next_in = const_cast<Bytef*>(source);
    z.next_out = out.owned.data();
    for (;;) {
      if (z.avail_in == 0 && in_left > 0) {
        z.avail_in = static_cast<uInt>(std::min(in_left, zlib_chunk));
        in_left -= z.avail_in;
      }
      if (z.avail_out == 0) {
        if (out_left > 0) {
          z.avail_out = static_cast<uInt>(std::min(out_left, zlib_chunk));
          out_left -= z.avail_out;
        } else {
          z.next_out = &beyond;
          z.avail_out = 1;
        }
      }
      const int rc = inflate(&z, Z_NO_FLUSH);
      if (z.total_out > e.size)
        fail("inflates to more than its declared " + num(e.size) + " bytes");
      if (rc == Z_STREAM_END) break;
      if (rc == Z_BUF_ERROR)
        fail("has deflate data that ends before its stream does (truncated or corrupt)");
      if (rc != Z_OK)
        fail("has corrupt deflate data (zlib: " + std::string(z.msg ? z.msg : "error") + ")");
    }
    if (z.total_out != e.size)
      fail("inflates to " + num(z.total_out) + " bytes, but declares " + num(e.size));
    if (z.avail_in != 0 || in_left != 0)
      fail("has " + num(z.avail_in + in_left) + " bytes after the end of its deflate stream");
    out.data = out.owned.data();
    out.size = out.owned.size();
  }
  const std::uint32_t crc = crc_of(out.data, out.size);
  if (crc != e.crc32)
    fail("fails its CRC-32 check (declared " + hex32(e.crc32) + ", the data has " + hex32(crc) +
         "): the file is corrupt");
  return out;
}

void archive::verify_all() const {
  for (const entry& e : entries_) (void)read(e);
}

std::vector<unsigned char> read_file(const std::string& path, const std::string& origin) {
  auto fail = [&](const std::string& what) { throw sedloss::io_error(origin + " " + what); };
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) fail(std::string("cannot be opened: ") + std::strerror(errno));
  struct closer {
    int fd;
    ~closer() { ::close(fd); }
  } close_at_exit{fd};
  struct stat st {};
  if (::fstat(fd, &st) != 0) fail(std::string("cannot be read: ") + std::strerror(errno));
  if (!S_ISREG(st.st_mode)) fail("is not a regular file");
  const auto size = static_cast<std::uint64_t>(st.st_size);
  if (size > max_file_size)
    fail("has " + num(size) + " bytes, more than the " + num(max_file_size) +
         " a checkpoint may have");
  std::vector<unsigned char> bytes;
  try {
    bytes.resize(static_cast<std::size_t>(size));
  } catch (const std::bad_alloc&) {
    fail("needs " + num(size) + " bytes of memory to be read, which are not available");
  }
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t got = ::read(fd, bytes.data() + done, bytes.size() - done);
    if (got < 0 && errno == EINTR) continue;
    if (got < 0) fail(std::string("cannot be read: ") + std::strerror(errno));
    if (got == 0) fail("became shorter while it was read");
    done += static_cast<std::size_t>(got);
  }
  return bytes;
}

}  // namespace sednet::zip
