#pragma once
// How an attempt of a job is started, observed and stopped. The server talks to a Backend only;
// LocalMpirunBackend (local_backend.cpp) runs mpirun on this machine under a shepherd;
// SlurmBackend (slurm_backend.cpp) hands the attempt to Slurm with sbatch and watches it with
// one squeue per poll interval for all attempts together.
//
// Every fact about an attempt lives in its attempt folder (JobStore::attempt_dir), so that a
// restarted daemon observes an attempt exactly as the one that started it did. The local
// backend's files there:
//   shepherd.lock   flock held by the shepherd for its whole life (taken by the daemon before
//                   the shepherd starts and handed to it): "lock free and no shepherd.json"
//                   proves that the attempt never started, so launching it cannot run it twice
//   shepherd.json   {pid, start_ticks, sid, boot_id, mpirun_pid, mpirun_pgid, state}, written
//                   before mpirun is started and again once it runs
//   exit.json       {exit_code | signal, finished, leftovers_killed}, written once every
//                   process of the session is gone
// All three are written atomically (temp name, fsync, rename).

#include <sys/types.h>

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "dlsm/protocol/protocol_job.hpp"

namespace dlsm::server {

struct LaunchSpec {
    std::string job_id;
    int attempt = 1;
    protocol::JobSpec spec;            // ranks, threads, the scheduler's part
    std::vector<std::string> argv;     // the solver command under mpirun (protocol::solver_argv)
    std::vector<std::string> solver;   // the same without mpirun and its options: SOLVER ARGS…
    std::vector<std::string> env;      // "NAME=value" added to the daemon's environment
    std::filesystem::path attempt_dir; // created by the caller
    std::filesystem::path work_dir;    // the current folder of mpirun
    std::filesystem::path stdout_path, stderr_path;
};

struct ShepherdInfo {
    pid_t pid = 0;
    std::uint64_t start_ticks = 0;
    pid_t sid = 0;
    std::string boot_id;
    pid_t mpirun_pid = 0; // 0 while mpirun is not started yet
    pid_t mpirun_pgid = 0;
};

struct ExitInfo {
    std::optional<int> exit_code; // mpirun exited with this status
    std::optional<int> signal;    // … or was killed by this signal
    std::string finished;         // UTC ISO-8601
    std::string message;          // e.g. "cannot execute mpirun: …"
    int leftovers_killed = 0;     // processes of the session still alive after mpirun, killed
};

struct Observation {
    enum class Kind {
        NotStarted, // no shepherd ever ran for this attempt: launching it is safe
        Starting,   // a shepherd runs but has not started mpirun yet
        Running,    // mpirun runs (info valid)
        Exited,     // the attempt is over (exit valid)
        Lost,       // the shepherd died without recording an exit (message says what is known)
    };
    Kind kind = Kind::NotStarted;
    ShepherdInfo info;
    ExitInfo exit;
    std::string message;
    std::string handle; // what runs the attempt, for people: "shepherd pid 12", "Slurm job 34"
    // The scheduler's view (batch backends; all "" when unknown or local). The backend bounds
    // each field to its kMaxBatch* (job_store.hpp: saved in job.json, whose reader checks them).
    struct Batch {
        std::string id;     // the scheduler's job id
        std::string state;  // its state word, e.g. PENDING, RUNNING, TIMEOUT
        std::string reason; // why it waits or ended, e.g. Resources, Priority ("" for None)
        std::string nodes;  // the nodes it runs on, e.g. n[1-2]
        bool operator==(const Batch&) const = default;
    } batch;
    // The attempt was stopped at its wall time (or preempted): a continuation may follow.
    bool stopped_at_limit = false;
};

class Backend {
public:
    virtual ~Backend() = default;
    virtual const char* name() const = 0;
    // Starts the attempt and returns once its shepherd exists (it keeps running if the daemon
    // exits). Throws dlsm::Error when it cannot be started (nothing runs then).
    virtual void launch(const LaunchSpec& spec) = 0;
    // What the attempt folder says now. Cheap (a few stat calls): called on every tick.
    virtual Observation observe(const std::filesystem::path& attempt_dir) = 0;
    // Polite stop: SIGTERM to the ranks (they checkpoint and exit; mpirun follows). Called
    // again while the attempt is cancelling, so ranks started late get it too. No-op when
    // nothing runs.
    virtual void terminate(const std::filesystem::path& attempt_dir) = 0;
    // Hard stop: SIGKILL to every process of the attempt's session except the shepherd (which
    // then records the exit). Returns the number of processes signalled.
    virtual int kill_all(const std::filesystem::path& attempt_dir) = 0;
    // Pids of the attempt's live processes on this machine (shepherd excluded).
    virtual std::vector<pid_t> processes(const std::filesystem::path& attempt_dir) = 0;

    // Refuses (protocol::ProtocolError InvalidField, naming the field and value) a job this
    // backend cannot run as asked (e.g. scheduler options on the local backend).
    virtual void check_spec(const protocol::JobSpec& spec) const = 0;
    // Called on every turn of the daemon's loop: the backend's own asynchronous work (a batched
    // poll of the scheduler, commands finishing). True when observations may have changed.
    virtual bool tick(std::int64_t /*now_ms*/) { return false; }
    // A child of the daemon was reaped (waitpid(-1) in the loop): true when it was the backend's.
    virtual bool reaped(pid_t /*pid*/, int /*wait_status*/) { return false; }
    // The latest time (unix ms) the loop should next call tick(); 0: no wish.
    virtual std::int64_t next_tick_ms() const { return 0; }
    // {"backend": name(), …}: what `dlsm server status` and `dlsmd info` show (for Slurm the
    // cluster and its partitions).
    virtual nlohmann::json describe() const { return {{"backend", name()}}; }
};

// `shepherd` is the shepherd's command before its options: {".../dlsm-shepherd"}, or
// {".../dlsmd", "shepherd"}.
std::unique_ptr<Backend> make_local_backend(std::vector<std::string> shepherd);

struct SlurmConfig;
// The Slurm backend (slurm_backend.hpp). Throws dlsm::Error when sbatch/squeue are missing.
std::unique_ptr<Backend> make_slurm_backend(const SlurmConfig& config);

// The shepherd's main (shepherd.cpp): `dlsm-shepherd --attempt-dir D --lock-fd N -- ARGV…`,
// also the hidden `dlsmd shepherd …` subcommand. Returns its exit status.
int shepherd_main(const std::filesystem::path& attempt_dir, int lock_fd,
                  const std::vector<std::string>& argv);

// Reads shepherd.json / exit.json of an attempt folder (nullopt when absent or unreadable).
std::optional<ShepherdInfo> read_shepherd_info(const std::filesystem::path& attempt_dir);
std::optional<ExitInfo> read_exit_info(const std::filesystem::path& attempt_dir);

} // namespace dlsm::server
