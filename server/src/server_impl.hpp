#pragma once
// The daemon's internals, shared by server.cpp (loop, socket, recovery), server_requests.cpp
// (one handler per request type) and server_jobs.cpp (job lifecycle). Single-threaded: every
// member is touched by the loop's thread only.
//
// Order of effects within one loop iteration (the durability contract):
//   1. requests and file events are handled; state changes are saved (job.json, durably)
//      before anything acts on them; events are appended to the journals;
//   2. the journals are fsynced;
//   3. only then are the replies sent (outbox_): a client never sees an event or an
//      acknowledgement that is not on disk.

#include <sys/types.h>

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

#include <nlohmann/json.hpp>
#include <zmq.hpp>

#include "auth.hpp"
#include "dlsm/protocol/protocol.hpp"
#include "job_store.hpp"
#include "journal.hpp"
#include "launcher.hpp"
#include "posix_util.hpp"
#include "reply_ledger.hpp"
#include "server.hpp"
#include "transfer.hpp"
#include "validator.hpp"

namespace dlsm::server {

// Everything the daemon holds in memory about one job; `job` mirrors job.json.
// (clang-tidy 14 reports an exception escaping the implicit special members without naming a
// path; no member has a user-declared destructor or move.)
struct JobEntry { // NOLINT(bugprone-exception-escape)
    Job job;
    std::unique_ptr<Journal> journal;
    ResultTable results;

    // Following the current attempt (while it is starting, running or cancelling).
    bool following = false;
    std::int64_t progress_offset = 0;    // bytes of progress.jsonl already read
    std::string progress_partial;        // an incomplete last line
    std::int64_t log_offset[2] = {0, 0}; // stdout, stderr of the current attempt
    std::string log_partial[2];
    int log_events = 0;                             // log events of the current attempt
    std::optional<nlohmann::json> pending_progress; // throttled, journaled later
    std::int64_t last_progress_ms = 0;
    nlohmann::json last_progress; // the latest progress event (for status)
    std::vector<int> watches;     // inotify watch descriptors
    bool dirty = false;           // a file event arrived: look again

    // Uploading.
    std::unique_ptr<Upload> upload;
    bool validating = false; // the model is with the validator (validator.hpp)

    // Cancelling: SIGKILL of the session after this time (unix ms).
    std::int64_t kill_after_ms = 0;
};

// An `events` request waiting for an event (long-poll).
struct Parked {
    std::string routing;
    std::uint64_t req = 0;
    std::string job;
    std::int64_t after = 0;
    std::size_t max = 0;
    std::int64_t deadline_ms = 0;
};

class Server {
public:
    explicit Server(ServerConfig config);
    ~Server();
    int run();

private:
    // --- server.cpp: socket, loop, outbox, recovery
    void lock_state_dir();
    void open_socket();
    void recover();
    void receive_all();
    // `key`: the connection's CURVE public key (Z85; "" on ipc and plain-text endpoints).
    void handle_frames(const std::string& routing, const std::string& user, const std::string& key,
                       protocol::Frames& frames);
    // Refuses (ProtocolError(Busy), naming the limit and its value) a request whose reply of up
    // to `reply_bytes` would take the unread replies of its connection above
    // cfg_.max_unread_connection_bytes or of its user above cfg_.max_unread_user_bytes.
    void admit(const std::string& routing, const std::string& user, std::int64_t reply_bytes);
    void send(const std::string& routing, const protocol::Message& message);
    void send_error(const std::string& routing, const protocol::ProtocolError& error,
                    std::optional<std::uint64_t> req, const nlohmann::json& extra = {});
    // A chunk reply whose payload is read straight into the ZeroMQ message.
    void send_chunk(const std::string& routing, const nlohmann::json& header,
                    const std::string& job, const std::string& path, std::int64_t offset,
                    std::int64_t length);
    void flush();
    void handle_signals();
    void reap_children();
    std::int64_t next_timeout_ms() const;

    // --- server_requests.cpp
    void dispatch(const std::string& routing, const std::string& user, protocol::Message& m);
    void on_ping(const std::string& routing, const std::string& user, const protocol::Message& m);
    void on_submit(const std::string& routing, const std::string& user, const protocol::Message& m);
    void on_upload_chunk(const std::string& routing, const std::string& user,
                         const protocol::Message& m);
    void on_list(const std::string& routing, const std::string& user, const protocol::Message& m);
    void on_status(const std::string& routing, const std::string& user, const protocol::Message& m);
    void on_events(const std::string& routing, const std::string& user, const protocol::Message& m);
    void on_mutation(const std::string& routing, const std::string& user,
                     const protocol::Message& m);
    void on_manifest(const std::string& routing, const std::string& user,
                     const protocol::Message& m);
    void on_chunk_get(const std::string& routing, const std::string& user,
                      const protocol::Message& m);
    void on_log_read(const std::string& routing, const std::string& user,
                     const protocol::Message& m);
    void on_shutdown(const std::string& routing, const std::string& user,
                     const protocol::Message& m);
    // The job named by header field `job`, if it exists and `user` owns it; else
    // ProtocolError(UnknownJob) (another user's job is reported as unknown, never as
    // forbidden: its existence is not revealed).
    JobEntry& owned_job(const std::string& user, const protocol::HeaderReader& r);
    nlohmann::json mutate(JobEntry& e, protocol::Type op);

    // --- server_jobs.cpp
    std::int64_t append_event(JobEntry& e, nlohmann::json event);
    // Moves the current attempt to `to` (must be allowed by protocol::can_transition), saves
    // job.json durably, then journals a state event.
    void transition(JobEntry& e, JobState to, const std::string& message = {});
    void schedule();
    void launch(JobEntry& e);
    void check_attempt(JobEntry& e);
    void end_attempt(JobEntry& e, JobState to, const std::string& message);
    void note_batch(JobEntry& e, const Observation& ob);
    bool continue_after_limit(JobEntry& e, const Observation& ob);
    // Adds attempt n+1 in Queued: from the latest checkpoint when there is one, else from step 0
    // (the old results removed). `continuation`: the daemon's, after a stop at the wall time
    // (counted against spec.scheduler.continues); else the owner's `restart`.
    const Attempt& add_attempt(JobEntry& e, bool continuation);
    void start_following(JobEntry& e);
    void stop_following(JobEntry& e);
    void read_progress(JobEntry& e, bool flush_all);
    void read_logs(JobEntry& e, bool flush_all);
    void scan_results(JobEntry& e, bool attempt_over);
    void pump_upload(JobEntry& e);
    void start_validation(JobEntry& e);
    void validation_done(JobEntry& e, bool valid, const std::string& message);
    void handle_inotify();
    void housekeeping();
    void remove_job(const std::string& id);
    void serve_parked(bool expire_only);
    void reply_events(const Parked& p, JobEntry& e);
    nlohmann::json summary(const JobEntry& e, bool detailed) const;
    std::int64_t used_quota(const std::string& user) const;
    // Refuses (ProtocolError(QuotaExceeded), naming the limit and its value) one more job of
    // `user` (`waiting`: one more job uploading or queued; a restart adds only a waiting one).
    void check_job_limits(const std::string& user, bool new_job) const;
    std::int64_t reserved_upload_bytes() const;

    ServerConfig cfg_;
    std::string epoch_;
    std::int64_t started_ms_ = 0;
    JobStore store_;
    std::unique_ptr<Backend> backend_;
    std::unique_ptr<Validator> validator_;
    UniqueFd lock_fd_, inotify_, signal_fd_;
    zmq::context_t ctx_;
    std::unique_ptr<ZapHandler> zap_; // CURVE endpoints only; bound before sock_
    zmq::socket_t sock_;
    std::string endpoint_;
    std::map<std::string, JobEntry> jobs_;
    std::map<int, std::string> watch_job_; // inotify wd → job id
    // Idempotency of submit: (owner, client, key) → job id (job.json holds the record).
    std::map<std::tuple<std::string, std::string, std::string>, std::string> submit_keys_;
    std::vector<Parked> parked_;
    struct Outgoing {
        std::vector<zmq::message_t> frames; // [routing id, protocol frames…]
    };
    std::vector<Outgoing> outbox_;
    ReplyLedger ledger_; // every frame sent is made by it (unread replies per connection, user)
    std::size_t outbox_bytes_ = 0;
    bool stop_ = false;
    std::int64_t next_housekeeping_ms_ = 0;
    std::int64_t next_scan_ms_ = 0;
};

} // namespace dlsm::server
