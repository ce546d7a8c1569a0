#pragma once
// Starting programs from an argv vector (posix_spawn; never a shell): used for the shepherd, the
// model validator and, in the client, the daemon itself. Safe in a multi-threaded process (the
// daemon has ZeroMQ's I/O threads): nothing runs between fork and exec but the file actions.

#include <sys/types.h>

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace dlsm::server {

struct SpawnOptions {
    std::vector<std::string> argv;    // argv[0] is the program: a path, or a name in PATH
    std::vector<std::string> env_add; // "NAME=value", replacing the inherited NAME
    std::filesystem::path stdin_path = "/dev/null";
    std::filesystem::path stdout_path = "/dev/null"; // opened O_APPEND | O_CREAT, 0600
    std::filesystem::path stderr_path = "/dev/null";
    std::filesystem::path work_dir; // empty: the caller's
    bool new_session = false;       // setsid(): own session and process group
    int pass_fd = -1;               // handed to the child as fd 3 (e.g. a held lock)
};

// Starts the program; every other descriptor is closed in the child, signal mask and
// dispositions are reset. Throws Error(Io) when it cannot be started (program missing: the
// message names it).
pid_t spawn_process(const SpawnOptions& options);

// The absolute path of the running executable (/proc/self/exe).
std::filesystem::path self_executable();
// `name` if it contains a '/', else its first match in PATH (nullopt if none).
std::optional<std::filesystem::path> find_in_path(const std::string& name);

} // namespace dlsm::server
