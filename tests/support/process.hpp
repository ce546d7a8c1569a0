#pragma once
// Test helper: runs a program from an argument vector (never a shell), with stdout and stderr
// captured to files, and waits for it or signals it.
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include "temp_dir.hpp"
#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

extern char** environ;

namespace dlsm::test {

struct Process {
    pid_t pid = -1;
    std::filesystem::path out, err;

    // Exit status (or 128 + signal).
    int wait() {
        int status = 0;
        while (waitpid(pid, &status, 0) < 0) {
            if (errno != EINTR)
                throw std::runtime_error("waitpid failed");
        }
        pid = -1;
        if (WIFEXITED(status))
            return WEXITSTATUS(status);
        if (WIFSIGNALED(status))
            return 128 + WTERMSIG(status);
        return -1;
    }
    std::string stdout_text() const { return slurp(out); }
    std::string stderr_text() const { return slurp(err); }
    static std::string slurp(const std::filesystem::path& p) {
        std::ifstream in(p);
        std::stringstream s;
        s << in.rdbuf();
        return s.str();
    }
};

// Starts argv[0] (a path) with the current environment plus `env` ("NAME=value").
inline Process spawn(const std::vector<std::string>& argv, const std::filesystem::path& log_stem,
                     const std::vector<std::string>& env = {}) {
    Process p;
    p.out = log_stem.string() + ".out";
    p.err = log_stem.string() + ".err";
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 1, p.out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&fa, 2, p.err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    std::vector<std::string> envs;
    for (char** e = environ; *e; ++e)
        envs.emplace_back(*e);
    for (const auto& e : env)
        envs.push_back(e);
    std::vector<char*> cargv, cenv;
    for (const auto& a : argv)
        cargv.push_back(const_cast<char*>(a.c_str()));
    cargv.push_back(nullptr);
    for (const auto& e : envs)
        cenv.push_back(const_cast<char*>(e.c_str()));
    cenv.push_back(nullptr);
    if (posix_spawn(&p.pid, argv[0].c_str(), &fa, nullptr, cargv.data(), cenv.data()) != 0) {
        throw std::runtime_error("cannot start " + argv[0]);
    }
    posix_spawn_file_actions_destroy(&fa);
    return p;
}

inline int run(const std::vector<std::string>& argv, const std::filesystem::path& log_stem,
               const std::vector<std::string>& env = {}) {
    return spawn(argv, log_stem, env).wait();
}

// Waits until `condition` holds, checking every few milliseconds, for at most `timeout`.
inline bool wait_for(const std::function<bool()>& condition, std::chrono::seconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < end) {
        if (condition())
            return true;
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return condition();
}

// The environment mpirun needs as root in tests (DLSM_MPI_TEST_ENV of cmake/DlsmTesting.cmake).
inline std::vector<std::string> mpi_env() {
    return {"OMPI_ALLOW_RUN_AS_ROOT=1",
            "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1",
            "OMPI_MCA_rmaps_base_oversubscribe=1",
            "OMPI_MCA_mpi_yield_when_idle=1",
            "OMP_WAIT_POLICY=passive",
            "OMPI_MCA_btl=self,vader,tcp",
            "OMPI_MCA_btl_vader_single_copy_mechanism=none"};
}

} // namespace dlsm::test
