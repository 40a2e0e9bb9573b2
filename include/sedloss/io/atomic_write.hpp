#pragma once
/// \file atomic_write.hpp
/// All-or-nothing file output of sedloss::io (compiled library `sedloss::io`): the readers'
/// writers and the evaluation reports (JSON, CSV, plot data) write through it.

#include <cstddef>
#include <string>

namespace sedloss::io {

/// Writes `size` bytes to `path` so that `path` afterwards holds either its previous content or
/// all of them, never a part: they go to a temporary file in the same directory (so that the
/// rename stays within one file system), which is flushed to disk (fsync) and renamed over
/// `path`, and the directory is synced. An existing file's permission bits are kept; a symbolic
/// link at `path` is replaced by the file, not followed. On failure the temporary file is
/// removed and sedloss::io_error names `path` and the reason.
void write_file_atomically(const std::string& path, const void* data, std::size_t size);

/// Removes the temporary files that write_file_atomically leaves in `directory` when its process
/// is killed during a write (`.<name>.tmp<pid>.<n>`), unless that process is still running.
/// Returns how many were removed; a directory that cannot be listed removes nothing.
int remove_stale_temporaries(const std::string& directory);

/// write_file_atomically of a text.
inline void write_file_atomically(const std::string& path, const std::string& text) {
  write_file_atomically(path, text.data(), text.size());
}

}  // namespace sedloss::io
