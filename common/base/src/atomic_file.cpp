#include "dlsm/base/atomic_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <system_error>

#include "dlsm/base/error.hpp"
#include "dlsm/base/fd.hpp"

namespace dlsm {

namespace fs = std::filesystem;

namespace {

[[noreturn]] void io_error(const std::string& what, int err) {
    throw Error(ErrorCode::Io, what + ": " + std::strerror(err));
}

fs::path folder_of(const fs::path& path) {
    const fs::path folder = path.parent_path();
    return folder.empty() ? fs::path(".") : folder;
}

} // namespace

fs::path temp_path_of(const fs::path& path) {
    fs::path tmp = path;
    tmp += ".tmp";
    return tmp;
}

void fsync_dir(const fs::path& dir) {
    UniqueFd fd(::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC));
    if (!fd)
        io_error(dir.string() + ": cannot open the folder", errno);
    if (::fsync(fd.get()) != 0)
        io_error(dir.string() + ": cannot fsync the folder", errno);
}

void commit_temp_file(const fs::path& tmp, const fs::path& path) {
    {
        // Linux allows fsync on a descriptor opened read-only.
        UniqueFd fd(::open(tmp.c_str(), O_RDONLY | O_CLOEXEC));
        if (!fd)
            io_error(tmp.string() + ": cannot open for fsync", errno);
        if (::fsync(fd.get()) != 0)
            io_error(tmp.string() + ": fsync failed", errno);
    }
    std::error_code ec;
    fs::rename(tmp, path, ec);
    if (ec) {
        throw Error(ErrorCode::Io, path.string() + ": cannot rename " + tmp.string() +
                                       " into place: " + ec.message());
    }
    fsync_dir(folder_of(path));
}

void write_file_atomic(const fs::path& path, std::string_view contents, const AtomicWrite& how) {
    const std::string name = path.string();
    const fs::path tmp = temp_path_of(path);
    UniqueFd fd(
        ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC | O_NOFOLLOW, how.mode));
    if (!fd)
        io_error(name + ": cannot create " + tmp.string(), errno);
    try {
        write_all(fd.get(), contents.data(), contents.size(),
                  name + ": cannot write " + tmp.string());
        if (how.durable && ::fsync(fd.get()) != 0)
            io_error(name + ": cannot fsync " + tmp.string(), errno);
        if (::close(fd.release()) != 0)
            io_error(name + ": cannot close " + tmp.string(), errno);
        if (how.replace) {
            if (::rename(tmp.c_str(), path.c_str()) != 0)
                io_error(name + ": cannot rename " + tmp.string() + " into place", errno);
        } else {
            // link() fails if the target exists: an existing file is never replaced.
            if (::link(tmp.c_str(), path.c_str()) != 0) {
                const int err = errno;
                if (err == EEXIST)
                    throw Error(ErrorCode::Io, name + ": already exists (not replaced)");
                io_error(name, err);
            }
            ::unlink(tmp.c_str());
        }
    } catch (...) {
        ::unlink(tmp.c_str());
        throw;
    }
    if (how.durable)
        fsync_dir(folder_of(path));
}

} // namespace dlsm
