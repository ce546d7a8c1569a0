#include "dlsm/base/process.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <map>

extern char** environ;

namespace dlsm {

namespace {

[[noreturn]] void io_error(const std::string& what, int err) {
    throw Error(ErrorCode::Io, what + ": " + std::strerror(err));
}

// A copy of `fd` numbered 10 or above, close-on-exec: the file actions' dup2 to 0…3 then never
// meets a descriptor it has already replaced, and always clears close-on-exec on the target.
UniqueFd high_copy(int fd) {
    UniqueFd copy(::fcntl(fd, F_DUPFD_CLOEXEC, 10));
    if (!copy)
        io_error("dup", errno);
    return copy;
}

// The file actions and attributes of one spawn, destroyed with it.
struct SpawnActions {
    posix_spawn_file_actions_t fa;
    posix_spawnattr_t attr;
    SpawnActions() {
        posix_spawn_file_actions_init(&fa);
        posix_spawnattr_init(&attr);
    }
    ~SpawnActions() {
        posix_spawn_file_actions_destroy(&fa);
        posix_spawnattr_destroy(&attr);
    }
    SpawnActions(const SpawnActions&) = delete;
    SpawnActions& operator=(const SpawnActions&) = delete;
};

// The child's environment: the inherited one with env_add replacing same-named entries
// (sorted by name), or the inherited one as it is when there is nothing to add.
std::vector<std::string> merged_environment(const std::vector<std::string>& env_add) {
    std::map<std::string, std::string> env;
    for (char** e = environ; e && *e; ++e) {
        const std::string kv = *e;
        env[kv.substr(0, kv.find('='))] = kv;
    }
    for (const auto& kv : env_add)
        env[kv.substr(0, kv.find('='))] = kv;
    std::vector<std::string> out;
    out.reserve(env.size());
    for (auto& [name, kv] : env)
        out.push_back(std::move(kv));
    return out;
}

} // namespace

SpawnError::SpawnError(const std::string& program, int error_number)
    : Error(ErrorCode::Io, "cannot start " + program + ": " + std::strerror(error_number)),
      errno_(error_number) {}

Child spawn(const SpawnOptions& o) {
    if (o.argv.empty())
        throw Error(ErrorCode::Internal, "spawn: empty argv");
    if (o.in.kind == Stdio::Kind::AsStdout || o.out.kind == Stdio::Kind::AsStdout)
        throw Error(ErrorCode::Internal, "spawn: only stderr can go where stdout goes");

    std::vector<std::string> args = o.argv;
    std::vector<char*> argv;
    argv.reserve(args.size() + 1);
    for (auto& s : args)
        argv.push_back(s.data());
    argv.push_back(nullptr);
    std::vector<std::string> env_strings;
    std::vector<char*> envp;
    if (!o.env_add.empty()) {
        env_strings = merged_environment(o.env_add);
        for (auto& s : env_strings)
            envp.push_back(s.data());
        envp.push_back(nullptr);
    }

    SpawnActions sa;
    Child child;
    // The child's ends of the pipes, closed in the parent once the child has them.
    std::vector<UniqueFd> child_ends;
    auto add_stream = [&](const Stdio& s, int target) {
        const bool input = target == 0;
        switch (s.kind) {
        case Stdio::Kind::Inherit:
            break;
        case Stdio::Kind::Null:
            posix_spawn_file_actions_addopen(&sa.fa, target, "/dev/null",
                                             input ? O_RDONLY : O_WRONLY, 0);
            break;
        case Stdio::Kind::File:
            posix_spawn_file_actions_addopen(&sa.fa, target, s.path.c_str(),
                                             input ? O_RDONLY : O_WRONLY | O_CREAT | O_APPEND,
                                             0600);
            break;
        case Stdio::Kind::Pipe: {
            int fds[2];
            if (::pipe2(fds, O_CLOEXEC) != 0)
                io_error("pipe", errno);
            UniqueFd read_end(fds[0]), write_end(fds[1]);
            UniqueFd& their_end = input ? read_end : write_end;
            UniqueFd theirs = high_copy(their_end.get());
            UniqueFd mine = std::move(input ? write_end : read_end);
            posix_spawn_file_actions_adddup2(&sa.fa, theirs.get(), target);
            child_ends.push_back(std::move(theirs));
            (target == 0 ? child.in : target == 1 ? child.out : child.err) = std::move(mine);
            break;
        }
        case Stdio::Kind::AsStdout:
            posix_spawn_file_actions_adddup2(&sa.fa, 1, 2);
            break;
        }
    };
    add_stream(o.in, 0);
    add_stream(o.out, 1);
    add_stream(o.err, 2);
    // Last: the file actions above may use descriptors numbered 3 (never above 10).
    UniqueFd pass;
    if (o.pass_fd >= 0) {
        pass = high_copy(o.pass_fd);
        posix_spawn_file_actions_adddup2(&sa.fa, pass.get(), 3);
    }
    if (o.close_other_fds)
        posix_spawn_file_actions_addclosefrom_np(&sa.fa, pass ? 4 : 3);
    if (!o.work_dir.empty())
        posix_spawn_file_actions_addchdir_np(&sa.fa, o.work_dir.c_str());

    short flags = 0;
    if (o.signals != SignalReset::None) {
        flags |= POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF;
        sigset_t none, defaults;
        sigemptyset(&none);
        posix_spawnattr_setsigmask(&sa.attr, &none);
        if (o.signals == SignalReset::All) {
            sigfillset(&defaults);
        } else {
            sigemptyset(&defaults);
            for (int sig : {SIGTERM, SIGINT, SIGHUP, SIGPIPE, SIGCHLD, SIGQUIT, SIGUSR1, SIGUSR2})
                sigaddset(&defaults, sig);
        }
        posix_spawnattr_setsigdefault(&sa.attr, &defaults);
    }
    if (o.group == ProcessGroup::NewSession) {
        flags |= POSIX_SPAWN_SETSID;
    } else if (o.group == ProcessGroup::NewGroup) {
        flags |= POSIX_SPAWN_SETPGROUP;
        posix_spawnattr_setpgroup(&sa.attr, 0);
    }
    posix_spawnattr_setflags(&sa.attr, flags);

    char** env = envp.empty() ? environ : envp.data();
    const int rc = o.search_path
                       ? ::posix_spawnp(&child.pid, argv[0], &sa.fa, &sa.attr, argv.data(), env)
                       : ::posix_spawn(&child.pid, argv[0], &sa.fa, &sa.attr, argv.data(), env);
    if (rc != 0)
        throw SpawnError(o.argv[0], rc);
    return child;
}

std::optional<int> wait_for(pid_t pid) {
    int status = 0;
    while (::waitpid(pid, &status, 0) < 0) {
        if (errno != EINTR)
            return std::nullopt;
    }
    return status;
}

int exit_status_of(int status) {
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

int wait_exit_status(pid_t pid) {
    const auto status = wait_for(pid);
    return status ? exit_status_of(*status) : -1;
}

Captured run_captured(const SpawnOptions& options, const CaptureOptions& capture) {
    // One stream read to its end: a second pipe could fill up and stall the child.
    const int pipes = int(options.in.kind == Stdio::Kind::Pipe) +
                      int(options.out.kind == Stdio::Kind::Pipe) +
                      int(options.err.kind == Stdio::Kind::Pipe);
    if (pipes != 1 || options.in.kind == Stdio::Kind::Pipe)
        throw Error(ErrorCode::Internal, "run_captured: needs stdout or stderr as its one pipe");
    Child child = spawn(options);
    UniqueFd& fd = child.out ? child.out : child.err;
    Captured r;
    using Clock = std::chrono::steady_clock;
    const bool bounded = capture.timeout.count() > 0;
    const auto deadline = Clock::now() + capture.timeout;
    char buffer[4096];
    while (fd) {
        int wait_ms = -1;
        if (bounded) {
            const auto left =
                std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
            if (left.count() <= 0) {
                r.timed_out = true;
                ::kill(child.pid, SIGKILL);
                break;
            }
            wait_ms = int(std::min<long long>(left.count(), 1000));
        }
        pollfd p{fd.get(), POLLIN, 0};
        const int ready = ::poll(&p, 1, wait_ms);
        if (ready < 0 && errno != EINTR)
            break;
        if (ready <= 0)
            continue;
        const ssize_t got = ::read(fd.get(), buffer, sizeof buffer);
        if (got < 0 && errno == EINTR)
            continue;
        if (got <= 0)
            break; // end of output: the child closed it (exited)
        if (r.output.size() < capture.max_bytes)
            r.output.append(buffer,
                            std::min(std::size_t(got), capture.max_bytes - r.output.size()));
    }
    fd.reset();
    r.wait_status = wait_for(child.pid).value_or(-1);
    while (!r.output.empty() && (r.output.back() == '\n' || r.output.back() == ' '))
        r.output.pop_back();
    return r;
}

} // namespace dlsm
