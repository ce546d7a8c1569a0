#pragma once
// SlurmBackend (slurm_backend.cpp): every attempt is one Slurm batch job. The daemon writes a
// batch script into the attempt folder, submits it with `sbatch --parsable` (argv only, never a
// shell), and observes all its jobs together with one `squeue --me` per poll interval. The
// commands run asynchronously: the daemon's loop never waits for Slurm.
//
// Files of an attempt folder (the job folder is on the file system the compute nodes share):
//   job.sbatch     the batch script: `srun --mpi=pmix SOLVER …`, then exit.json, exit $rc
//   sbatch.json    {argv}: the exact sbatch command
//   submit.json    {job_name, intent, intent_ms}: written (fsynced) before sbatch starts, so
//                  that a restarted daemon knows a submission may have reached Slurm
//   sbatch.pid     {pid, start_ticks} of the sbatch child, sbatch.out / sbatch.err its output
//   slurm.json     {job_id, submitted, submitted_ms}: the Slurm job id, once known (from
//                  sbatch's reply, or reconciled from squeue by the job name dlsm-<job>-<n>)
//   submit_failed.json {message}: sbatch refused the job (e.g. an unknown partition)
//   started.json   {slurm_job_id, nodes, node_id, started}: written by the script on start
//   exit.json      {exit_code, finished, slurm_job_id}: written by the script when srun ends
//
// The daemon (and only it) runs sbatch, squeue, scancel, sinfo and scontrol from PATH (or the
// paths configured); every value comes from the validated job spec or the administrator.

#include <cstdint>
#include <filesystem>
#include <set>
#include <string>
#include <string_view>
#include <vector>

#include "launcher.hpp"

namespace dlsm::server {

struct SlurmConfig {
    std::filesystem::path work_dir; // STATE_DIR/slurm: the poll's output (created 0700)
    std::string sbatch = "sbatch", squeue = "squeue", scancel = "scancel", sinfo = "sinfo",
                scontrol = "scontrol", srun = "srun"; // programs: names in PATH, or paths
    std::vector<std::string> srun_args;               // the administrator's, before the solver
    // sbatch long options (names without "--") users may give with `dlsm submit --sbatch`.
    std::set<std::string> allowed_options;
    double poll_s = 15;             // squeue interval (s)
    double fast_poll_s = 1;         // … right after a submission, a cancel or a state change
    int fast_polls = 10;            // this many fast polls follow a change
    int warn_s = 120;               // --signal=TERM@warn_s: ranks checkpoint before the wall time
    double command_timeout_s = 60;  // sbatch, squeue, scancel: killed after this
    double exit_record_grace_s = 5; // an ended job's exit.json may lag its state (shared FS)
    double cancel_repeat_s = 10;    // scancel is repeated at most this often per attempt
};

// Checks an administrator's allow-list (names only, none of the options dlsmd sets itself).
// Throws dlsm::Error(InvalidArgument) naming the option.
void check_allowed_options(const std::set<std::string>& allowed);

// "dlsm-<job id>-<attempt>": the Slurm job name of an attempt (reconciliation key).
std::string slurm_job_name(const std::string& job_id, int attempt);

// The sbatch argv (program first, the script last). `spec.spec.scheduler` must have passed
// check_spec.
std::vector<std::string> sbatch_argv(const SlurmConfig& config, const LaunchSpec& spec,
                                     const std::filesystem::path& script);
// The batch script's text for `spec`: runs `srun --mpi=pmix <srun_args> <spec.solver…>`.
std::string batch_script(const SlurmConfig& config, const LaunchSpec& spec);
// `text` as one word of a POSIX shell: '…' with each ' as '\''.
std::string shell_quote(std::string_view text);

// One line of `squeue -h -t all --me -o "%i|%T|%r|%N|%j"`.
struct QueueRow {
    std::string id, state, reason, nodes, name;
};
inline constexpr const char* kSqueueFormat = "%i|%T|%r|%N|%j";
// The rows of squeue's output; lines that are not of the format are skipped.
std::vector<QueueRow> parse_squeue(std::string_view output);

enum class BatchPhase {
    Waiting, // PENDING, REQUEUED, SUSPENDED, …: not running yet (or held)
    Running, // CONFIGURING, RUNNING, COMPLETING, …
    Ended,   // COMPLETED, FAILED, CANCELLED, TIMEOUT, NODE_FAIL, PREEMPTED, OUT_OF_MEMORY, …
};
BatchPhase batch_phase(std::string_view state);

} // namespace dlsm::server
