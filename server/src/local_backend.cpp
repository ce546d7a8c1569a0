// LocalMpirunBackend: mpirun on this machine under a shepherd (launcher.hpp, shepherd.cpp).
#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include <nlohmann/json.hpp>

#include "dlsm/base/error.hpp"
#include "dlsm/base/process.hpp"
#include "dlsm/protocol/protocol.hpp"
#include "launcher.hpp"
#include "posix_util.hpp"

namespace dlsm::server {

namespace fs = std::filesystem;
using nlohmann::json;

std::optional<ShepherdInfo> read_shepherd_info(const fs::path& dir) {
    try {
        const auto text = read_file_if_exists(dir / "shepherd.json");
        if (!text)
            return std::nullopt;
        const auto j = json::parse(*text, nullptr, false);
        if (!j.is_object())
            return std::nullopt;
        ShepherdInfo s;
        s.pid = j.value("pid", 0);
        s.start_ticks = j.value("start_ticks", std::uint64_t(0));
        s.sid = j.value("sid", 0);
        s.boot_id = j.value("boot_id", std::string());
        s.mpirun_pid = j.value("mpirun_pid", 0);
        s.mpirun_pgid = j.value("mpirun_pgid", 0);
        return s;
    } catch (const std::exception&) {
        return std::nullopt;
    }
}

std::optional<ExitInfo> read_exit_info(const fs::path& dir) {
    try {
        const auto text = read_file_if_exists(dir / "exit.json");
        if (!text)
            return std::nullopt;
        const auto j = json::parse(*text, nullptr, false);
        if (!j.is_object())
            return std::nullopt;
        ExitInfo e;
        if (j.contains("exit_code") && j["exit_code"].is_number_integer())
            e.exit_code = j["exit_code"].get<int>();
        if (j.contains("signal") && j["signal"].is_number_integer())
            e.signal = j["signal"].get<int>();
        e.finished = j.value("finished", std::string());
        e.message = j.value("message", std::string());
        e.leftovers_killed = j.value("leftovers_killed", 0);
        return e;
    } catch (const std::exception&) {
        return std::nullopt;
    }
}

namespace {

class LocalMpirunBackend final : public Backend {
public:
    explicit LocalMpirunBackend(std::vector<std::string> shepherd)
        : shepherd_(std::move(shepherd)), boot_(boot_id()) {}

    const char* name() const override { return "local-mpirun"; }

    void launch(const LaunchSpec& spec) override {
        const fs::path lock_path = spec.attempt_dir / "shepherd.lock";
        UniqueFd lock(::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC | O_NOFOLLOW, 0600));
        if (!lock)
            throw Error(ErrorCode::Io, lock_path.string() + ": " + std::strerror(errno));
        if (!try_lock(lock.get())) {
            throw Error(ErrorCode::Internal,
                        lock_path.string() + ": a shepherd already holds this attempt");
        }
        if (fs::exists(spec.attempt_dir / "shepherd.json") ||
            fs::exists(spec.attempt_dir / "exit.json")) {
            throw Error(ErrorCode::Internal,
                        spec.attempt_dir.string() + ": this attempt was already launched");
        }
        SpawnOptions o;
        o.argv = shepherd_;
        o.argv.insert(o.argv.end(),
                      {"--attempt-dir", spec.attempt_dir.string(), "--lock-fd", "3", "--"});
        o.argv.insert(o.argv.end(), spec.argv.begin(), spec.argv.end());
        o.env_add = spec.env;
        o.out = Stdio::file(spec.stdout_path);
        o.err = Stdio::file(spec.stderr_path);
        o.work_dir = spec.work_dir;
        o.group = ProcessGroup::NewSession;
        o.pass_fd = lock.get();
        spawn(o);
        // The shepherd holds the lock now; our descriptor closes here.
    }

    Observation observe(const fs::path& dir) override {
        Observation ob;
        if (auto e = read_exit_info(dir)) {
            ob.kind = Observation::Kind::Exited;
            ob.exit = *e;
            if (auto s = read_shepherd_info(dir))
                ob.info = *s;
            ob.handle = "shepherd pid " + std::to_string(ob.info.pid);
            return ob;
        }
        if (auto s = read_shepherd_info(dir)) {
            ob.info = *s;
            ob.handle = "shepherd pid " + std::to_string(s->pid);
            const bool alive = (s->boot_id.empty() || s->boot_id == boot_) &&
                               process_matches(s->pid, s->start_ticks);
            if (alive) {
                ob.kind =
                    s->mpirun_pid > 0 ? Observation::Kind::Running : Observation::Kind::Starting;
                return ob;
            }
            // It may have written exit.json and exited between the two reads.
            if (auto e = read_exit_info(dir)) {
                ob.kind = Observation::Kind::Exited;
                ob.exit = *e;
                return ob;
            }
            ob.kind = Observation::Kind::Lost;
            ob.message = "the shepherd (pid " + std::to_string(s->pid) +
                         ") is gone without recording how mpirun ended";
            return ob;
        }
        // No shepherd.json: either none ever ran, or one is starting and holds the lock.
        UniqueFd lock(::open((dir / "shepherd.lock").c_str(), O_RDWR | O_CLOEXEC | O_NOFOLLOW));
        if (!lock) {
            ob.kind = Observation::Kind::NotStarted;
            return ob;
        }
        if (try_lock(lock.get())) {
            ::flock(lock.get(), LOCK_UN);
            // Re-check: a shepherd that wrote its file and died in between is "lost", not new.
            if (fs::exists(dir / "shepherd.json"))
                return observe(dir);
            ob.kind = Observation::Kind::NotStarted;
            return ob;
        }
        ob.kind = Observation::Kind::Starting;
        return ob;
    }

    // SIGTERM goes to the ranks themselves (every process of the session but the shepherd and
    // mpirun): they checkpoint together and exit, and mpirun, seeing them gone, exits. mpirun
    // is not signalled while it has ranks: on SIGTERM it would first wait
    // odls_base_sigkill_timeout before passing the signal on, then kill the ranks in the middle
    // of their checkpoint one timeout later. Before mpirun has ranks, mpirun itself (or, before
    // mpirun, the shepherd, which then never starts it) gets the SIGTERM.
    void terminate(const fs::path& dir) override {
        const auto s = read_shepherd_info(dir);
        if (!s || !process_matches(s->pid, s->start_ticks))
            return;
        if (s->mpirun_pid <= 0) {
            ::kill(s->pid, SIGTERM);
            return;
        }
        int ranks = 0;
        for (pid_t pid : processes(dir)) {
            if (pid == s->mpirun_pid)
                continue;
            ::kill(pid, SIGTERM);
            ++ranks;
        }
        if (ranks == 0)
            ::kill(-s->mpirun_pgid, SIGTERM);
    }

    int kill_all(const fs::path& dir) override {
        int n = 0;
        for (pid_t pid : processes(dir)) {
            if (::kill(pid, SIGKILL) == 0)
                ++n;
        }
        return n;
    }

    std::vector<pid_t> processes(const fs::path& dir) override {
        std::vector<pid_t> out;
        const auto s = read_shepherd_info(dir);
        // Only a session led by the recorded shepherd, and never our own session.
        if (!s || s->sid <= 1 || s->sid != s->pid || s->sid == ::getsid(0))
            return out;
        for (const auto& p : processes_in_session(s->sid)) {
            if (p.pid != s->pid && p.pid != ::getpid() && p.pid > 1)
                out.push_back(p.pid);
        }
        return out;
    }

    void check_spec(const protocol::JobSpec& spec) const override {
        const auto& s = spec.scheduler;
        if (s.empty())
            return;
        const char* field = s.nodes                  ? "nodes"
                            : !s.time.empty()        ? "time"
                            : !s.partition.empty()   ? "partition"
                            : !s.account.empty()     ? "account"
                            : !s.qos.empty()         ? "qos"
                            : !s.mem_per_cpu.empty() ? "mem_per_cpu"
                            : s.continues            ? "continue"
                                                     : "sbatch";
        throw protocol::ProtocolError(
            protocol::Code::InvalidField,
            std::string("spec.") + field +
                ": this daemon runs jobs with mpirun on its own machine (backend local-mpirun) "
                "and has no scheduler: start it with --backend slurm on a Slurm login node to "
                "use --nodes, --time, --partition, --account, --qos, --mem-per-cpu, --continue "
                "or --sbatch",
            std::string("spec.") + field);
    }

private:
    std::vector<std::string> shepherd_;
    std::string boot_;
};

} // namespace

std::unique_ptr<Backend> make_local_backend(std::vector<std::string> shepherd) {
    return std::make_unique<LocalMpirunBackend>(std::move(shepherd));
}

} // namespace dlsm::server
