#pragma once
// POSIX helpers of the daemon: opening beneath a folder without following links, /proc process
// facts (start time, session), locks, positioned reads and writes. Every function that can fail
// throws dlsm::Error(Io) naming the path and the system error, unless it says otherwise. The
// helpers it shares with the rest live in dlsm_base: UniqueFd and write_all (fd.hpp), durable
// writes (atomic_file.hpp), time stamps (time.hpp), random ids (hex.hpp).

#include <sys/types.h>

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "dlsm/base/atomic_file.hpp"
#include "dlsm/base/fd.hpp"
#include "dlsm/base/hex.hpp"
#include "dlsm/base/time.hpp"

namespace dlsm::server {

// Creates `dir` (and missing parents) and makes it mode 0700.
void make_private_dir(const std::filesystem::path& dir);
// The whole file, or nullopt when it does not exist (other errors throw).
std::optional<std::string> read_file_if_exists(const std::filesystem::path& path);
void pwrite_all(int fd, const void* data, std::size_t size, std::int64_t offset,
                const std::string& what);
// Reads up to `size` bytes at `offset` (short only at end of file).
std::size_t pread_full(int fd, void* data, std::size_t size, std::int64_t offset,
                       const std::string& what);

// Opens `relative` beneath the folder `dir_fd` refusing "..", absolute paths and every symbolic
// link on the way (openat2 RESOLVE_BENEATH | RESOLVE_NO_SYMLINKS; on kernels without openat2,
// a component-by-component walk with O_NOFOLLOW). -1 with errno set on failure (ELOOP/EXDEV for
// a link or an escape).
int open_beneath(int dir_fd, const std::string& relative, int flags, mode_t mode = 0600);
// Creates the folders of `relative_dir` beneath `dir_fd` (mode 0700, no links followed) and
// returns an O_PATH-free descriptor of the last one (O_DIRECTORY). Throws Error(Io).
UniqueFd make_dirs_beneath(int dir_fd, const std::string& relative_dir);
UniqueFd open_dir(const std::filesystem::path& dir);

// Facts of a live process from /proc/PID/stat; nullopt if there is no such process.
struct ProcStat {
    pid_t pid = 0;
    char state = '?'; // R, S, D, Z, …
    pid_t ppid = 0, pgid = 0, sid = 0;
    std::uint64_t start_ticks = 0; // field 22: start time after boot, in clock ticks
};
std::optional<ProcStat> read_proc_stat(pid_t pid);
// True iff `pid` is alive (not a zombie) and started at `start_ticks`: the check that tells a
// re-used pid from the recorded process.
bool process_matches(pid_t pid, std::uint64_t start_ticks);
// Every live (non-zombie) process whose session id is `sid`.
std::vector<ProcStat> processes_in_session(pid_t sid);
// /proc/sys/kernel/random/boot_id ("" if unreadable): pids and start ticks mean something only
// within one boot.
std::string boot_id();

// flock(LOCK_EX | LOCK_NB): true if taken.
bool try_lock(int fd);

// Free bytes for an unprivileged user on the file system holding `path` (statvfs f_bavail).
std::int64_t free_bytes(const std::filesystem::path& path);

} // namespace dlsm::server
