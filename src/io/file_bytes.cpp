#include "file_bytes.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <limits>
#include <memory>

#include "sedloss/error.hpp"
#include "sedloss/io/image.hpp"

namespace sedloss::io::detail {

void fail(const std::string& path, const std::string& what) {
  throw ::sedloss::io_error(path + ": " + what);
}

namespace {
struct file_closer {
  void operator()(std::FILE* f) const noexcept { std::fclose(f); }
};
}  // namespace

std::FILE* open_for_reading(const std::string& path) {
  // O_NONBLOCK: opening a FIFO for reading would otherwise wait for a writer.
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) fail(path, std::string("cannot open for reading (") + std::strerror(errno) + ")");
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    fail(path, S_ISDIR(st.st_mode) ? "is a directory, not a file"
                                   : "is not a regular file (a FIFO, socket or device)");
  }
  ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) & ~O_NONBLOCK);
  std::FILE* f = ::fdopen(fd, "rb");
  if (f == nullptr) {
    ::close(fd);
    fail(path, std::string("cannot open for reading (") + std::strerror(errno) + ")");
  }
  return f;
}

std::vector<std::uint8_t> read_file(const std::string& path, std::size_t max_bytes) {
  std::unique_ptr<std::FILE, file_closer> f(open_for_reading(path));
  if (std::fseek(f.get(), 0, SEEK_END) != 0) fail(path, "cannot seek (not a regular file?)");
  const long size = std::ftell(f.get());
  if (size < 0) fail(path, "cannot determine the file size (not a regular file?)");
  if (static_cast<unsigned long>(size) > max_bytes)
    fail(path, "file of " + std::to_string(size) + " bytes exceeds the limit of " +
                   std::to_string(max_bytes) + " bytes");
  std::rewind(f.get());
  std::vector<std::uint8_t> bytes(static_cast<std::size_t>(size));
  if (!bytes.empty() && std::fread(bytes.data(), 1, bytes.size(), f.get()) != bytes.size())
    fail(path, "read error");
  return bytes;
}

void write_file(const std::string& path, const std::vector<std::uint8_t>& bytes) {
  write_file_atomically(path, bytes.data(), bytes.size());
}

namespace {
std::string size_text(long long width, long long height) {
  return std::to_string(width) + " x " + std::to_string(height);
}
}  // namespace

std::size_t checked_value_count(const std::string& path, long long width, long long height,
                                long long channels) {
  if (width <= 0 || height <= 0 || channels <= 0)
    fail(path, "invalid image size " + size_text(width, height) + " x " + std::to_string(channels));
  if (width > max_image_side || height > max_image_side)
    fail(path, "declared image size " + size_text(width, height) + " exceeds the limit of " +
                   std::to_string(max_image_side) + " per side");
  // both sides ≤ 2^15 here: the products below cannot overflow
  const auto pixels =
      static_cast<unsigned long long>(width) * static_cast<unsigned long long>(height);
  if (pixels > max_image_pixels)
    fail(path, "declared image size " + size_text(width, height) + " (" + std::to_string(pixels) +
                   " pixels) exceeds the limit of " + std::to_string(max_image_pixels) + " pixels");
  if (static_cast<unsigned long long>(channels) > max_image_values / pixels)
    fail(path, "declared image size " + size_text(width, height) + " x " +
                   std::to_string(channels) + " exceeds the limit of " +
                   std::to_string(max_image_values) + " values");
  return static_cast<std::size_t>(pixels * static_cast<unsigned long long>(channels));
}

void check_expected_size(const std::string& path, long long width, long long height,
                         const expected_size& expected) {
  if (expected.width <= 0) return;
  if (width != expected.width || height != expected.height)
    fail(path, "declared image size " + size_text(width, height) + " differs from the expected " +
                   size_text(expected.width, expected.height) +
                   (expected.source.empty() ? std::string() : " of " + expected.source));
}

bool host_is_little_endian() noexcept {
  const std::uint16_t one = 1;
  std::uint8_t first;
  std::memcpy(&first, &one, 1);
  return first == 1;
}

}  // namespace sedloss::io::detail

namespace sedloss::io {

namespace {

/// The temporary file of one atomic write: closed and removed unless committed.
struct temporary_file {
  std::string path;
  int fd = -1;
  bool committed = false;
  temporary_file() = default;
  temporary_file(const temporary_file&) = delete;
  temporary_file& operator=(const temporary_file&) = delete;
  ~temporary_file() {
    if (fd >= 0) ::close(fd);
    if (!committed && !path.empty()) ::unlink(path.c_str());
  }
};

}  // namespace

void write_file_atomically(const std::string& path, const void* data, std::size_t size) {
  const std::size_t slash = path.find_last_of('/');
  const std::string prefix = slash == std::string::npos ? std::string() : path.substr(0, slash + 1);
  const std::string base = path.substr(prefix.size());
  const std::string dir = prefix.empty() ? "." : prefix;
  if (base.empty()) detail::fail(path, "cannot write: the path names a directory");
  // A hidden name next to the target, unique within this process (counter) and across
  // processes (pid); O_EXCL never takes over an existing file.
  static std::atomic<unsigned long> counter{0};
  temporary_file tmp;
  for (int attempt = 0; tmp.fd < 0; ++attempt) {
    const std::string name =
        prefix + "." + base + ".tmp" + std::to_string(::getpid()) + "." + std::to_string(counter++);
    tmp.fd = ::open(name.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (tmp.fd >= 0)
      tmp.path = name;
    else if (errno != EEXIST || attempt >= 100)
      detail::fail(path, "cannot create a temporary file in " + dir + " (" + std::strerror(errno) +
                             "); the file is unchanged");
  }
  struct stat existing {};
  if (::stat(path.c_str(), &existing) == 0 && S_ISREG(existing.st_mode))
    (void)::fchmod(tmp.fd, existing.st_mode & 07777);  // as truncating it would have kept them
  const auto* bytes = static_cast<const unsigned char*>(data);
  for (std::size_t done = 0; done < size;) {
    const ::ssize_t n = ::write(tmp.fd, bytes + done, size - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0)
      detail::fail(path, std::string("write error (") + std::strerror(n < 0 ? errno : EIO) +
                             "); the file is unchanged");
    done += static_cast<std::size_t>(n);
  }
  if (::fsync(tmp.fd) != 0)
    detail::fail(path, std::string("write error on fsync (") + std::strerror(errno) +
                           "); the file is unchanged");
  const int fd = tmp.fd;
  tmp.fd = -1;
  if (::close(fd) != 0)
    detail::fail(path, std::string("write error on close (") + std::strerror(errno) +
                           "); the file is unchanged");
  if (::rename(tmp.path.c_str(), path.c_str()) != 0)
    detail::fail(path, std::string("cannot replace the file (") + std::strerror(errno) +
                           "); it is unchanged");
  tmp.committed = true;
  // The rename reaches the disk with the directory (best effort: not every file system syncs
  // directories).
  const int dir_fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir_fd >= 0) {
    (void)::fsync(dir_fd);
    ::close(dir_fd);
  }
}

int remove_stale_temporaries(const std::string& directory) {
  namespace fs = std::filesystem;
  int removed = 0;
  std::error_code ec;
  for (fs::directory_iterator it(directory, ec), end; !ec && it != end; it.increment(ec)) {
    // ".<name>.tmp<pid>.<n>", as write_file_atomically names them
    const std::string name = it->path().filename().string();
    const std::size_t tag = name.rfind(".tmp");
    if (name.size() < 2 || name[0] != '.' || tag == std::string::npos || tag < 2) continue;
    const std::string rest = name.substr(tag + 4);
    const std::size_t dot = rest.find('.');
    if (dot == 0 || dot == std::string::npos || dot + 1 == rest.size() ||
        rest.find_first_not_of("0123456789.") != std::string::npos ||
        rest.find('.', dot + 1) != std::string::npos)
      continue;
    const long pid = std::stol(rest.substr(0, dot));
    const bool writer_alive = pid > 0 && pid <= std::numeric_limits<::pid_t>::max() &&
                              (::kill(static_cast<::pid_t>(pid), 0) == 0 || errno == EPERM);
    if (writer_alive || !it->is_regular_file(ec)) continue;
    if (fs::remove(it->path(), ec)) ++removed;
  }
  return removed;
}

}  // namespace sedloss::io
