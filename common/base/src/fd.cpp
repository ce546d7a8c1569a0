#include "dlsm/base/fd.hpp"

#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "dlsm/base/error.hpp"

namespace dlsm {

UniqueFd& UniqueFd::operator=(UniqueFd&& o) noexcept {
    if (this != &o)
        reset(o.release());
    return *this;
}

UniqueFd::~UniqueFd() {
    reset();
}

void UniqueFd::reset(int fd) {
    if (fd_ >= 0)
        ::close(fd_);
    fd_ = fd;
}

void write_all(int fd, const void* data, std::size_t size, const std::string& what) {
    const char* p = static_cast<const char*>(data);
    while (size > 0) {
        const ssize_t n = ::write(fd, p, size);
        if (n < 0) {
            if (errno == EINTR)
                continue;
            throw Error(ErrorCode::Io, what + ": " + std::strerror(errno));
        }
        p += n;
        size -= std::size_t(n);
    }
}

} // namespace dlsm
