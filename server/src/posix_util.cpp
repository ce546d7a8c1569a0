// POSIX helpers of the daemon (posix_util.hpp).
#include "posix_util.hpp"

#include <fcntl.h>
#include <linux/openat2.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <dirent.h>
#include <fstream>
#include <sstream>

#include "dlsm/base/error.hpp"

namespace dlsm::server {

namespace fs = std::filesystem;

namespace {

[[noreturn]] void io_error(const std::string& what, int err) {
    throw Error(ErrorCode::Io, what + ": " + std::strerror(err));
}

} // namespace

void make_private_dir(const fs::path& dir) {
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec)
        throw Error(ErrorCode::Io, dir.string() + ": cannot create the folder: " + ec.message());
    if (::chmod(dir.c_str(), 0700) != 0)
        io_error(dir.string() + ": cannot make it private (0700)", errno);
}

void pwrite_all(int fd, const void* data, std::size_t size, std::int64_t offset,
                const std::string& what) {
    const char* p = static_cast<const char*>(data);
    while (size > 0) {
        const ssize_t n = ::pwrite(fd, p, size, off_t(offset));
        if (n < 0) {
            if (errno == EINTR)
                continue;
            io_error(what, errno);
        }
        p += n;
        size -= std::size_t(n);
        offset += n;
    }
}

std::size_t pread_full(int fd, void* data, std::size_t size, std::int64_t offset,
                       const std::string& what) {
    char* p = static_cast<char*>(data);
    std::size_t got = 0;
    while (got < size) {
        const ssize_t n = ::pread(fd, p + got, size - got, off_t(offset) + off_t(got));
        if (n < 0) {
            if (errno == EINTR)
                continue;
            io_error(what, errno);
        }
        if (n == 0)
            break;
        got += std::size_t(n);
    }
    return got;
}

std::optional<std::string> read_file_if_exists(const fs::path& path) {
    UniqueFd fd(::open(path.c_str(), O_RDONLY | O_CLOEXEC));
    if (!fd) {
        if (errno == ENOENT)
            return std::nullopt;
        io_error(path.string() + ": cannot open", errno);
    }
    std::string out;
    char buf[65536];
    while (true) {
        const ssize_t n = ::read(fd.get(), buf, sizeof buf);
        if (n < 0) {
            if (errno == EINTR)
                continue;
            io_error(path.string() + ": cannot read", errno);
        }
        if (n == 0)
            break;
        out.append(buf, std::size_t(n));
    }
    return out;
}

int open_beneath(int dir_fd, const std::string& relative, int flags, mode_t mode) {
    open_how how{};
    how.flags = std::uint64_t(flags | O_CLOEXEC);
    how.mode = (flags & O_CREAT) ? mode : 0;
    how.resolve = RESOLVE_BENEATH | RESOLVE_NO_SYMLINKS | RESOLVE_NO_MAGICLINKS;
    const long fd = ::syscall(SYS_openat2, dir_fd, relative.c_str(), &how, sizeof how);
    if (fd >= 0 || errno != ENOSYS)
        return int(fd);
    // Fallback: walk the components, refusing links at every step.
    if (relative.empty() || relative.front() == '/') {
        errno = EXDEV;
        return -1;
    }
    int cur = ::dup(dir_fd);
    if (cur < 0)
        return -1;
    std::size_t start = 0;
    while (true) {
        const std::size_t end = relative.find('/', start);
        const std::string part =
            relative.substr(start, end == std::string::npos ? std::string::npos : end - start);
        if (part.empty() || part == "." || part == "..") {
            ::close(cur);
            errno = EXDEV;
            return -1;
        }
        const bool last = end == std::string::npos;
        const int next =
            last ? ::openat(cur, part.c_str(), flags | O_CLOEXEC | O_NOFOLLOW, mode)
                 : ::openat(cur, part.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC | O_NOFOLLOW);
        const int err = errno;
        ::close(cur);
        if (next < 0) {
            errno = err;
            return -1;
        }
        if (last)
            return next;
        cur = next;
        start = end + 1;
    }
}

UniqueFd make_dirs_beneath(int dir_fd, const std::string& relative_dir) {
    UniqueFd cur(::dup(dir_fd));
    if (!cur)
        io_error("dup", errno);
    std::size_t start = 0;
    while (start < relative_dir.size()) {
        const std::size_t end = relative_dir.find('/', start);
        const std::string part =
            relative_dir.substr(start, end == std::string::npos ? std::string::npos : end - start);
        if (part.empty() || part == "." || part == "..") {
            throw Error(ErrorCode::Io, relative_dir + ": refused folder name");
        }
        if (::mkdirat(cur.get(), part.c_str(), 0700) != 0 && errno != EEXIST) {
            io_error(relative_dir + ": cannot create folder " + part, errno);
        }
        UniqueFd next(
            ::openat(cur.get(), part.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC | O_NOFOLLOW));
        if (!next)
            io_error(relative_dir + ": cannot open folder " + part, errno);
        cur = std::move(next);
        if (end == std::string::npos)
            break;
        start = end + 1;
    }
    return cur;
}

UniqueFd open_dir(const fs::path& dir) {
    UniqueFd fd(::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC));
    if (!fd)
        io_error(dir.string() + ": cannot open the folder", errno);
    return fd;
}

std::optional<ProcStat> read_proc_stat(pid_t pid) {
    if (pid <= 0)
        return std::nullopt;
    std::ifstream in("/proc/" + std::to_string(pid) + "/stat");
    if (!in)
        return std::nullopt;
    std::string line;
    std::getline(in, line);
    // "pid (comm) state ppid pgrp session ..." – comm may hold spaces and parentheses: the
    // fields after it start after the last ')'.
    const std::size_t close = line.rfind(')');
    if (close == std::string::npos)
        return std::nullopt;
    std::istringstream rest(line.substr(close + 1));
    ProcStat s;
    s.pid = pid;
    long long field = 0;
    rest >> s.state >> s.ppid >> s.pgid >> s.sid;
    // Fields 7 … 21, then 22 = starttime.
    for (int k = 7; k <= 21; ++k)
        rest >> field;
    rest >> s.start_ticks;
    if (!rest)
        return std::nullopt;
    return s;
}

bool process_matches(pid_t pid, std::uint64_t start_ticks) {
    const auto s = read_proc_stat(pid);
    return s && s->state != 'Z' && s->state != 'X' && s->start_ticks == start_ticks;
}

std::vector<ProcStat> processes_in_session(pid_t sid) {
    std::vector<ProcStat> out;
    if (sid <= 0)
        return out;
    DIR* d = ::opendir("/proc");
    if (!d)
        return out;
    while (const dirent* e = ::readdir(d)) {
        char* end = nullptr;
        const long pid = std::strtol(e->d_name, &end, 10);
        if (*end != '\0' || pid <= 0)
            continue;
        const auto s = read_proc_stat(pid_t(pid));
        if (s && s->sid == sid && s->state != 'Z' && s->state != 'X')
            out.push_back(*s);
    }
    ::closedir(d);
    return out;
}

std::string boot_id() {
    std::ifstream in("/proc/sys/kernel/random/boot_id");
    std::string id;
    std::getline(in, id);
    return id;
}

bool try_lock(int fd) {
    return ::flock(fd, LOCK_EX | LOCK_NB) == 0;
}

std::int64_t free_bytes(const fs::path& path) {
    struct statvfs st {};
    if (::statvfs(path.c_str(), &st) != 0)
        io_error(path.string() + ": statvfs", errno);
    return std::int64_t(st.f_bavail) * std::int64_t(st.f_frsize);
}

} // namespace dlsm::server
