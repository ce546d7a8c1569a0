#pragma once
// The daemon's durable job store (docs/PROTOCOL.md, "Daemon state on disk"):
//
//   STATE_DIR/jobs/<id>/            0700, one per job
//     job.json                      the job record (format "dlsm-job"), replaced durably
//     events.jsonl                  the events journal (journal.hpp)
//     input/                        the uploaded model (the solver adds partition/ to it)
//     results/                      the solver's results folder (docs/FORMATS.md, "The results
//     folder") logs/attempt-N.stdout|stderr  mpirun's output of attempt N attempts/N/ the
//     shepherd's files of attempt N (launcher.hpp)
//   STATE_DIR/keys/<hash>.json      remembered replies of cancel/restart/close (idempotency)
//
// Contract: every change of a job's state is written here (save()) before it is acted upon or
// acknowledged; a record on disk is always complete (written to a temp name, fsynced, renamed).

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "dlsm/protocol/protocol_job.hpp"
#include "dlsm/protocol/protocol_transfer.hpp"

namespace dlsm::server {

using protocol::JobState;

// One run of a job: attempt 1 from the upload, n+1 from `restart`.
// Bytes of an attempt's batch fields (the backend bounds what it observes to these; job.json's
// reader refuses more).
inline constexpr std::size_t kMaxBatchId = 64, kMaxBatchState = 64, kMaxBatchReason = 256,
                             kMaxBatchNodes = 4096;

struct Attempt {
    int n = 1;
    JobState state = JobState::Uploading;
    bool restart = false;                  // run with --restart (from a checkpoint)
    std::optional<std::int64_t> from_step; // the checkpoint's step when restart
    std::string queued, started, ended;    // UTC ISO-8601 ("" until then)
    std::string cancel_requested;          // UTC when cancel was persisted ("" if never)
    std::optional<int> exit_code;          // mpirun's exit status
    std::optional<int> signal;             // the signal that ended mpirun
    std::string message;                   // why it failed / was rejected
    std::int64_t progress_start = 0;       // bytes of progress.jsonl from earlier attempts
    // The shepherd and the process session of the job (0 until known).
    pid_t shepherd_pid = 0;
    std::uint64_t shepherd_start = 0; // /proc start ticks of the shepherd
    pid_t sid = 0;                    // session id of every process of the attempt
    pid_t mpirun_pid = 0;
    // The scheduler's job (batch backends): its id, last state and reason seen, its nodes.
    std::string batch_id, batch_state, batch_reason, batch_nodes;
    // Started by the daemon after attempt n-1 stopped at its wall time (`--continue`).
    bool continuation = false;
};

struct Job {
    std::string id;    // protocol::is_job_id
    std::string owner; // the user who submitted it: every request is checked against it
    std::string name;
    std::string client, key, fingerprint; // the submit's idempotency record
    std::string created, updated;         // UTC ISO-8601
    protocol::JobSpec spec;
    std::vector<protocol::FileEntry> files; // the uploaded model's manifest
    std::vector<Attempt> attempts;          // never empty; back() is current

    JobState state() const { return attempts.back().state; }
    Attempt& current() { return attempts.back(); }
    const Attempt& current() const { return attempts.back(); }
    std::int64_t input_bytes() const;
    // The end time of the current attempt when terminal ("" otherwise): retention counts from it.
    std::string finished() const;
};

nlohmann::json to_json(const Job& job);
// Throws Error(InvalidResult) for a record that is not a dlsm job (names the field).
Job job_from_json(const nlohmann::json& j);

class JobStore {
public:
    explicit JobStore(std::filesystem::path state_dir);

    const std::filesystem::path& root() const { return root_; }
    std::filesystem::path jobs_dir() const { return root_ / "jobs"; }
    std::filesystem::path job_dir(const std::string& id) const { return jobs_dir() / id; }
    std::filesystem::path input_dir(const std::string& id) const { return job_dir(id) / "input"; }
    std::filesystem::path results_dir(const std::string& id) const {
        return job_dir(id) / "results";
    }
    std::filesystem::path logs_dir(const std::string& id) const { return job_dir(id) / "logs"; }
    std::filesystem::path attempt_dir(const std::string& id, int n) const {
        return job_dir(id) / "attempts" / std::to_string(n);
    }
    std::filesystem::path log_file(const std::string& id, int n, const std::string& stream) const {
        return logs_dir(id) / ("attempt-" + std::to_string(n) + "." + stream);
    }
    std::filesystem::path journal_file(const std::string& id) const {
        return job_dir(id) / "events.jsonl";
    }

    // A fresh unused id.
    std::string new_id() const;
    // Creates the job's folders (0700) and writes its record: the job exists from here on.
    void create(const Job& job);
    // Replaces job.json atomically (updates job.updated); fsynced unless `sync` is false (only
    // for the launch states starting/running: a power cut that loses them also kills the
    // processes they describe, and the older state on disk then leads to a correct recovery).
    void save(Job& job, bool sync = true);
    // Every readable job record; unreadable ones are reported in `problems` and left alone
    // (never deleted: an operator can look at them).
    std::vector<Job> load_all(std::vector<std::string>& problems) const;
    // Deletes the job's folder and everything in it.
    void remove(const std::string& id);

    // Idempotency records of cancel/restart/close: (owner, client, key) → {op, job, reply}.
    std::optional<nlohmann::json> find_key(const std::string& owner, const std::string& client,
                                           const std::string& key) const;
    void save_key(const std::string& owner, const std::string& client, const std::string& key,
                  const nlohmann::json& record);
    // Removes key records older than `max_age_ms`.
    void purge_keys(std::int64_t max_age_ms);

private:
    std::filesystem::path key_file(const std::string& owner, const std::string& client,
                                   const std::string& key) const;
    std::filesystem::path root_;
};

} // namespace dlsm::server
