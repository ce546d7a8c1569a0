#pragma once
// Child processes of the client, started from an argv vector (dlsm/base/process.hpp: posix_spawn,
// never a shell): the on-demand daemon and, for `dlsm run`, mpirun. (find_in_path: paths.hpp.)

#include <sys/types.h>

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "dlsm/base/paths.hpp"

namespace dlsm::client {

struct ProcessResult {
    int status = -1;    // exit status, or 128 + signal
    std::string output; // stdout and stderr together
};
// Runs `argv` to its end (stdin /dev/null), capturing its output. Throws Error(Io) when it
// cannot be started.
ProcessResult run_and_capture(const std::vector<std::string>& argv);

// A child whose stdout is read line by line through a pipe (stderr is inherited).
class PipedChild {
public:
    explicit PipedChild(const std::vector<std::string>& argv);
    ~PipedChild();
    PipedChild(const PipedChild&) = delete;
    PipedChild& operator=(const PipedChild&) = delete;
    // The next line of the child's stdout (without '\n'); nullopt at end of output.
    std::optional<std::string> next_line();
    // Waits for the child; exit status or 128 + signal.
    int wait();
    pid_t pid() const { return pid_; }

private:
    pid_t pid_ = -1;
    int fd_ = -1;
    std::string buffer_;
    bool eof_ = false;
    int status_ = -1;
};

} // namespace dlsm::client
