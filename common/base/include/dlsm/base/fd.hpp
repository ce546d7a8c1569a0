#pragma once
// Owned file descriptors and the one write loop (dlsm_base). Used by the atomic files, the
// process spawner and the daemon's own files.

#include <cstddef>
#include <string>

namespace dlsm {

// An owned file descriptor (closed on destruction).
class UniqueFd {
public:
    UniqueFd() = default;
    explicit UniqueFd(int fd) : fd_(fd) {}
    UniqueFd(UniqueFd&& o) noexcept : fd_(o.release()) {}
    UniqueFd& operator=(UniqueFd&& o) noexcept;
    UniqueFd(const UniqueFd&) = delete;
    UniqueFd& operator=(const UniqueFd&) = delete;
    ~UniqueFd();
    int get() const { return fd_; }
    int release() {
        const int fd = fd_;
        fd_ = -1;
        return fd;
    }
    explicit operator bool() const { return fd_ >= 0; }
    void reset(int fd = -1);

private:
    int fd_ = -1;
};

// Writes all `size` bytes (EINTR and short writes retried). Throws Error(Io) "<what>: <reason>".
void write_all(int fd, const void* data, std::size_t size, const std::string& what);

} // namespace dlsm
