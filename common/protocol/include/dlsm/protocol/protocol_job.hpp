#pragma once
// Jobs as the protocol sees them (docs/PROTOCOL.md, "Jobs"): states and their transition
// table, the job specification (ranks, threads, process grid), the submit request, event
// types, and the solver's command line built from a specification (shared by the daemon's
// launcher and `dlsm run`, so that both run exactly the same command).

#include <array>
#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "dlsm/protocol/protocol_transfer.hpp"

namespace dlsm::protocol {

// The state of a job is the state of its current attempt. Attempt states only move forward
// along can_transition(); the terminal ones never change. `dlsm restart` on a failed or
// cancelled job does not change that attempt: it adds attempt n+1, which starts in Queued.
enum class JobState {
    Uploading,  // the job is on disk; its model is being received and checked
    Queued,     // waiting for the concurrency and core limits
    Starting,   // launch intent persisted; the shepherd is being started
    Running,    // the shepherd has started mpirun
    Cancelling, // cancel persisted; the process group has been signalled
    Completed,  // terminal: the solver exited 0
    Failed,     // terminal: the solver failed, could not start, or its shepherd vanished
    Cancelled,  // terminal: cancelled by its owner; every process of the job is gone
    Rejected,   // terminal: the upload was refused (invalid model, checksum) or abandoned
};
const char* to_string(JobState state);
std::optional<JobState> job_state_from_string(std::string_view text);
bool is_terminal(JobState state);
// The transition table (docs/PROTOCOL.md, "Job states").
bool can_transition(JobState from, JobState to);
// States from which `restart` starts a new attempt.
bool can_restart(JobState state);
// States in which the job holds cores (counted against --max-cores and --max-jobs).
bool holds_cores(JobState state);

inline constexpr int kMaxRanks = 4096;
inline constexpr int kMaxThreads = 1024;

// What a job asks of a cluster's scheduler (the Slurm backend's; `dlsm submit --nodes …`).
// Every field is optional: 0 / "" / empty means not given (Slurm's or the partition's default
// then). job_spec_from_json checks their form; the daemon checks them against its backend and
// its administrator's allow-list (a local-mpirun daemon refuses every one of them).
struct SchedulerSpec {
    int nodes = 0;           // [1, kMaxRanks], at most ranks
    std::string time;        // wall time in Slurm's formats: M, M:S, H:M:S, D-H, D-H:M, D-H:M:S
    std::int64_t time_s = 0; // `time` in seconds (derived from it, never sent)
    std::string partition, account, qos; // 1 … 64 of A-Z a-z 0-9 . _ - , not starting with '-'
    std::string mem_per_cpu;             // 1 … 9 digits and an optional K, M, G or T (Slurm's)
    int continues = 0;                   // [0, kMaxContinues]: attempts after a wall-time stop
    // Further sbatch long options, name (without "--": 1 … 32 of a-z 0-9 -, starting with a
    // letter) → value (0 … 256 printable ASCII characters; "" for a flag).
    std::map<std::string, std::string> options;
    bool empty() const {
        return nodes == 0 && time.empty() && partition.empty() && account.empty() && qos.empty() &&
               mem_per_cpu.empty() && continues == 0 && options.empty();
    }
};
inline constexpr int kMaxContinues = 100;
inline constexpr std::int64_t kMaxWallTimeS = 366ll * 24 * 3600;
// Seconds of a wall time in one of Slurm's formats (see SchedulerSpec::time), in
// [1, kMaxWallTimeS]; ProtocolError(InvalidField) naming `field` and the value otherwise.
std::int64_t parse_wall_time(const std::string& text, const std::string& field);
// The wall time of `seconds` (> 0) as Slurm prints it: "H:MM:SS", or "D-HH:MM:SS" from a day on.
std::string format_wall_time(std::int64_t seconds);
// Form checks of SchedulerSpec's fields (the forms of its comments), shared by
// job_spec_from_json and the client's options: ProtocolError(InvalidField, "<field>: "<value>"
// is not …", field) otherwise, the value quoted shortened (untrusted text).
inline constexpr std::size_t kMaxSchedulerNameBytes = 64;
inline constexpr std::size_t kMaxSbatchNameBytes = 32;
inline constexpr std::size_t kMaxSbatchValueBytes = 256;
inline constexpr std::size_t kMaxSbatchOptions = 32;
// partition, account, qos
void check_scheduler_name(const std::string& value, const std::string& field);
void check_mem_per_cpu(const std::string& value, const std::string& field);
// The name of one entry of SchedulerSpec::options. Names that the job's spec sets (nodes,
// ntasks, cpus-per-task, time, partition, account, qos, mem-per-cpu: the message names the field
// to use) or the daemon sets (job-name, comment, output, error, chdir, wrap, parsable) are
// refused; whether a name is allowed at all is the daemon's allow-list.
void check_sbatch_name(const std::string& name, const std::string& field);
// The value of one entry ("" for a flag).
void check_sbatch_value(const std::string& value, const std::string& field);

struct JobSpec {
    int ranks = 1;
    int threads = 1;
    std::optional<std::array<int, 3>> decomposition; // product == ranks
    SchedulerSpec scheduler;
    int cores() const { return ranks * threads; }
};
nlohmann::json to_json(const JobSpec& spec);
// Reads {ranks, threads, decomp?, nodes?, time?, partition?, account?, qos?, mem_per_cpu?,
// continue?, sbatch?} from `object` (InvalidField naming `path`).
JobSpec job_spec_from_json(const nlohmann::json& object, const std::string& path, bool strict);

// The header of a `submit` request (without `req`).
struct SubmitRequest {
    std::string client; // client id (check_key)
    std::string key;    // idempotency key (check_key)
    std::string name;   // display name (check_job_name)
    JobSpec spec;
    std::vector<FileEntry> files; // the model folder's files, complete, hashes given
};
nlohmann::json to_json(const SubmitRequest& request);
// Strict: every field checked, unknown fields refused (ProtocolError InvalidField /
// InvalidName). `model.json` and `particles.h5` must be among the files.
SubmitRequest parse_submit(const nlohmann::json& header);
// SHA-256 over the canonical request: two submits with one key must have the same fingerprint.
std::string fingerprint(const SubmitRequest& request);

// Event types of a job's journal.
inline constexpr const char* kEventState = "state";       // {state, attempt, message?, exit_code?}
inline constexpr const char* kEventProgress = "progress"; // {attempt, step, steps, time, ...}
inline constexpr const char* kEventResult = "result";     // {path, size, sha256, complete}
inline constexpr const char* kEventLog = "log";           // {attempt, stream, line}
inline constexpr const char* kEventNote = "note";         // {message}: daemon restarts, adoption

// What `dlsm-solve` is run with (the launcher's configuration).
struct SolverCommand {
    std::string mpirun = "mpirun";        // program (path or name)
    std::string solver = "dlsm-solve";    // program (path or name)
    std::vector<std::string> mpirun_args; // extra arguments before the program (admin's)
};
// The argv vector (never a shell string):
//   mpirun -np N --oversubscribe --bind-to none <mpirun_args…> SOLVER MODEL -o RESULTS
//          --threads T [--decomp AxBxC] [--restart] [-q]
// Threads are also exported as OMP_NUM_THREADS by the launcher.
std::vector<std::string> solver_argv(const SolverCommand& command, const JobSpec& spec,
                                     const std::filesystem::path& model_dir,
                                     const std::filesystem::path& results_dir, bool restart,
                                     bool quiet);

} // namespace dlsm::protocol
