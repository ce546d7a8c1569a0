// Child processes of the client (job_process.hpp).
#include "job_process.hpp"

#include <unistd.h>

#include <cerrno>

#include "dlsm/base/process.hpp"

namespace dlsm::client {

namespace {

// argv with stdin on /dev/null, stdout (and stderr when `both`) to a pipe; signal mask and
// dispositions inherited.
SpawnOptions piped(const std::vector<std::string>& argv, bool both) {
    SpawnOptions o;
    o.argv = argv;
    o.out = Stdio::pipe();
    o.err = both ? Stdio::as_stdout() : Stdio::inherit();
    o.signals = SignalReset::None;
    return o;
}

} // namespace

ProcessResult run_and_capture(const std::vector<std::string>& argv) {
    const Captured c = run_captured(piped(argv, true));
    return {c.exit_status(), c.output};
}

PipedChild::PipedChild(const std::vector<std::string>& argv) {
    Child child = spawn(piped(argv, false));
    pid_ = child.pid;
    fd_ = child.out.release();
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
        status_ = wait_exit_status(pid_);
    return status_;
}

} // namespace dlsm::client
