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

// A child whose stdout and stderr are read line by line through two pipes, in the order the
// lines arrive, each tagged with its stream: a caller that redraws a terminal line (the
// progress view) prints the child's stderr lines itself, so they never land on that line.
struct ChildLine {
    std::string text; // without its '\n'
    bool stderr_line = false;
};
class PipedChild {
public:
    explicit PipedChild(const std::vector<std::string>& argv);
    ~PipedChild();
    PipedChild(const PipedChild&) = delete;
    PipedChild& operator=(const PipedChild&) = delete;
    // The next whole line of either stream (a last line without '\n' at the end of its
    // stream), or nullopt once both have ended. Blocks.
    std::optional<ChildLine> next_line();
    // Waits for the child: its exit status, or 128 + the signal that ended it.
    int wait();
    pid_t pid() const { return pid_; }

private:
    struct Stream {
        int fd = -1;
        std::string buffer;
        bool eof = false;
    };
    pid_t pid_ = -1;
    Stream streams_[2]; // stdout, stderr
    int status_ = -1;
};

} // namespace dlsm::client
