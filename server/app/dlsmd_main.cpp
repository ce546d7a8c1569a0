// dlsmd: the dlsm job daemon (docs/PROTOCOL.md).
//   dlsmd [--foreground] [--state-dir DIR] [--endpoint EP] [--max-jobs N] [--max-cores N]
//         [--retention 7d] [--quota 50G] [--min-free 256M] [--cancel-grace 20s]
//         [--max-user-jobs 1000] [--max-user-queued 100]
//         [--max-unread-per-connection 72M] [--max-unread-per-user 256M]
//         [--solver PATH] [--mpirun PATH] [--mpirun-arg ARG]... [--log-level info]
// Without --foreground it detaches (own session, logs in STATE_DIR/dlsmd.log) and returns once
// it listens, printing the endpoint; exit status 0 when it is serving, 3 when another dlsmd
// already serves the state folder, 1 on any other failure.
// Subcommands for the client over SSH and for the administrator:
//   dlsmd info [--state-dir DIR]              JSON: {running, endpoint, public_key, state_dir, pid}
//   dlsmd authorize [--state-dir DIR] -- USER KEY  adds a client's CURVE key to authorized_clients
// Hidden subcommands used by the daemon itself:
//   dlsmd shepherd --attempt-dir D --lock-fd N -- ARGV...   (launcher.hpp)
//   dlsmd validate-model DIR                                 (load_model; JSON on stdout)
#include <fcntl.h>
#include <malloc.h>
#include <pwd.h>
#include <sched.h>
#include <signal.h>
#include <unistd.h>

#include <sys/file.h>

#include <cctype>
#include <cstdio>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/spdlog.h>

#include "auth.hpp"
#include "dlsm/base/error.hpp"
#include "dlsm/base/paths.hpp"
#include "dlsm/model/model_data.hpp"
#include "dlsm/physics/preflight.hpp"
#include "dlsm/protocol/curve_keys.hpp"
#include "dlsm/protocol/endpoint.hpp"
#include "launcher.hpp"
#include "posix_util.hpp"
#include "server.hpp"
#include "slurm_backend.hpp"

namespace fs = std::filesystem;
using namespace dlsm::server;
using dlsm::protocol::default_state_dir;

namespace {

constexpr int kExitAlreadyRunning = 3;

// "90", "90s", "15m", "12h", "7d" → seconds.
CLI::Validator duration_validator() {
    return CLI::Validator(
        [](std::string& in) -> std::string {
            if (in.empty())
                return "empty duration";
            std::size_t used = 0;
            double v = 0;
            try {
                v = std::stod(in, &used);
            } catch (...) {
                return "\"" + in + "\" is not a duration like 90s, 15m, 12h, 7d";
            }
            const std::string unit = in.substr(used);
            const double scale = unit.empty() || unit == "s" ? 1
                                 : unit == "m"               ? 60
                                 : unit == "h"               ? 3600
                                 : unit == "d"               ? 86400
                                                             : -1;
            if (scale < 0 || v < 0)
                return "\"" + in + "\" is not a duration like 90s, 15m, 12h, 7d";
            in = std::to_string(v * scale);
            return {};
        },
        "DURATION");
}

// "1024", "64K", "256M", "50G", "2T" → bytes.
CLI::Validator size_validator() {
    return CLI::Validator(
        [](std::string& in) -> std::string {
            std::size_t used = 0;
            double v = 0;
            try {
                v = std::stod(in, &used);
            } catch (...) {
                return "\"" + in + "\" is not a size like 512M or 50G";
            }
            std::string unit = in.substr(used);
            for (auto& c : unit)
                c = char(std::toupper(static_cast<unsigned char>(c)));
            if (!unit.empty() && unit.back() == 'B')
                unit.pop_back();
            const double scale = unit.empty()  ? 1
                                 : unit == "K" ? 1024.0
                                 : unit == "M" ? 1048576.0
                                 : unit == "G" ? 1073741824.0
                                 : unit == "T" ? 1099511627776.0
                                               : -1;
            if (scale < 0 || v < 0)
                return "\"" + in + "\" is not a size like 512M or 50G";
            in = std::to_string(static_cast<long long>(v * scale));
            return {};
        },
        "SIZE");
}

std::string local_user() {
    if (const passwd* pw = ::getpwuid(::geteuid()); pw && pw->pw_name)
        return pw->pw_name;
    return "uid" + std::to_string(::geteuid());
}

int this_machines_cores() {
    cpu_set_t set;
    if (::sched_getaffinity(0, sizeof set, &set) == 0)
        return CPU_COUNT(&set);
    return int(std::max(1u, std::thread::hardware_concurrency()));
}

// dlsm-solve next to dlsmd (installed layout), else ../solver/dlsm-solve (the build tree:
// build/server/dlsmd, build/solver/dlsm-solve), else PATH.
fs::path find_solver() {
    if (auto p = dlsm::find_companion("dlsm-solve", "solver"))
        return *p;
    throw dlsm::Error(
        dlsm::ErrorCode::InvalidConfig,
        "cannot find dlsm-solve (next to dlsmd, in ../solver/ or in PATH): give --solver PATH");
}

// One JSON line {valid, code?, message?} for the model folder `dir`; the status 0, 2 or 1. The
// checks of `dlsm validate`: load_model, then the solver's set-up (physics::preflight: the
// stable time step against solver.dt, the number of steps, ...), so that a job accepted here
// is not refused by dlsm-solve after mpirun has started.
int validate_one(const fs::path& dir) {
    try {
        const dlsm::Model model = dlsm::load_model(dir);
        dlsm::physics::preflight(model.config, model.data);
        std::cout << nlohmann::json{{"valid", true}}.dump() << std::endl;
        return 0;
    } catch (const dlsm::Error& e) {
        std::string what = e.what();
        // The message names files relative to the model, not the daemon's folders.
        const std::string prefix = dir.string() + "/";
        for (std::size_t at; (at = what.find(prefix)) != std::string::npos;)
            what.erase(at, prefix.size());
        std::cout << nlohmann::json{{"valid", false},
                                    {"code", dlsm::to_string(e.code())},
                                    {"message", what}}
                         .dump()
                  << std::endl;
        return 2;
    } catch (const std::exception& e) {
        std::cout
            << nlohmann::json{{"valid", false}, {"code", "internal"}, {"message", e.what()}}.dump()
            << std::endl;
        return 1;
    }
}

// `validate-model DIR`, or `validate-model --serve`: one folder per stdin line (validator.hpp).
int validate_model_main(const std::string& dir, bool serve) {
    if (!serve)
        return validate_one(dir);
    std::string line;
    while (std::getline(std::cin, line))
        validate_one(line);
    return 0;
}

// Detaches: the parent returns when the child reports "ready" (or a failure) on a pipe.
// Must run before any thread exists.
int detach(int& report_fd, const fs::path& log_file) {
    int fds[2];
    if (::pipe2(fds, O_CLOEXEC) != 0) {
        std::perror("dlsmd: pipe");
        return 1;
    }
    const pid_t pid = ::fork();
    if (pid < 0) {
        std::perror("dlsmd: fork");
        return 1;
    }
    if (pid > 0) {
        ::close(fds[1]);
        std::string msg;
        char buf[4096];
        ssize_t n;
        while ((n = ::read(fds[0], buf, sizeof buf)) > 0)
            msg.append(buf, std::size_t(n));
        if (msg.rfind("ready ", 0) == 0) {
            std::cout << "dlsmd: listening on " << msg.substr(6) << std::endl;
            return 0;
        }
        if (msg.rfind("running ", 0) == 0) {
            std::cerr << "dlsmd: " << msg.substr(8) << std::endl;
            return kExitAlreadyRunning;
        }
        std::cerr << "dlsmd: "
                  << (msg.empty() ? "the daemon exited during start-up; see " + log_file.string()
                                  : msg.substr(msg.find(' ') + 1))
                  << std::endl;
        return 1;
    }
    ::close(fds[0]);
    ::setsid();
    const int null = ::open("/dev/null", O_RDWR | O_CLOEXEC);
    const int log = ::open(log_file.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0600);
    ::dup2(null, 0);
    ::dup2(log >= 0 ? log : null, 1);
    ::dup2(log >= 0 ? log : null, 2);
    report_fd = fds[1];
    return -1; // continue as the daemon
}

// `dlsmd info`: is a daemon serving DIR, where, and with which CURVE key (the client asks this
// over SSH, and pins the key).
int info_main(const fs::path& dir) {
    nlohmann::json out{{"state_dir", dir.string()}, {"running", false}, {"user", local_user()}};
    const fs::path lock = dir / "dlsmd.lock";
    const int fd = ::open(lock.c_str(), O_RDONLY | O_CLOEXEC | O_NOFOLLOW);
    if (fd >= 0) {
        out["running"] = ::flock(fd, LOCK_SH | LOCK_NB) != 0;
        ::close(fd);
        const auto text = read_file_if_exists(lock).value_or("");
        const auto j = nlohmann::json::parse(text, nullptr, false);
        if (out["running"] == true && j.is_object())
            out["pid"] = j.value("pid", 0);
    }
    if (out["running"] == true) {
        std::istringstream in(read_file_if_exists(dir / "endpoint").value_or(""));
        std::string line;
        if (std::getline(in, line))
            out["endpoint"] = line;
        while (std::getline(in, line)) {
            if (line.rfind("curve ", 0) == 0)
                out["public_key"] = line.substr(6);
        }
        // Written by the daemon at start: {backend, scheduler?: {cluster, partitions}}.
        const auto b = nlohmann::json::parse(read_file_if_exists(dir / "backend.json").value_or(""),
                                             nullptr, false);
        if (b.is_object()) {
            for (const char* k : {"backend", "scheduler"}) {
                if (b.contains(k))
                    out[k] = b[k];
            }
        }
    }
    std::cout << out.dump() << std::endl;
    return 0;
}

int authorize_main(const fs::path& dir, const std::string& user, const std::string& key) {
    if (!is_user_name(user)) {
        std::cerr << "dlsmd: error: user \"" << user << "\": must be 1 … 64 of A-Z a-z 0-9 . _ @ -"
                  << std::endl;
        return 2;
    }
    if (!dlsm::is_z85_key(key)) {
        std::cerr << "dlsmd: error: key \"" << key
                  << "\": not a CURVE public key (40 Z85 characters)" << std::endl;
        return 2;
    }
    make_private_dir(dir);
    for (const auto& e : dlsm::load_key_list(dir / "authorized_clients")) {
        if (e.key != key)
            continue;
        if (e.name == user) {
            std::cout << "dlsmd: " << key << " already acts as " << user << std::endl;
            return 0;
        }
        std::cerr << "dlsmd: error: key " << key << " already acts as " << e.name << ", not "
                  << user << std::endl;
        return 2;
    }
    dlsm::append_key_list(dir / "authorized_clients", {key, user});
    std::cout << "dlsmd: " << (dir / "authorized_clients").string() << ": " << key << " acts as "
              << user << std::endl;
    return 0;
}

void report(int fd, const std::string& msg) {
    if (fd < 0)
        return;
    [[maybe_unused]] ssize_t n = ::write(fd, msg.data(), msg.size());
    ::close(fd);
}

// The daemon's own options as given; complete_config() turns them into the ServerConfig.
struct DaemonOptions {
    bool foreground = false;
    std::string state_dir, solver, mpirun, log_level = "info";
    double retention = 7 * 86400, grace = 20, upload_timeout = 3600, validate_timeout = 30;
    long long quota = 0, min_free = 256ll << 20;
    long long unread_conn = 0, unread_user = 0; // default: ServerConfig's
    std::string backend = "local";
    double slurm_poll = 15, slurm_warn = 120;
    std::vector<std::string> sbatch_allow;
    bool max_jobs_given = false, max_cores_given = false;
};

// The subcommands and their arguments (info, authorize; the hidden shepherd, validate-model).
struct Subcommands {
    CLI::App* info = nullptr;
    std::string info_dir;
    CLI::App* auth = nullptr;
    std::string auth_dir, auth_user, auth_key;
    CLI::App* shep = nullptr;
    std::string attempt_dir;
    int lock_fd = -1;
    std::vector<std::string> shep_argv;
    CLI::App* val = nullptr;
    std::string model_dir;
    bool serve = false;
};

void add_daemon_options(CLI::App& app, ServerConfig& cfg, DaemonOptions& o) {
    o.unread_conn = cfg.max_unread_connection_bytes;
    o.unread_user = cfg.max_unread_user_bytes;
    app.add_flag("--foreground", o.foreground,
                 "stay in the foreground, log to stderr (tests, systemd)");
    app.add_option(
        "--state-dir", o.state_dir,
        "state folder (default $DLSM_STATE_DIR, $XDG_STATE_HOME/dlsm or ~/.local/state/dlsm)");
    app.add_option(
        "--endpoint", cfg.endpoint,
        "ZeroMQ endpoint (default ipc://STATE_DIR/dlsmd.sock; tcp://127.0.0.1:* picks a port)");
    app.add_option("--max-jobs", cfg.max_jobs, "jobs running at once")
        ->check(CLI::Range(1, 100000));
    app.add_option("--max-cores", cfg.max_cores,
                   "cores (ranks x threads) of all running jobs (default: this machine's)")
        ->check(CLI::Range(1, 1 << 24));
    app.add_option("--retention", o.retention,
                   "finished jobs are deleted this long after they end (e.g. 7d)")
        ->transform(duration_validator());
    app.add_option("--quota", o.quota, "upload quota per user (e.g. 50G; 0: none)")
        ->transform(size_validator());
    app.add_option("--max-user-jobs", cfg.max_user_jobs,
                   "jobs a user may hold in any state, until closed or deleted by --retention "
                   "(default 1000)")
        ->check(CLI::Range(1, 1000000));
    app.add_option("--max-user-queued", cfg.max_user_queued,
                   "jobs of a user that may wait, uploading or queued (default 100)")
        ->check(CLI::Range(1, 1000000));
    // At least one largest chunk and its header fit; below 72M a client with a large --window
    // may be refused.
    const auto at_least_a_chunk = CLI::Validator(
        [](std::string& in) -> std::string {
            return std::stoll(in) >= (1ll << 20) + 4096 ? std::string()
                                                        : "must be at least 1M + 4K (one chunk)";
        },
        "");
    app.add_option("--max-unread-per-connection", o.unread_conn,
                   "replies a connection has not read that the daemon holds for it (default 72M; "
                   "more: busy)")
        ->transform(size_validator())
        ->check(at_least_a_chunk);
    app.add_option("--max-unread-per-user", o.unread_user,
                   "replies all connections of a user have not read (default 256M; more: busy)")
        ->transform(size_validator())
        ->check(at_least_a_chunk);
    app.add_option("--min-free", o.min_free, "free disk space an upload must leave (e.g. 1G)")
        ->transform(size_validator());
    app.add_option("--cancel-grace", o.grace, "time between SIGTERM and SIGKILL of a cancelled job")
        ->transform(duration_validator());
    app.add_option("--upload-timeout", o.upload_timeout,
                   "an upload without data this long is abandoned")
        ->transform(duration_validator());
    app.add_option(
           "--validate-timeout", o.validate_timeout,
           "time the check of an uploaded model may take, plus 0.25 s per MiB of it (at most 1 h)")
        ->transform(duration_validator());
    app.add_option("--solver", o.solver,
                   "dlsm-solve (default: next to dlsmd, ../solver/dlsm-solve, PATH)");
    app.add_option("--mpirun", o.mpirun, "mpirun (default: PATH)");
    app.add_option("--mpirun-arg", cfg.mpirun_args,
                   "extra mpirun argument (repeatable; the administrator's, never a user's)");
    app.add_option("--log-level", o.log_level, "trace, debug, info, warn, error")
        ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error"}));

    app.add_option("--backend", o.backend,
                   "where jobs run: local (mpirun on this machine, the default) or slurm (each "
                   "attempt a Slurm batch job: sbatch, squeue, scancel on PATH; the state folder "
                   "on a file system the compute nodes share)")
        ->check(CLI::IsMember({"local", "local-mpirun", "slurm"}));
    app.add_option("--slurm-poll", o.slurm_poll,
                   "slurm: one squeue for all jobs this often (default 15s; 1 s right after a "
                   "change)")
        ->transform(duration_validator());
    app.add_option("--slurm-warn", o.slurm_warn,
                   "slurm: SIGTERM to the ranks this long before the wall time, so that they "
                   "checkpoint (sbatch --signal; default 2m)")
        ->transform(duration_validator());
    app.add_option("--sbatch-allow", o.sbatch_allow,
                   "slurm: an sbatch long option users may give (`dlsm submit --sbatch "
                   "NAME=VALUE`), e.g. constraint, gres, exclusive (repeatable)");
    app.add_option("--srun-arg", cfg.slurm.srun_args,
                   "slurm: extra srun argument before the solver (repeatable; the "
                   "administrator's)");
    app.set_config("--config", "",
                   "read these options from a file (TOML or INI: `backend = \"slurm\"`, "
                   "`sbatch-allow = [\"constraint\"]`); the command line wins");
    app.add_flag("--allow-plaintext", cfg.allow_plaintext,
                 "no CURVE on a tcp:// endpoint (refused unless the address is loopback: every "
                 "local user can connect)");
}

void add_subcommands(CLI::App& app, Subcommands& s) {
    s.info = app.add_subcommand(
        "info", "print whether a dlsmd serves the state folder, its endpoint and CURVE key (JSON)");
    s.info->add_option("--state-dir", s.info_dir, "state folder (default as for the daemon)");
    s.auth = app.add_subcommand("authorize", "allow a client's CURVE public key, acting as USER");
    s.auth->add_option("--state-dir", s.auth_dir, "state folder (default as for the daemon)");
    s.auth->add_option("user", s.auth_user, "the user the key acts as (owner of its jobs)")
        ->required();
    s.auth->add_option("key", s.auth_key, "the client's public key (`dlsm keys show`)")->required();
    s.shep = app.add_subcommand("shepherd", "")->group(""); // hidden
    s.shep->add_option("--attempt-dir", s.attempt_dir)->required();
    s.shep->add_option("--lock-fd", s.lock_fd);
    s.shep->add_option("command", s.shep_argv)->required();
    s.shep->positionals_at_end();
    s.val = app.add_subcommand("validate-model", "")->group(""); // hidden
    s.val->add_option("dir", s.model_dir);
    s.val->add_flag("--serve", s.serve);
}

// The exit status of the subcommand given, or nullopt when none was (the daemon itself).
std::optional<int> run_subcommand(const Subcommands& s) {
    if (*s.shep)
        return shepherd_main(s.attempt_dir, s.lock_fd, s.shep_argv);
    if (*s.val)
        return validate_model_main(s.model_dir, s.serve);
    try {
        if (*s.info)
            return info_main(
                fs::absolute(s.info_dir.empty() ? default_state_dir() : fs::path(s.info_dir)));
        if (*s.auth)
            return authorize_main(
                fs::absolute(s.auth_dir.empty() ? default_state_dir() : fs::path(s.auth_dir)),
                s.auth_user, s.auth_key);
    } catch (const std::exception& e) {
        std::cerr << "dlsmd: error: " << e.what() << std::endl;
        return 1;
    }
    return std::nullopt;
}

// The rest of the ServerConfig from the options: the state folder (made, private), limits in
// the config's units, this executable, the shepherd, the user, the cores, dlsm-solve and
// mpirun. Throws on a missing program or an unusable state folder.
void complete_config(const DaemonOptions& o, ServerConfig& cfg) {
    cfg.state_dir = o.state_dir.empty() ? default_state_dir() : fs::path(o.state_dir);
    cfg.state_dir = fs::absolute(cfg.state_dir);
    make_private_dir(cfg.state_dir);
    cfg.retention_s = std::int64_t(o.retention);
    cfg.cancel_grace_s = o.grace;
    cfg.upload_timeout_s = std::int64_t(o.upload_timeout);
    cfg.validate_timeout_ms = std::max<std::int64_t>(std::int64_t(o.validate_timeout * 1000), 1);
    cfg.quota_bytes = o.quota;
    cfg.min_free_bytes = o.min_free;
    cfg.max_unread_connection_bytes = o.unread_conn;
    cfg.max_unread_user_bytes = o.unread_user;
    cfg.self_exe = dlsm::self_executable();
    // The small dlsm-shepherd next to dlsmd starts fastest; else `dlsmd shepherd`.
    if (const fs::path s = cfg.self_exe.parent_path() / "dlsm-shepherd";
        ::access(s.c_str(), X_OK) == 0) {
        cfg.shepherd = {s.string()};
    } else {
        cfg.shepherd = {cfg.self_exe.string(), "shepherd"};
    }
    cfg.user = local_user();
    cfg.backend = o.backend == "slurm" ? "slurm" : "local-mpirun";
    if (cfg.backend == "slurm") {
        // Slurm queues and places the jobs: the daemon hands them all on (its own limits are
        // for a single machine), unless the administrator set them.
        if (!o.max_jobs_given)
            cfg.max_jobs = 100000;
        if (!o.max_cores_given)
            cfg.max_cores = 1 << 24;
        cfg.slurm.poll_s = std::max(o.slurm_poll, 0.1);
        cfg.slurm.fast_poll_s = std::min(cfg.slurm.poll_s, 1.0);
        cfg.slurm.warn_s = int(std::clamp(o.slurm_warn, 1.0, 65535.0));
        cfg.slurm.allowed_options = {o.sbatch_allow.begin(), o.sbatch_allow.end()};
        cfg.slurm.work_dir = cfg.state_dir / "slurm";
        check_allowed_options(cfg.slurm.allowed_options);
    }
    if (cfg.max_cores <= 0)
        cfg.max_cores = this_machines_cores();
    cfg.solver = o.solver.empty() ? find_solver() : fs::absolute(o.solver);
    const auto mp = dlsm::find_in_path(o.mpirun.empty() ? "mpirun" : o.mpirun);
    if (mp) {
        cfg.mpirun = fs::absolute(*mp);
    } else if (cfg.backend == "slurm") {
        cfg.mpirun = "mpirun"; // not used: srun starts the ranks
    } else {
        throw dlsm::Error(dlsm::ErrorCode::InvalidConfig,
                          "cannot find mpirun in PATH: give --mpirun PATH");
    }
}

// Logging to stderr (the log file once detached) and the allocator's settings for chunks.
void start_logging(const std::string& level) {
    spdlog::set_default_logger(spdlog::stderr_logger_mt("dlsmd"));
    spdlog::set_pattern("[%Y-%m-%d %H:%M:%S.%e] [%l] %v");
    spdlog::set_level(spdlog::level::from_str(level));
    spdlog::flush_on(spdlog::level::info);
    // Chunks are 1 MiB buffers, several in flight, freed by ZeroMQ's I/O thread: keep them in
    // the heap (no mmap/munmap and page faults per chunk) and keep up to 16 MiB of it.
    ::mallopt(M_MMAP_THRESHOLD, 4 << 20);
    ::mallopt(M_TRIM_THRESHOLD, 16 << 20);
}

// Runs the server until it stops; its readiness, or why it did not start, goes to stdout or
// stderr (foreground) and to the parent waiting on `report_fd` (detached).
int serve(ServerConfig& cfg, bool foreground, int report_fd) {
    cfg.on_ready = [&](const std::string& endpoint) {
        if (foreground)
            std::cout << "dlsmd: listening on " << endpoint << std::endl;
        report(report_fd, "ready " + endpoint);
        report_fd = -1;
    };
    try {
        return run_server(cfg);
    } catch (const AlreadyRunning& e) {
        if (foreground)
            std::cerr << "dlsmd: " << e.message << std::endl;
        report(report_fd, "running " + e.message);
        return kExitAlreadyRunning;
    } catch (const std::exception& e) {
        spdlog::critical("{}", e.what());
        if (foreground)
            std::cerr << "dlsmd: error: " << e.what() << std::endl;
        report(report_fd, std::string("error ") + e.what());
        return 1;
    }
}

} // namespace

int main(int argc, char** argv) try {
    CLI::App app{
        "dlsmd: the dlsm job daemon (accepts jobs over ZeroMQ, runs dlsm-solve under mpirun, "
        "streams results back)"};
    app.set_version_flag("--version", DLSM_VERSION);
    ServerConfig cfg;
    DaemonOptions options;
    Subcommands sub;
    add_daemon_options(app, cfg, options);
    add_subcommands(app, sub);
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        return app.exit(e) == 0 ? 0 : 2;
    }
    if (const std::optional<int> rc = run_subcommand(sub))
        return *rc;
    options.max_jobs_given = app.count("--max-jobs") > 0;
    options.max_cores_given = app.count("--max-cores") > 0;

    try {
        complete_config(options, cfg);
    } catch (const std::exception& e) {
        std::cerr << "dlsmd: error: " << e.what() << std::endl;
        return 1;
    }
    int report_fd = -1;
    if (!options.foreground) {
        const int rc = detach(report_fd, cfg.state_dir / "dlsmd.log");
        if (rc >= 0)
            return rc;
    }
    start_logging(options.log_level);
    return serve(cfg, options.foreground, report_fd);
} catch (const std::exception& e) { // an error outside every handler: a message, not abort()
    std::cerr << "dlsmd: error: " << e.what() << std::endl;
    return 1;
} catch (...) {
    std::cerr << "dlsmd: error: unknown exception" << std::endl;
    return 1;
}
