#pragma once
// Child processes (dlsm_base): started from an argv vector with posix_spawn, never through a
// shell. Safe in a multi-threaded process (the daemon has ZeroMQ's I/O threads, the solver
// MPI's): nothing runs between fork and exec but the file actions. Used for the shepherd, the
// model validator, mpirun, the on-demand daemon and gnuplot.

#include <sys/types.h>

#include <chrono>
#include <cstddef>
#include <filesystem>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "dlsm/base/error.hpp"
#include "dlsm/base/fd.hpp"

namespace dlsm {

// Where one of a child's standard streams comes from or goes to.
struct Stdio {
    enum class Kind {
        Inherit,  // the parent's
        Null,     // /dev/null
        File,     // `path`: stdin read-only; stdout/stderr O_APPEND | O_CREAT, mode 0600
        Pipe,     // a pipe to the parent (Child::in, out, err)
        AsStdout, // stderr only: wherever stdout goes (2>&1)
    };
    Kind kind = Kind::Null;
    std::filesystem::path path;

    static Stdio inherit() { return {Kind::Inherit, {}}; }
    static Stdio null() { return {Kind::Null, {}}; }
    static Stdio file(std::filesystem::path p) { return {Kind::File, std::move(p)}; }
    static Stdio pipe() { return {Kind::Pipe, {}}; }
    static Stdio as_stdout() { return {Kind::AsStdout, {}}; }
};

enum class ProcessGroup {
    Inherit,    // the parent's session and process group
    NewSession, // setsid(): own session and group (outlives the parent's terminal and group)
    NewGroup,   // setpgid(0, 0): own group, so that the whole group can be signalled
};

enum class SignalReset {
    None,   // mask and ignored signals inherited (plain fork + exec)
    Common, // mask cleared; TERM, INT, HUP, PIPE, CHLD, QUIT, USR1, USR2 to their defaults
    All,    // mask cleared; every signal to its default
};

struct SpawnOptions {
    std::vector<std::string> argv;    // argv[0] is the program: a path, or (search_path) a name
    bool search_path = true;          // look argv[0] up in PATH when it has no '/'
    std::vector<std::string> env_add; // "NAME=value", replacing the inherited NAME
    std::filesystem::path work_dir;   // empty: the parent's
    Stdio in = Stdio::null();
    Stdio out = Stdio::null();
    Stdio err = Stdio::null();
    int pass_fd = -1;            // handed to the child as fd 3 (e.g. a held lock)
    bool close_other_fds = true; // every descriptor above 2 (above 3 with pass_fd) closed
    ProcessGroup group = ProcessGroup::Inherit;
    SignalReset signals = SignalReset::Common;
};

// A started child: its pid and the parent's ends of the pipes asked for.
struct Child {
    pid_t pid = -1;
    UniqueFd in;  // write end of the child's stdin (Stdio::pipe())
    UniqueFd out; // read end of its stdout
    UniqueFd err; // read end of its stderr
};

// The program could not be started (missing, not executable, bad work_dir, …): Error(Io)
// "cannot start <argv[0]>: <reason>", with the system's errno.
class SpawnError : public Error {
public:
    SpawnError(const std::string& program, int error_number);
    int error_number() const { return errno_; }

private:
    int errno_;
};

// Starts the program. Throws SpawnError, or Error(Io) when a pipe cannot be made, or
// Error(Internal) for an empty argv.
Child spawn(const SpawnOptions& options);

// waitpid(pid) with EINTR retried: the raw wait status, or nullopt when waitpid fails (not our
// child, or reaped already).
std::optional<int> wait_for(pid_t pid);
// A wait status as one number: the exit status, or 128 + the signal that killed it.
int exit_status_of(int wait_status);
// exit_status_of(wait_for(pid)), -1 when the wait failed.
int wait_exit_status(pid_t pid);

struct CaptureOptions {
    std::size_t max_bytes = std::numeric_limits<std::size_t>::max(); // kept; the rest is drained
    std::chrono::milliseconds timeout{0}; // > 0: SIGKILL when it is over (the child only)
};

struct Captured {
    int wait_status = -1;   // raw (WIFEXITED, …); -1 when the wait failed
    bool timed_out = false; // killed at CaptureOptions::timeout
    std::string output;     // the captured stream, trailing '\n' and ' ' removed
    // exit_status_of(wait_status), or -1 when the wait failed.
    int exit_status() const { return wait_status < 0 ? -1 : exit_status_of(wait_status); }
};

// Runs `options` to its end and captures the one stream that is Stdio::pipe() (stdout, with
// err = Stdio::as_stdout() both, or stderr); no other stream may be a pipe (Error(Internal)).
// Throws as spawn().
Captured run_captured(const SpawnOptions& options, const CaptureOptions& capture = {});

} // namespace dlsm
