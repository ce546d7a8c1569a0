#pragma once
// The model validator of uploads: a helper process (`dlsmd validate-model --serve`) that runs
// load_model — the same validator as the client's and the solver's — on one model folder per
// line of its stdin and answers one JSON line each on its stdout. It runs apart from the daemon
// so that a hostile HDF5 file can crash or hang only the helper (the job it was checking is
// rejected, the helper started again for the next ones); it stays up so that a submit does not
// pay for starting a program that loads HDF5. Validations run one at a time, in order.

#include <sys/types.h>

#include <cstdint>
#include <deque>
#include <filesystem>
#include <string>
#include <vector>

#include "posix_util.hpp"

namespace dlsm::server {

// How long one validation may take: `base_ms` plus `ms_per_mib` per MiB of the model's files,
// at most `max_ms`. A hostile file can make libhdf5 itself spin (tests/fuzz found one); a small
// file must not hold the helper, which checks one upload at a time, for long.
struct ValidationDeadline {
    std::int64_t base_ms = 30000;
    std::int64_t ms_per_mib = 250; // 4 MiB/s: far below what load_model reads
    std::int64_t max_ms = 3600000;
    std::int64_t for_bytes(std::uintmax_t bytes) const;
};

class Validator {
public:
    struct Result {
        std::string job;
        bool valid = false;
        std::string message; // why not (names the file and the field)
    };

    using Deadline = ValidationDeadline;

    // `command`: the helper's argv, e.g. {".../dlsmd", "validate-model", "--serve"}.
    explicit Validator(std::vector<std::string> command, Deadline deadline = {});
    ~Validator();

    // Queues `dir` of `job` (started at once when nothing else is being checked).
    // `bytes`: the model's size (its manifest's), which sets the deadline.
    void submit(const std::string& job, const std::filesystem::path& dir, std::uintmax_t bytes);
    // Forgets a job (cancelled, closed): its result, if any, is dropped.
    void forget(const std::string& job);
    bool pending(const std::string& job) const;
    // The helper's stdout to poll (-1 when no helper runs).
    int fd() const { return out_.get(); }
    // Reads what the helper wrote; handles its death and the timeout. Returns the finished
    // validations.
    std::vector<Result> poll();
    // The daemon's SIGCHLD reaper collected `pid`: if it is the helper, it is gone (never
    // signalled again: its pid may be reused).
    void reaped(pid_t pid, int status);
    // Unix ms at which poll() must look at the timeout (0: nothing running).
    std::int64_t deadline_ms() const { return busy_ ? started_ms_ + timeout_ms_ : 0; }
    // The time allowed to the validation now running (or last run), ms.
    std::int64_t timeout_ms() const { return timeout_ms_; }

private:
    struct Item {
        std::string job;
        std::filesystem::path dir;
        std::uintmax_t bytes = 0;
    };
    void start_helper();
    void stop_helper();
    void send_next();

    std::vector<std::string> command_;
    Deadline deadline_;
    std::int64_t timeout_ms_ = 0; // of the validation running
    pid_t pid_ = -1;
    int reaped_status_ = -1; // wait status when the reaper got the helper first
    UniqueFd in_, out_;
    std::string buffer_;
    std::deque<Item> queue_; // front() is being checked when busy_
    bool busy_ = false;
    std::int64_t started_ms_ = 0;
    std::vector<std::string> forgotten_;
};

} // namespace dlsm::server
