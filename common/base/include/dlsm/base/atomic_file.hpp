#pragma once
// Files that appear whole or not at all: every writer of the project writes "<path>.tmp",
// fsyncs it, renames it over `path` and fsyncs the folder, so a file under its final name is
// complete (what the daemon may ship, what a restart may read). Errors are Error(Io) naming
// the path and the system's reason; on failure the temp file is removed and `path` untouched.

#include <sys/types.h>

#include <filesystem>
#include <string>
#include <string_view>

namespace dlsm {

// "<path>.tmp": the name a file is written under before it is renamed to `path`.
std::filesystem::path temp_path_of(const std::filesystem::path& path);

// fsyncs the folder `dir` (its entries: a rename or link in it survives a power cut).
void fsync_dir(const std::filesystem::path& dir);

// fsyncs `tmp`, renames it to `path` and fsyncs the folder of `path`.
void commit_temp_file(const std::filesystem::path& tmp, const std::filesystem::path& path);

struct AtomicWrite {
    mode_t mode = 0644; // of a new file (less the umask); 0600 for the daemon's and keys
    // false: no fsync of the file or the folder. Still atomic for every process (a crash of
    // the writer leaves old or new), but a power cut may lose it: for facts that a power cut
    // makes moot anyway (the processes they describe die with it).
    bool durable = true;
    // false: `path` is created only if it does not exist (link(2), not rename(2)); an existing
    // file is never replaced: Error(Io) "<path>: already exists (not replaced)".
    bool replace = true;
};

// Atomically replaces `path` with `contents`: "<path>.tmp" is created (never through a
// symbolic link), written, fsynced and renamed over `path`, and the folder fsynced. Its
// folder must exist.
void write_file_atomic(const std::filesystem::path& path, std::string_view contents,
                       const AtomicWrite& how = {});

} // namespace dlsm
