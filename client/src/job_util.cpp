// Small pieces shared by the job commands (job_util.hpp).
#include "job_util.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <thread>

#include <fmt/format.h>

#include "dlsm/base/error.hpp"

namespace dlsm::client {

void Backoff::wait() {
    std::this_thread::sleep_for(next_);
    next_ = std::min(next_ * 2, std::chrono::milliseconds(5000));
}

std::string human_bytes(std::int64_t b) {
    const double v = double(b);
    if (b >= 1000000000)
        return fmt::format("{:.2f} GB", v / 1e9);
    if (b >= 1000000)
        return fmt::format("{:.1f} MB", v / 1e6);
    if (b >= 1000)
        return fmt::format("{:.0f} kB", v / 1e3);
    return fmt::format("{} B", b);
}

LocalFiles::~LocalFiles() {
    for (auto& [name, fd] : open_)
        ::close(fd);
}

bool LocalFiles::read(const std::string& name, std::int64_t offset, std::int64_t length,
                      std::string& out) {
    const auto it = files_.find(name);
    if (it == files_.end() || offset < 0 || length < 0 || length > (64 << 20))
        return false;
    int& fd = open_[name];
    if (fd <= 0) {
        fd = ::open(it->second.c_str(), O_RDONLY | O_CLOEXEC);
        if (fd < 0)
            throw Error(ErrorCode::Io,
                        it->second.string() + ": cannot open: " + std::strerror(errno));
    }
    out.resize(std::size_t(length));
    std::size_t got = 0;
    while (got < out.size()) {
        const ssize_t n =
            ::pread(fd, out.data() + got, out.size() - got, off_t(offset) + off_t(got));
        if (n < 0 && errno == EINTR)
            continue;
        if (n < 0)
            throw Error(ErrorCode::Io,
                        it->second.string() + ": cannot read: " + std::strerror(errno));
        if (n == 0)
            return false;
        got += std::size_t(n);
    }
    return true;
}

} // namespace dlsm::client
