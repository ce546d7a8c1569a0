// Child processes of the client (job_process.hpp).
#include "job_process.hpp"

#include <poll.h>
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

// Bytes of a line without '\n' handed on in pieces of this size (memory bounded).
constexpr std::size_t kMaxLine = 64 * 1024;

} // namespace

ProcessResult run_and_capture(const std::vector<std::string>& argv) {
    const Captured c = run_captured(piped(argv, true));
    return {c.exit_status(), c.output};
}

PipedChild::PipedChild(const std::vector<std::string>& argv) {
    SpawnOptions o = piped(argv, false);
    o.err = Stdio::pipe();
    Child child = spawn(o);
    pid_ = child.pid;
    streams_[0].fd = child.out.release();
    streams_[1].fd = child.err.release();
}

PipedChild::~PipedChild() {
    for (Stream& s : streams_) {
        if (s.fd >= 0)
            ::close(s.fd);
    }
    if (pid_ > 0 && status_ < 0)
        wait();
}

std::optional<ChildLine> PipedChild::next_line() {
    while (true) {
        for (int k = 0; k < 2; ++k) {
            Stream& s = streams_[k];
            const std::size_t nl = s.buffer.find('\n');
            if (nl != std::string::npos) {
                ChildLine line{s.buffer.substr(0, nl), k == 1};
                s.buffer.erase(0, nl + 1);
                return line;
            }
            if ((s.eof && !s.buffer.empty()) || s.buffer.size() > kMaxLine) {
                ChildLine line{std::string(), k == 1};
                line.text.swap(s.buffer);
                return line;
            }
        }
        pollfd fds[2];
        nfds_t n = 0;
        int which[2];
        for (int k = 0; k < 2; ++k) {
            if (!streams_[k].eof) {
                fds[n] = pollfd{streams_[k].fd, POLLIN, 0};
                which[n++] = k;
            }
        }
        if (n == 0)
            return std::nullopt;
        if (::poll(fds, n, -1) < 0) {
            if (errno == EINTR)
                continue;
            for (Stream& s : streams_)
                s.eof = true;
            continue;
        }
        for (nfds_t i = 0; i < n; ++i) {
            if (!(fds[i].revents & (POLLIN | POLLHUP | POLLERR)))
                continue;
            Stream& s = streams_[which[i]];
            char buf[8192];
            const ssize_t got = ::read(s.fd, buf, sizeof buf);
            if (got < 0 && errno == EINTR)
                continue;
            if (got <= 0)
                s.eof = true;
            else
                s.buffer.append(buf, std::size_t(got));
        }
    }
}

int PipedChild::wait() {
    if (status_ < 0 && pid_ > 0)
        status_ = wait_exit_status(pid_);
    return status_;
}

} // namespace dlsm::client
