// Starting programs from an argv vector (spawn.hpp).
#include "spawn.hpp"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <map>

#include "dlsm/base/error.hpp"
#include "posix_util.hpp"

extern char** environ;

namespace dlsm::server {

namespace fs = std::filesystem;

pid_t spawn_process(const SpawnOptions& o) {
    if (o.argv.empty())
        throw Error(ErrorCode::Internal, "spawn_process: empty argv");
    // Environment: inherited, with env_add replacing same-named entries.
    std::map<std::string, std::string> env;
    for (char** e = environ; e && *e; ++e) {
        const std::string kv = *e;
        env[kv.substr(0, kv.find('='))] = kv;
    }
    for (const auto& kv : o.env_add)
        env[kv.substr(0, kv.find('='))] = kv;
    std::vector<std::string> env_strings;
    for (auto& [k, kv] : env)
        env_strings.push_back(kv);
    std::vector<char*> envp, argv;
    for (auto& s : env_strings)
        envp.push_back(s.data());
    envp.push_back(nullptr);
    std::vector<std::string> args = o.argv;
    for (auto& s : args)
        argv.push_back(s.data());
    argv.push_back(nullptr);

    posix_spawn_file_actions_t fa;
    posix_spawnattr_t attr;
    posix_spawn_file_actions_init(&fa);
    posix_spawnattr_init(&attr);
    // The fd to pass is first moved above 10, so that dup2 to 3 always clears close-on-exec.
    UniqueFd pass;
    if (o.pass_fd >= 0) {
        pass.reset(::fcntl(o.pass_fd, F_DUPFD_CLOEXEC, 10));
        if (!pass)
            throw Error(ErrorCode::Io, std::string("dup: ") + std::strerror(errno));
    }
    posix_spawn_file_actions_addopen(&fa, 0, o.stdin_path.c_str(), O_RDONLY, 0);
    posix_spawn_file_actions_addopen(&fa, 1, o.stdout_path.c_str(), O_WRONLY | O_CREAT | O_APPEND,
                                     0600);
    posix_spawn_file_actions_addopen(&fa, 2, o.stderr_path.c_str(), O_WRONLY | O_CREAT | O_APPEND,
                                     0600);
    if (pass)
        posix_spawn_file_actions_adddup2(&fa, pass.get(), 3);
    posix_spawn_file_actions_addclosefrom_np(&fa, pass ? 4 : 3);
    if (!o.work_dir.empty())
        posix_spawn_file_actions_addchdir_np(&fa, o.work_dir.c_str());

    short flags = POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF;
    if (o.new_session)
        flags |= POSIX_SPAWN_SETSID;
    posix_spawnattr_setflags(&attr, flags);
    sigset_t none, defaults;
    sigemptyset(&none);
    posix_spawnattr_setsigmask(&attr, &none);
    sigemptyset(&defaults);
    for (int sig : {SIGTERM, SIGINT, SIGHUP, SIGPIPE, SIGCHLD, SIGQUIT, SIGUSR1, SIGUSR2}) {
        sigaddset(&defaults, sig);
    }
    posix_spawnattr_setsigdefault(&attr, &defaults);

    pid_t pid = 0;
    const int rc = ::posix_spawnp(&pid, argv[0], &fa, &attr, argv.data(), envp.data());
    posix_spawn_file_actions_destroy(&fa);
    posix_spawnattr_destroy(&attr);
    if (rc != 0) {
        throw Error(ErrorCode::Io, "cannot start " + o.argv[0] + ": " + std::strerror(rc));
    }
    return pid;
}

fs::path self_executable() {
    std::error_code ec;
    const fs::path p = fs::read_symlink("/proc/self/exe", ec);
    if (ec)
        throw Error(ErrorCode::Io, "cannot find the running executable: " + ec.message());
    return p;
}

std::optional<fs::path> find_in_path(const std::string& name) {
    if (name.find('/') != std::string::npos)
        return fs::path(name);
    const char* path = std::getenv("PATH");
    std::string dirs = path ? path : "/usr/local/bin:/usr/bin:/bin";
    std::size_t start = 0;
    while (start <= dirs.size()) {
        const std::size_t end = dirs.find(':', start);
        const std::string dir =
            dirs.substr(start, end == std::string::npos ? std::string::npos : end - start);
        const fs::path candidate = fs::path(dir.empty() ? "." : dir) / name;
        if (::access(candidate.c_str(), X_OK) == 0)
            return candidate;
        if (end == std::string::npos)
            break;
        start = end + 1;
    }
    return std::nullopt;
}

} // namespace dlsm::server
