#include "dlsm/base/atomic_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <system_error>

#include "dlsm/base/error.hpp"

namespace dlsm {

namespace fs = std::filesystem;

namespace {

// fsyncs a file or a folder (opened read-only, which Linux allows for fsync).
void sync_path(const fs::path& path, bool directory) {
    const int flags = O_RDONLY | O_CLOEXEC | (directory ? O_DIRECTORY : 0);
    const int fd = ::open(path.c_str(), flags);
    if (fd < 0) {
        throw Error(ErrorCode::Io,
                    path.string() + ": cannot open for fsync: " + std::strerror(errno));
    }
    if (::fsync(fd) != 0) {
        const int saved = errno;
        ::close(fd);
        throw Error(ErrorCode::Io, path.string() + ": fsync failed: " + std::strerror(saved));
    }
    ::close(fd);
}

} // namespace

fs::path temp_path_of(const fs::path& path) {
    fs::path tmp = path;
    tmp += ".tmp";
    return tmp;
}

void commit_temp_file(const fs::path& tmp, const fs::path& path) {
    sync_path(tmp, false);
    std::error_code ec;
    fs::rename(tmp, path, ec);
    if (ec) {
        throw Error(ErrorCode::Io, path.string() + ": cannot rename " + tmp.string() +
                                       " into place: " + ec.message());
    }
    fs::path folder = path.parent_path();
    if (folder.empty())
        folder = ".";
    sync_path(folder, true);
}

void write_file_atomic(const fs::path& path, const std::string& contents) {
    const std::string name = path.string();
    const fs::path tmp = temp_path_of(path);
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) {
        throw Error(ErrorCode::Io,
                    name + ": cannot create " + tmp.string() + ": " + std::strerror(errno));
    }
    auto fail = [&](const std::string& what, int err, bool opened) {
        if (opened)
            ::close(fd);
        std::error_code ec;
        fs::remove(tmp, ec);
        throw Error(ErrorCode::Io, name + ": " + what + ": " + std::strerror(err));
    };
    const char* data = contents.data();
    std::size_t left = contents.size();
    while (left > 0) {
        const ssize_t written = ::write(fd, data, left);
        if (written < 0) {
            if (errno == EINTR)
                continue;
            fail("cannot write " + tmp.string(), errno, true);
        }
        data += written;
        left -= static_cast<std::size_t>(written);
    }
    if (::fsync(fd) != 0)
        fail("cannot fsync " + tmp.string(), errno, true);
    if (::close(fd) != 0)
        fail("cannot close " + tmp.string(), errno, false);
    try {
        commit_temp_file(tmp, path);
    } catch (...) {
        std::error_code ec;
        fs::remove(tmp, ec);
        throw;
    }
}

} // namespace dlsm
