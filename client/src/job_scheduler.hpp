#pragma once
// The scheduler's part of `dlsm submit` (issue 22, a daemon started with --backend slurm): the
// options --nodes, --time, --partition, --account, --qos, --mem-per-cpu, --continue and
// --sbatch, checked here with the protocol's own form checks before anything is uploaded, and
// the one-line descriptions of a job's scheduler request and of an attempt's batch job that
// `status` and `submit` print.
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "dlsm/protocol/protocol_job.hpp"

namespace dlsm::client {

// The options as given on the command line (0 / "" / empty: not given).
struct SchedulerOptions {
    int nodes = 0;
    std::string time, partition, account, qos, mem_per_cpu;
    int continues = 0;
    std::vector<std::string> sbatch; // NAME=VALUE or NAME (a flag)
    bool any() const {
        return nodes != 0 || !time.empty() || !partition.empty() || !account.empty() ||
               !qos.empty() || !mem_per_cpu.empty() || continues != 0 || !sbatch.empty();
    }
};

// Adds the options to `cmd` (in their own help group, saying how each maps to sbatch).
void add_scheduler_options(CLI::App& cmd, SchedulerOptions& options);

// Adds the same option names to `cmd` (hidden) so that any of them is refused with a
// UsageError saying they are for `dlsm submit` to a Slurm daemon (`dlsm run` has no scheduler).
void refuse_scheduler_options(CLI::App& cmd, const std::string& command);

// The SchedulerSpec of `options` for a job of `ranks` ranks. UsageError naming the option and
// quoting the value when one is not of its form (protocol::parse_wall_time, check_*), --nodes
// above --ranks, or an --sbatch name given twice.
protocol::SchedulerSpec scheduler_spec_of(const SchedulerOptions& options, int ranks);

// "2 nodes, partition debug, time 0:30:00, continue 2, sbatch --exclusive" from a job's spec as
// JSON (the summary's `spec`); "" when it asks nothing of a scheduler.
std::string describe_scheduler(const nlohmann::json& spec);

// ", Slurm job 123 PENDING (Resources) on n[1-2]" from an attempt's `batch` object
// ({id?, state?, reason?, nodes?}); Slurm's state is left out when it says what dlsm's
// `attempt_state` says (RUNNING for running). "" when `batch` is not an object or is empty.
std::string describe_batch(const nlohmann::json& batch, const std::string& attempt_state);

// The ping reply's backend and scheduler lines: "backend: slurm (cluster c)\npartitions: debug
// (default, up, 2 nodes), …\n"; "" for a daemon that does not say (older versions).
std::string describe_backend(const nlohmann::json& pong);

} // namespace dlsm::client
