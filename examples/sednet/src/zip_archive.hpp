#pragma once
/// \file zip_archive.hpp
/// A strict, bounded reader for the zip archives that `torch.save` and LibTorch's archives write
/// (miniz: stored records, data descriptors, zip64 end records), without LibTorch. The whole file
/// is held in memory; every structure is checked before it is used:
/// - the end of central directory record (and the zip64 one where present), the central
///   directory, and every record's local header agree on name, method, CRC-32 and sizes;
/// - records lie inside the file, before the central directory, and do not overlap;
/// - stored records (method 0) have equal compressed and uncompressed sizes; deflated records
///   (method 8, zlib) inflate to exactly their declared size, never more;
/// - every record read is checked against its CRC-32.
/// Declared sizes are bounded before anything is allocated or inflated (see docs/limits.md,
/// "Checkpoints"). Every error is a sedloss::io_error that starts with the caller's `origin`
/// (normally "function: file 'path'") and names the record or the offset.

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace sednet::zip {

/// Largest declared (uncompressed) size of one record: 2 GiB.
constexpr std::uint64_t max_record_size = std::uint64_t{1} << 31;
/// Largest archive file read into memory: 16 GiB.
constexpr std::uint64_t max_file_size = std::uint64_t{1} << 34;
/// The records of an archive together may declare at most `expansion_ratio` × the file size +
/// `expansion_slack` bytes (what a deflate bomb would exceed); the same budget bounds the tensors
/// a state dict materialises (torch_save_reader.hpp).
constexpr std::uint64_t expansion_ratio = 100;
constexpr std::uint64_t expansion_slack = std::uint64_t{1} << 20;

/// expansion_ratio × file_size + expansion_slack, saturating.
std::uint64_t expansion_budget(std::uint64_t file_size);

/// One record, as the central directory declares it (and the local header confirms).
struct entry {
  std::string name;          ///< as stored, e.g. "archive/data/0"
  std::uint16_t method = 0;  ///< 0 stored, 8 deflate
  std::uint32_t crc32 = 0;   ///< of the uncompressed bytes
  std::uint64_t compressed_size = 0;
  std::uint64_t size = 0;           ///< uncompressed
  std::uint64_t header_offset = 0;  ///< of the local header
  std::uint64_t data_offset = 0;    ///< of the (compressed) data
};

/// Bytes of one record: a view into the archive (stored records) or into `owned` (inflated).
/// Valid as long as both the archive and this object live.
struct record_bytes {
  const unsigned char* data = nullptr;
  std::size_t size = 0;
  std::vector<unsigned char> owned;
};

/// A parsed, validated zip archive over bytes it owns.
class archive {
 public:
  /// Parses `bytes`; throws sedloss::io_error (starting with `origin`) when the structure is
  /// malformed, inconsistent, encrypted, uses another method than stored/deflate, or declares
  /// sizes beyond the limits above.
  archive(std::vector<unsigned char> bytes, std::string origin);

  archive(const archive&) = delete;
  archive& operator=(const archive&) = delete;
  archive(archive&&) = default;
  archive& operator=(archive&&) = default;

  /// The records in central directory order.
  const std::vector<entry>& entries() const { return entries_; }
  /// The record named exactly `name`, or nullptr.
  const entry* find(const std::string& name) const;
  /// Reads one record, refusing it when it declares more than `max_size` bytes, and checks its
  /// size and CRC-32. Throws sedloss::io_error naming the record.
  record_bytes read(const entry& e, std::uint64_t max_size = max_record_size) const;
  /// Reads every record (and discards it): checks all CRC-32s and sizes.
  void verify_all() const;

  const std::vector<unsigned char>& bytes() const { return bytes_; }
  const std::string& origin() const { return origin_; }

 private:
  std::vector<unsigned char> bytes_;
  std::string origin_;
  std::vector<entry> entries_;
};

/// Reads a whole file (at most max_file_size bytes). `origin` starts the error messages; the
/// errors say whether the file is missing, unreadable or too large.
std::vector<unsigned char> read_file(const std::string& path, const std::string& origin);

}  // namespace sednet::zip
