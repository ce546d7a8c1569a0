#pragma once
// Files that appear whole or not at all: every writer of the project writes "<path>.tmp",
// fsyncs it, renames it over `path` and fsyncs the folder, so a file under its final name is
// complete (what the daemon may ship, what a restart may read). Errors are Error(Io) naming
// the path and the system's reason; on failure the temp file is removed and `path` untouched.

#include <filesystem>
#include <string>

namespace dlsm {

// "<path>.tmp": the name a file is written under before it is renamed to `path`.
std::filesystem::path temp_path_of(const std::filesystem::path& path);

// fsyncs `tmp`, renames it to `path` and fsyncs the folder of `path`.
void commit_temp_file(const std::filesystem::path& tmp, const std::filesystem::path& path);

// Atomically replaces `path` with `contents` (write to "<path>.tmp", fsync, rename). The file
// is created 0644; its folder must exist.
void write_file_atomic(const std::filesystem::path& path, const std::string& contents);

} // namespace dlsm
