// The shepherd: `dlsmd shepherd --attempt-dir D --lock-fd N -- mpirun …` (launcher.hpp).
//
// Started by the daemon in a session of its own (setsid), it outlives the daemon. Its steps:
//   1. become a child subreaper (orphaned ranks are re-parented to it, so it can reap them);
//      keep the attempt's lock (fd N, inherited) for its whole life, out of its children's reach
//   2. write shepherd.json {pid, start_ticks, sid, boot_id, state: "launching"}
//   3. start mpirun in a process group of its own (so the daemon can signal mpirun's group
//      without hitting the shepherd) and rewrite shepherd.json with mpirun's pid
//   4. wait for mpirun, reaping every orphan on the way; SIGTERM/SIGINT/SIGHUP sent to the
//      shepherd are forwarded to mpirun's group
//   5. when mpirun is gone, SIGKILL whatever is left in the session, until nothing is
//   6. write exit.json {exit_code | signal, finished, leftovers_killed} and exit 0
// Contract: exit.json exists only once no process of the session other than the shepherd is
// alive; a crash of the shepherd leaves shepherd.json without exit.json (the daemon's "lost").
#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <thread>

#include <nlohmann/json.hpp>

#include "dlsm/base/process.hpp"
#include "launcher.hpp"
#include "posix_util.hpp"

namespace dlsm::server {

namespace fs = std::filesystem;

namespace {

volatile sig_atomic_t g_mpirun_pgid = 0;
volatile sig_atomic_t g_pending_signal = 0;

extern "C" void forward_signal(int sig) {
    if (g_mpirun_pgid > 0) {
        ::kill(-pid_t(g_mpirun_pgid), sig);
    } else {
        g_pending_signal = sig;
    }
}

// shepherd.json is atomic but not fsynced (a power cut ends the processes it describes, and the
// new boot id tells the daemon so); exit.json, the attempt's outcome, is fsynced.
void write_json(const fs::path& path, const nlohmann::json& j, bool sync) {
    write_file_atomic(path, j.dump(1), {.mode = 0600, .durable = sync});
}

nlohmann::json shepherd_json(const ShepherdInfo& s, const char* state) {
    return {{"pid", s.pid},         {"start_ticks", s.start_ticks}, {"sid", s.sid},
            {"boot_id", s.boot_id}, {"mpirun_pid", s.mpirun_pid},   {"mpirun_pgid", s.mpirun_pgid},
            {"state", state},       {"time", utc_now_millis()}};
}

void write_exit(const fs::path& dir, const ExitInfo& e) {
    nlohmann::json j{{"finished", utc_now_millis()},
                     {"message", e.message},
                     {"leftovers_killed", e.leftovers_killed}};
    j["exit_code"] = e.exit_code ? nlohmann::json(*e.exit_code) : nlohmann::json();
    j["signal"] = e.signal ? nlohmann::json(*e.signal) : nlohmann::json();
    write_json(dir / "exit.json", j, true);
}

void reap_all_nohang() {
    int st = 0;
    while (::waitpid(-1, &st, WNOHANG) > 0) {
    }
}

// Step 5: nothing of the session may outlive the attempt. Returns how many were killed.
int sweep_session(pid_t self) {
    int killed = 0;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    bool first = true;
    while (std::chrono::steady_clock::now() < deadline) {
        reap_all_nohang();
        const auto procs = processes_in_session(::getsid(0));
        int others = 0;
        for (const auto& p : procs) {
            if (p.pid == self)
                continue;
            ++others;
            ::kill(p.pid, SIGKILL);
        }
        if (first)
            killed = others;
        first = false;
        if (others == 0)
            break;
        // Killed processes become zombies of their parents (or of us): give them a moment.
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    reap_all_nohang();
    return killed;
}

} // namespace

int shepherd_main(const fs::path& dir, int lock_fd, const std::vector<std::string>& argv) {
    // 1. The sweep of step 5 kills the whole session: it must be ours alone.
    if (::getsid(0) != ::getpid() && ::setsid() < 0) {
        ExitInfo refused;
        refused.message = "the shepherd is not alone in its session; refusing to run";
        try {
            write_exit(dir, refused);
        } catch (...) {
        }
        return 1;
    }
    ::prctl(PR_SET_CHILD_SUBREAPER, 1);
    if (lock_fd >= 0)
        ::fcntl(lock_fd, F_SETFD, FD_CLOEXEC);
    struct sigaction sa {};
    sa.sa_handler = forward_signal;
    sigemptyset(&sa.sa_mask);
    for (int sig : {SIGTERM, SIGINT, SIGHUP})
        ::sigaction(sig, &sa, nullptr);
    ::signal(SIGPIPE, SIG_IGN);

    ShepherdInfo info;
    info.pid = ::getpid();
    info.sid = ::getsid(0);
    info.boot_id = boot_id();
    if (const auto st = read_proc_stat(info.pid))
        info.start_ticks = st->start_ticks;
    ExitInfo exit;
    try {
        // 2.
        write_json(dir / "shepherd.json", shepherd_json(info, "launching"), false);
        if (argv.empty())
            throw std::runtime_error("no command to run");
        if (g_pending_signal) {
            exit.signal = int(g_pending_signal);
            exit.message = "stopped before mpirun was started";
            write_exit(dir, exit);
            return 0;
        }
        // 3. In a process group of its own (set before exec: no race with the first signal);
        // the lock stays ours (close-on-exec). posix_spawn reports a failed exec itself.
        SpawnOptions o;
        o.argv = argv;
        o.in = o.out = o.err = Stdio::inherit();
        o.group = ProcessGroup::NewGroup;
        pid_t child = -1;
        try {
            child = spawn(o).pid;
        } catch (const SpawnError& e) {
            // As a forked child whose exec failed would have ended.
            exit.message = "cannot execute " + argv[0] + ": " + std::strerror(e.error_number());
            exit.exit_code = 127;
        }
        if (child > 0) {
            info.mpirun_pid = child;
            info.mpirun_pgid = child;
            g_mpirun_pgid = child;
            write_json(dir / "shepherd.json", shepherd_json(info, "running"), false);
            if (g_pending_signal)
                ::kill(-child, int(g_pending_signal));
        }
        // 4.
        while (child > 0) {
            int st = 0;
            const pid_t p = ::waitpid(-1, &st, 0);
            if (p < 0) {
                if (errno == EINTR)
                    continue;
                break; // ECHILD: nothing left
            }
            if (p == child) {
                if (WIFEXITED(st))
                    exit.exit_code = WEXITSTATUS(st);
                if (WIFSIGNALED(st))
                    exit.signal = WTERMSIG(st);
                break;
            }
        }
        g_mpirun_pgid = 0;
        // 5.
        exit.leftovers_killed = sweep_session(info.pid);
    } catch (const std::exception& e) {
        exit.message = e.what();
        exit.leftovers_killed = sweep_session(info.pid);
    }
    // 6.
    try {
        write_exit(dir, exit);
    } catch (...) {
        return 1;
    }
    return 0;
}

} // namespace dlsm::server
