#pragma once
// A real, throw-away Slurm cluster on this one machine for tests (library dlsm_test_slurm):
// one munged with its own key and socket, one slurmctld and two slurmd pretending to be nodes
// n1 and n2 of the same host ("multiple slurmd", told apart by their ports), all as root in the
// foreground under one folder, no systemd, no cgroups, no accounting. Measured facts:
// the top comment of tests/slurm/test_slurm_fixture.cpp.
//
// Every daemon runs in its own session; the fixture keeps their pids and stops exactly those
// (and the job processes Slurm left behind under its folder), never by name. Ports are chosen
// free at run time, so fixtures in parallel ctest runs never meet. Needs root and the Debian
// packages slurm-wlm and munge (scripts/install-deps.sh test); without them the constructor
// throws saying so.

#include <sys/types.h>

#include <chrono>
#include <filesystem>
#include <string>
#include <vector>

#include "ports.hpp"

namespace dlsm::test {

class SlurmCluster {
public:
    struct Options {
        int cpus_per_node = 2;         // CPUs= of n1 and n2 (config_overrides: may exceed the host)
        int real_memory_mb = 4000;     // RealMemory= of each node, so --mem-per-cpu can be met
        std::vector<std::string> conf; // extra slurm.conf lines, appended last
        std::chrono::seconds start_timeout{30}; // bring-up bound (both nodes idle)
    };

    // Starts munged, slurmctld -D and slurmd -D -N n1 / -N n2 under `dir` (created if missing;
    // its permissions become 0755, which munged demands of its socket's folders); returns once
    // `sinfo` shows both nodes idle. Throws std::runtime_error naming the part that failed,
    // with the tail of its log; whatever was started by then is stopped again.
    explicit SlurmCluster(const std::filesystem::path& dir, int cpus_per_node = 2);
    SlurmCluster(const std::filesystem::path& dir, const Options& options);
    // Cancels every job, waits (bounded, ~20 s) until none is pending, running or completing,
    // stops the daemons it started by pid (SIGTERM, SIGKILL after 10 s), reaps them, then
    // SIGKILLs what Slurm left of its jobs (processes_under(dir), not descendants of this
    // process). Never throws. Should the process die without it, a watchdog child does the
    // same roughly (scancel, then SIGKILL to the daemons).
    ~SlurmCluster();
    SlurmCluster(const SlurmCluster&) = delete;
    SlurmCluster& operator=(const SlurmCluster&) = delete;

    // The environment a client command, and a daemon that runs sbatch/squeue, needs: SLURM_CONF,
    // and OMPI_MCA_btl=self,tcp (sbatch hands the submitter's environment to the job; both fake
    // nodes are one host, so Open MPI's shared-memory transport would collide across them).
    std::vector<std::string> env() const;
    const std::filesystem::path& conf() const { return conf_; }
    const std::filesystem::path& dir() const { return dir_; }
    std::string cluster_name() const { return "dlsmtest"; }
    // The default partition ("debug": n1 and n2). A second one, "small", holds n1 only.
    std::string partition() const { return "debug"; }
    std::vector<std::string> nodes() const { return {"n1", "n2"}; }
    int cpus_per_node() const { return options_.cpus_per_node; }

    struct Result {
        int status = -1;        // exit status (128 + signal when killed), -1 when not waited
        std::string output;     // stdout and stderr together, trailing newline removed
        bool timed_out = false; // killed at the timeout
    };
    // Runs a client command (sbatch, squeue, scontrol, sinfo, scancel, srun; found on PATH) with
    // env(), never through a shell. Throws std::runtime_error only when it cannot be started.
    // Note: while slurmctld is down every client command takes ~9 s to fail (rc 1).
    Result run(const std::vector<std::string>& argv,
               std::chrono::seconds timeout = std::chrono::seconds(30)) const;

    // SIGTERM to slurmctld, returns once it has exited (it saves its state first: ~1.5 s).
    void stop_controller();
    // Starts slurmctld again on the same state folder (jobs survive); returns once it answers
    // `scontrol ping`. The nodes show "unk" for a moment after, jobs are accepted meanwhile.
    void start_controller();
    bool controller_running() const { return ctld_ > 0; }

    // The daemons' log files (slurmctld.log, slurmd-n1.log, slurmd-n2.log, munged.log, *.out for
    // their stdout/stderr) and jobcomp.txt (one line per finished job).
    std::filesystem::path log_dir() const { return dir_ / "log"; }
    // The pids of the daemons running now (munged, slurmctld, slurmd n1, n2).
    std::vector<pid_t> daemon_pids() const;

    // Live (not zombie) processes other than the caller that belong to a Slurm fixture in
    // `dir`: any whose executable, working folder or an open file lies under `dir`, or whose
    // environment names its slurm.conf in SLURM_CONF (job processes; slurmstepd has its log
    // open). Usable after the fixture is gone, to check its teardown.
    static std::vector<pid_t> processes_under(const std::filesystem::path& dir);

private:
    void start();
    void stop_all() noexcept;
    void start_watchdog();
    void tell_watchdog(const std::string& line) noexcept;
    pid_t start_daemon(const std::string& name, const std::vector<std::string>& argv);
    void stop_daemon(pid_t& pid, std::chrono::milliseconds grace) noexcept;
    void check_alive(pid_t pid, const std::string& name) const;
    [[noreturn]] void fail(const std::string& what, const std::string& log_name) const;
    std::string log_tail(const std::string& log_name) const;

    std::filesystem::path dir_, conf_;
    Options options_;
    pid_t munged_ = -1, ctld_ = -1, slurmd1_ = -1, slurmd2_ = -1;
    // A /bin/sh child told every daemon pid through its stdin; when that pipe closes without
    // "quit" (this process killed, e.g. by ctest's timeout), it cancels the jobs and SIGKILLs
    // the daemons, so that no Slurm outlives a killed test.
    pid_t watchdog_ = -1;
    int watchdog_fd_ = -1;
};

} // namespace dlsm::test
