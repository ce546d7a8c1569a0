// Child processes of the client (job_process.hpp).
#include "job_process.hpp"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>

#include "dlsm/base/error.hpp"

extern char** environ;

namespace dlsm::client {

namespace fs = std::filesystem;

namespace {

// Spawns argv with stdout (and stderr when `both`) to the write end of a new pipe; returns the
// read end.
pid_t spawn_piped(const std::vector<std::string>& argv, bool both, int& read_fd) {
    int fds[2];
    if (::pipe2(fds, O_CLOEXEC) != 0)
        throw Error(ErrorCode::Io, std::string("pipe: ") + std::strerror(errno));
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_adddup2(&fa, fds[1], 1);
    if (both)
        posix_spawn_file_actions_adddup2(&fa, fds[1], 2);
    std::vector<std::string> args = argv;
    std::vector<char*> a;
    for (auto& s : args)
        a.push_back(s.data());
    a.push_back(nullptr);
    pid_t pid = -1;
    const int rc = ::posix_spawnp(&pid, a[0], &fa, nullptr, a.data(), environ);
    posix_spawn_file_actions_destroy(&fa);
    ::close(fds[1]);
    if (rc != 0) {
        ::close(fds[0]);
        throw Error(ErrorCode::Io, "cannot start " + argv[0] + ": " + std::strerror(rc));
    }
    read_fd = fds[0];
    return pid;
}

int wait_status(pid_t pid) {
    int st = 0;
    while (::waitpid(pid, &st, 0) < 0) {
        if (errno != EINTR)
            return -1;
    }
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

} // namespace

std::optional<fs::path> find_in_path(const std::string& name) {
    if (name.find('/') != std::string::npos)
        return fs::path(name);
    const char* path = std::getenv("PATH");
    const std::string dirs = path ? path : "/usr/local/bin:/usr/bin:/bin";
    std::size_t start = 0;
    while (true) {
        const std::size_t end = dirs.find(':', start);
        const std::string dir =
            dirs.substr(start, end == std::string::npos ? std::string::npos : end - start);
        const fs::path candidate = fs::path(dir.empty() ? "." : dir) / name;
        if (::access(candidate.c_str(), X_OK) == 0)
            return candidate;
        if (end == std::string::npos)
            return std::nullopt;
        start = end + 1;
    }
}

ProcessResult run_and_capture(const std::vector<std::string>& argv) {
    int fd = -1;
    const pid_t pid = spawn_piped(argv, true, fd);
    ProcessResult r;
    char buf[4096];
    while (true) {
        const ssize_t n = ::read(fd, buf, sizeof buf);
        if (n < 0 && errno == EINTR)
            continue;
        if (n <= 0)
            break;
        r.output.append(buf, std::size_t(n));
    }
    ::close(fd);
    r.status = wait_status(pid);
    while (!r.output.empty() && (r.output.back() == '\n' || r.output.back() == ' '))
        r.output.pop_back();
    return r;
}

PipedChild::PipedChild(const std::vector<std::string>& argv) {
    pid_ = spawn_piped(argv, false, fd_);
}

PipedChild::~PipedChild() {
    if (fd_ >= 0)
        ::close(fd_);
    if (pid_ > 0 && status_ < 0)
        wait();
}

std::optional<std::string> PipedChild::next_line() {
    while (true) {
        const std::size_t nl = buffer_.find('\n');
        if (nl != std::string::npos) {
            std::string line = buffer_.substr(0, nl);
            buffer_.erase(0, nl + 1);
            return line;
        }
        if (eof_) {
            if (buffer_.empty())
                return std::nullopt;
            std::string line;
            line.swap(buffer_);
            return line;
        }
        char buf[8192];
        const ssize_t n = ::read(fd_, buf, sizeof buf);
        if (n < 0 && errno == EINTR)
            continue;
        if (n <= 0) {
            eof_ = true;
            continue;
        }
        buffer_.append(buf, std::size_t(n));
    }
}

int PipedChild::wait() {
    if (status_ < 0 && pid_ > 0)
        status_ = wait_status(pid_);
    return status_;
}

} // namespace dlsm::client
