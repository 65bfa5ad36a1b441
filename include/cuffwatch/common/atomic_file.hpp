// Writing a file so that a reader, or the process restarted after a crash, finds the old file or the whole new
// one, never half of it: the one routine every file the product keeps (maps, map-set manifests, models) goes through.
#pragma once

#include <filesystem>
#include <string_view>

namespace cuffwatch::common {

// A temporary file beside `path` (a name unique to this process and call), the bytes written in full, fsync,
// rename over `path`, fsync of the folder. On any failure the temporary file is removed and common::Error
// (internal, code "io_error") names the file, the step and the system's reason; `path` is then untouched.
void write_file_atomically(const std::filesystem::path& path, std::string_view bytes, unsigned mode = 0644);

// fsync of a folder, so that a rename or a new entry in it survives a power loss. A folder that cannot be
// opened is left alone (the rename itself has happened; nothing is lost by skipping the sync).
void fsync_directory(const std::filesystem::path& dir);

}  // namespace cuffwatch::common
