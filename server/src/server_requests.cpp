// One handler per request type of the protocol (docs/PROTOCOL.md, "Messages"). Each reads its
// header strictly (protocol::HeaderReader: unknown fields refused), checks that the caller owns
// the job, and answers through send(); a ProtocolError thrown here becomes an `error` reply.
#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <system_error>

#include <spdlog/spdlog.h>

#include "dlsm/base/error.hpp"
#include "dlsm/protocol/protocol_names.hpp"
#include "server_impl.hpp"

#ifndef DLSM_VERSION
#define DLSM_VERSION "unknown"
#endif

namespace dlsm::server {

namespace fs = std::filesystem;
using nlohmann::json;
using protocol::Code;
using protocol::HeaderReader;
using protocol::ProtocolError;
using protocol::Type;

namespace {

constexpr std::size_t kListBytes = 48 * 1024; // a reply's list stops growing here ("more": true)
// What admit() reserves for a reply: a page of a list (kListBytes and one entry more) or a job's
// status, at most one header; a chunk or log_data: its payload and a header.
constexpr std::int64_t kPageReplyBytes = std::int64_t(protocol::kMaxHeaderBytes);
constexpr std::int64_t kPayloadHeaderBytes = 4096;

std::uint64_t req_of(const HeaderReader& r) {
    return std::uint64_t(r.integer("req", 0, std::int64_t(1) << 53));
}

void no_payload(const protocol::Message& m) {
    if (!m.payload.empty()) {
        throw ProtocolError(Code::Malformed,
                            std::string(protocol::to_string(m.type)) + " takes no payload frame");
    }
}

} // namespace

void Server::dispatch(const std::string& routing, const std::string& user, protocol::Message& m) {
    switch (m.type) {
    case Type::Ping:
        return on_ping(routing, user, m);
    case Type::Submit:
        return on_submit(routing, user, m);
    case Type::UploadChunk:
        return on_upload_chunk(routing, user, m);
    case Type::List:
        return on_list(routing, user, m);
    case Type::Status:
        return on_status(routing, user, m);
    case Type::Events:
        return on_events(routing, user, m);
    case Type::Cancel:
    case Type::Restart:
    case Type::Close:
        return on_mutation(routing, user, m);
    case Type::Manifest:
        return on_manifest(routing, user, m);
    case Type::ChunkGet:
        return on_chunk_get(routing, user, m);
    case Type::LogRead:
        return on_log_read(routing, user, m);
    case Type::Shutdown:
        return on_shutdown(routing, user, m);
    default:
        throw ProtocolError(Code::UnknownType, std::string("\"") + protocol::to_string(m.type) +
                                                   "\" is not a request");
    }
}

JobEntry& Server::owned_job(const std::string& user, const HeaderReader& r) {
    const std::string id = r.string("job", 0, 64);
    protocol::check_job_id(id, r.path_of("job"));
    const auto it = jobs_.find(id);
    if (it == jobs_.end() || it->second.job.owner != user) {
        throw ProtocolError(Code::UnknownJob, "no job " + id + " (see `dlsm list`)",
                            r.path_of("job"));
    }
    return it->second;
}

void Server::on_ping(const std::string& routing, const std::string& user,
                     const protocol::Message& m) {
    HeaderReader r(m.header);
    const auto req = r.opt_integer("req", 0, std::int64_t(1) << 53);
    r.finish();
    no_payload(m);
    json h{{"epoch", epoch_},
           {"pid", ::getpid()},
           {"version", DLSM_VERSION},
           {"protocol", protocol::kVersion},
           {"user", user},
           {"started", utc_iso_millis(started_ms_)},
           {"endpoint", endpoint_},
           {"backend", backend_->name()},
           {"max_jobs", cfg_.max_jobs},
           {"max_cores", cfg_.max_cores}};
    if (const json d = backend_->describe(); d.contains("scheduler"))
        h["scheduler"] = d["scheduler"];
    if (req)
        h["req"] = *req;
    send(routing, protocol::Message(Type::Pong, h));
}

// submit: the job exists on disk (state uploading) before the reply; then the daemon pulls the
// files with upload_get requests. A retried submit (same client and key) resumes the upload or
// reports the job's state; with another request behind the same key it is refused.
void Server::on_submit(const std::string& routing, const std::string& user,
                       const protocol::Message& m) {
    const auto req = protocol::request_id_of(m.header);
    if (!req)
        HeaderReader(m.header).integer("req", 0, std::int64_t(1) << 53); // throws naming req
    no_payload(m);
    const protocol::SubmitRequest q = protocol::parse_submit(m.header);
    backend_->check_spec(q.spec);
    const std::string fp = protocol::fingerprint(q);

    const auto key = std::make_tuple(user, q.client, q.key);
    if (const auto k = submit_keys_.find(key); k != submit_keys_.end()) {
        JobEntry& e = jobs_.at(k->second);
        if (e.job.fingerprint != fp) {
            throw ProtocolError(Code::KeyConflict,
                                "idempotency key " + q.key + " was used for job " + e.job.id +
                                    " with another model or options",
                                "header.key");
        }
        json h{{"req", *req},
               {"job", e.job.id},
               {"state", protocol::to_string(e.job.state())},
               {"duplicate", true},
               {"message", e.job.current().message}};
        if (e.upload) {
            e.upload->peer = routing;
            e.upload->reset_in_flight();
            e.upload->last_activity_ms = unix_ms();
            h["received"] = e.upload->received();
            h["total"] = e.upload->total();
        }
        send(routing, protocol::Message(Type::Submitted, h));
        if (e.upload && e.upload->done()) {
            start_validation(e);
        } else {
            pump_upload(e);
        }
        return;
    }

    if (q.spec.cores() > cfg_.max_cores) {
        throw ProtocolError(Code::ExceedsLimits,
                            "the job needs " + std::to_string(q.spec.cores()) + " cores (" +
                                std::to_string(q.spec.ranks) + " ranks x " +
                                std::to_string(q.spec.threads) +
                                " threads); this daemon runs at most " +
                                std::to_string(cfg_.max_cores) + " (dlsmd --max-cores)",
                            "header.spec");
    }
    check_job_limits(user, true);
    std::int64_t total = 0;
    for (const auto& f : q.files)
        total += f.size;
    if (cfg_.quota_bytes > 0 && used_quota(user) + total > cfg_.quota_bytes) {
        throw ProtocolError(Code::QuotaExceeded,
                            "the model has " + std::to_string(total) + " bytes; " + user +
                                " already uses " + std::to_string(used_quota(user)) +
                                " of a quota of " + std::to_string(cfg_.quota_bytes) +
                                " bytes: close finished jobs (`dlsm close JOB`) to free it");
    }
    const std::int64_t free = free_bytes(cfg_.state_dir) - reserved_upload_bytes();
    if (total > free - cfg_.min_free_bytes) {
        throw ProtocolError(Code::NoSpace, "the model has " + std::to_string(total) +
                                               " bytes; the daemon's disk has " +
                                               std::to_string(std::max<std::int64_t>(free, 0)) +
                                               " bytes free and keeps " +
                                               std::to_string(cfg_.min_free_bytes) + " in reserve");
    }

    Job job;
    job.id = store_.new_id();
    job.owner = user;
    job.name = q.name;
    job.client = q.client;
    job.key = q.key;
    job.fingerprint = fp;
    job.created = job.updated = utc_now_millis();
    job.spec = q.spec;
    job.files = q.files;
    job.attempts.push_back(Attempt{});
    store_.create(job); // the job exists from here on
    const std::string id = job.id;
    JobEntry& e = jobs_[id];
    e.job = std::move(job);
    e.journal = std::make_unique<Journal>(store_.journal_file(id));
    submit_keys_[key] = id;
    append_event(e, {{"type", protocol::kEventState}, {"state", "uploading"}, {"attempt", 1}});
    e.upload = std::make_unique<Upload>(store_.input_dir(id), e.job.files);
    e.upload->peer = routing;
    e.upload->last_activity_ms = unix_ms();
    spdlog::info("job {}: submitted by {} ({} ranks x {} threads, {} bytes to upload)", id, user,
                 e.job.spec.ranks, e.job.spec.threads, total);
    send(routing, protocol::Message(Type::Submitted, {{"req", *req},
                                                      {"job", id},
                                                      {"state", "uploading"},
                                                      {"duplicate", false},
                                                      {"received", e.upload->received()},
                                                      {"total", e.upload->total()}}));
    if (e.upload->done()) {
        start_validation(e);
    } else {
        pump_upload(e);
    }
}

void Server::on_upload_chunk(const std::string& routing, const std::string& user,
                             const protocol::Message& m) {
    HeaderReader r(m.header);
    r.opt_integer("req", 0, std::int64_t(1) << 53);
    JobEntry& e = owned_job(user, r);
    const std::string path = r.string("path", 0, protocol::kMaxHeaderBytes);
    protocol::check_upload_name(path, r.path_of("path"));
    const std::int64_t offset = r.integer("offset", 0, protocol::kMaxFileBytes);
    r.finish();
    if (m.payload.size() != 1) {
        throw ProtocolError(Code::Malformed, "upload_chunk carries exactly one payload frame");
    }
    if (!e.upload || e.validating) {
        throw ProtocolError(Code::InvalidState, "job " + e.job.id + " is " +
                                                    protocol::to_string(e.job.state()) +
                                                    ": it takes no upload");
    }
    const auto result = e.upload->accept(path, offset, m.payload[0]);
    if (result == Upload::Result::Ignored)
        return; // a late or repeated chunk
    e.upload->peer = routing;
    e.upload->last_activity_ms = unix_ms();
    if (result == Upload::Result::Mismatch) {
        const std::string bad = e.upload->mismatch_path();
        e.upload.reset();
        std::error_code ec;
        fs::remove_all(store_.input_dir(e.job.id), ec);
        make_private_dir(store_.input_dir(e.job.id));
        const std::string message = bad +
                                    ": the bytes received do not have the SHA-256 announced in the "
                                    "manifest (did the file change during the upload?)";
        transition(e, JobState::Rejected, message);
        send_error(routing, ProtocolError(Code::ChecksumMismatch, message), std::nullopt,
                   {{"job", e.job.id}});
        return;
    }
    if (e.upload->done()) {
        start_validation(e);
    } else {
        pump_upload(e);
    }
}

void Server::on_list(const std::string& routing, const std::string& user,
                     const protocol::Message& m) {
    HeaderReader r(m.header);
    const auto req = req_of(r);
    const std::string after = r.opt_string("after", 0, 64).value_or("");
    r.finish();
    no_payload(m);
    admit(routing, user, kPageReplyBytes);
    json jobs = json::array();
    std::size_t bytes = 0;
    bool more = false;
    for (auto it = jobs_.upper_bound(after); it != jobs_.end(); ++it) {
        if (it->second.job.owner != user)
            continue;
        json s = summary(it->second, false);
        bytes += s.dump().size();
        if (bytes > kListBytes && !jobs.empty()) {
            more = true;
            break;
        }
        jobs.push_back(std::move(s));
    }
    send(routing, protocol::Message(Type::JobList, {{"req", req}, {"jobs", jobs}, {"more", more}}));
}

void Server::on_status(const std::string& routing, const std::string& user,
                       const protocol::Message& m) {
    HeaderReader r(m.header);
    const auto req = req_of(r);
    JobEntry& e = owned_job(user, r);
    r.finish();
    no_payload(m);
    admit(routing, user, kPageReplyBytes);
    send(routing, protocol::Message(Type::JobStatus,
                                    {{"req", req}, {"job", summary(e, true)}, {"epoch", epoch_}}));
}

void Server::on_events(const std::string& routing, const std::string& user,
                       const protocol::Message& m) {
    HeaderReader r(m.header);
    Parked p;
    p.routing = routing;
    p.req = req_of(r);
    JobEntry& e = owned_job(user, r);
    p.job = e.job.id;
    // `after` is a seq the client has seen: never beyond the journal's last event (the journal
    // only grows), so a larger value is a client's error, named, not a wait that never ends.
    p.after = r.integer("after", 0, std::max<std::int64_t>(e.journal->last(), 0));
    p.max = std::size_t(r.opt_integer("max", 1, protocol::kMaxEventsPerReply)
                            .value_or(protocol::kMaxEventsPerReply));
    const std::int64_t wait = r.opt_integer("wait_ms", 0, protocol::kMaxWaitMs).value_or(0);
    r.finish();
    no_payload(m);
    admit(routing, user, kPageReplyBytes);
    p.deadline_ms = unix_ms() + wait;
    if (e.journal->last() > p.after || wait == 0) {
        reply_events(p, e);
    } else {
        parked_.push_back(std::move(p));
    }
}

// cancel, restart, close: idempotent by (client, key); the reply is remembered on disk before
// it is sent, so a retried request gets the same answer and acts once.
void Server::on_mutation(const std::string& routing, const std::string& user,
                         const protocol::Message& m) {
    HeaderReader r(m.header);
    const auto req = req_of(r);
    const std::string client = r.string("client", 1, protocol::kMaxKeyBytes);
    protocol::check_key(client, r.path_of("client"));
    const std::string key = r.string("key", 1, protocol::kMaxKeyBytes);
    protocol::check_key(key, r.path_of("key"));
    const std::string job_id = r.string("job", 0, 64);
    protocol::check_job_id(job_id, r.path_of("job"));
    r.finish();
    no_payload(m);
    const std::string op = protocol::to_string(m.type);
    if (const auto rec = store_.find_key(user, client, key)) {
        if (rec->value("op", std::string()) != op || rec->value("job", std::string()) != job_id) {
            throw ProtocolError(Code::KeyConflict,
                                "idempotency key " + key + " was used for another request",
                                "header.key");
        }
        json h = rec->value("reply", json::object());
        h["req"] = req;
        h["duplicate"] = true;
        send(routing, protocol::Message(Type::Done, h));
        return;
    }
    JobEntry& e = owned_job(user, r);
    json h = mutate(e, m.type);
    store_.save_key(user, client, key, {{"op", op}, {"job", job_id}, {"reply", h}});
    if (m.type == Type::Close)
        remove_job(job_id);
    h["req"] = req;
    h["duplicate"] = false;
    send(routing, protocol::Message(Type::Done, h));
}

json Server::mutate(JobEntry& e, Type op) {
    Attempt& a = e.job.current();
    const std::string& id = e.job.id;
    const std::string state = protocol::to_string(a.state);
    if (op == Type::Cancel) {
        switch (a.state) {
        case JobState::Uploading:
            e.upload.reset();
            validator_->forget(id);
            e.validating = false;
            transition(e, JobState::Cancelled, "cancelled during the upload");
            break;
        case JobState::Queued:
            transition(e, JobState::Cancelled, "cancelled while queued");
            break;
        case JobState::Starting:
        case JobState::Running:
            a.cancel_requested = utc_now_millis();
            transition(e, JobState::Cancelling,
                       "cancel requested by " + e.job.owner); // intent first
            e.kill_after_ms = unix_ms() + std::int64_t(cfg_.cancel_grace_s * 1000);
            backend_->terminate(store_.attempt_dir(id, a.n));
            e.dirty = true;
            break;
        case JobState::Cancelling:
            break;
        default:
            throw ProtocolError(Code::InvalidState,
                                "job " + id + " is already " + state + ": nothing to cancel");
        }
        return {{"job", id},
                {"state", protocol::to_string(e.job.state())},
                {"attempt", e.job.current().n}};
    }
    if (op == Type::Restart) {
        if (!protocol::can_restart(a.state)) {
            throw ProtocolError(Code::InvalidState,
                                "job " + id + " is " + state +
                                    ": only a failed or cancelled job can be restarted");
        }
        check_job_limits(e.job.owner, false); // the restarted job waits in the queue
        const Attempt& next = add_attempt(e, false);
        json h{{"job", id}, {"state", "queued"}, {"attempt", next.n}};
        h["from_step"] = next.from_step ? json(*next.from_step) : json(0);
        return h;
    }
    // Close
    if (!protocol::is_terminal(a.state)) {
        throw ProtocolError(Code::InvalidState, "job " + id + " is " + state +
                                                    ": cancel it first (dlsm cancel " + id + ")");
    }
    spdlog::info("job {}: closed: deleting its files", id);
    return {{"job", id}, {"state", "closed"}};
}

void Server::on_manifest(const std::string& routing, const std::string& user,
                         const protocol::Message& m) {
    HeaderReader r(m.header);
    const auto req = req_of(r);
    JobEntry& e = owned_job(user, r);
    const std::string after = r.opt_string("after", 0, protocol::kMaxNameBytes).value_or("");
    r.finish();
    no_payload(m);
    admit(routing, user, kPageReplyBytes);
    json files = json::array();
    std::size_t bytes = 0;
    bool more = false;
    for (const auto& f : e.results.manifest(store_.results_dir(e.job.id))) {
        if (!after.empty() && f.path <= after)
            continue;
        json j = protocol::to_json(f);
        bytes += j.dump().size();
        if (bytes > kListBytes && !files.empty()) {
            more = true;
            break;
        }
        files.push_back(std::move(j));
    }
    const bool over = protocol::is_terminal(e.job.state()) && !e.following;
    send(routing, protocol::Message(Type::FileList, {{"req", req},
                                                     {"job", e.job.id},
                                                     {"state", protocol::to_string(e.job.state())},
                                                     {"attempt", e.job.current().n},
                                                     {"files", files},
                                                     {"more", more},
                                                     {"final", over},
                                                     {"events", e.journal->last()}}));
}

// chunk_get: stateless. The file must be a complete result whose hash is the one asked for.
void Server::on_chunk_get(const std::string& routing, const std::string& user,
                          const protocol::Message& m) {
    HeaderReader r(m.header);
    const auto req = req_of(r);
    JobEntry& e = owned_job(user, r);
    const std::string path = r.string("path", 0, protocol::kMaxHeaderBytes);
    protocol::check_upload_name(path, r.path_of("path"));
    const std::int64_t offset = r.integer("offset", 0, protocol::kMaxFileBytes);
    const std::int64_t length = r.integer("length", 1, std::int64_t(protocol::kMaxChunkBytes));
    const std::string sha = r.string("sha256", 64, 64);
    r.finish();
    no_payload(m);
    // Before the file is read: the window of a client that does not read is enforced here.
    admit(routing, user, length + kPayloadHeaderBytes);
    const ResultFile* f = e.results.find(path);
    if (!f || !f->complete) {
        throw ProtocolError(Code::NoSuchFile,
                            "job " + e.job.id + " has no complete result file \"" + path + "\"" +
                                (f ? " yet (it is still being written)" : ""),
                            "header.path");
    }
    if (f->sha256 != sha) {
        throw ProtocolError(Code::FileChanged,
                            path + " has changed since that manifest (its SHA-256 is now " +
                                f->sha256 + ")",
                            "header.sha256");
    }
    if (offset + length > f->size) {
        throw ProtocolError(Code::InvalidField,
                            "header.offset + length: " + std::to_string(offset + length) +
                                " is beyond the end of " + path + " (" + std::to_string(f->size) +
                                " bytes)",
                            "header.length");
    }
    struct stat st {};
    const fs::path full = store_.results_dir(e.job.id) / path;
    if (::lstat(full.c_str(), &st) != 0 || std::int64_t(st.st_size) != f->size ||
        std::uint64_t(st.st_ino) != f->ino) {
        e.dirty = true;
        throw ProtocolError(Code::FileChanged,
                            path + " has changed on the daemon; ask for the manifest again");
    }
    send_chunk(routing,
               {{"req", req},
                {"job", e.job.id},
                {"path", path},
                {"offset", offset},
                {"length", length},
                {"sha256", sha}},
               e.job.id, path, offset, length);
}

void Server::on_log_read(const std::string& routing, const std::string& user,
                         const protocol::Message& m) {
    HeaderReader r(m.header);
    const auto req = req_of(r);
    JobEntry& e = owned_job(user, r);
    const std::string stream = r.string("stream", 1, 16);
    if (stream != "stdout" && stream != "stderr") {
        throw ProtocolError(Code::InvalidField, "header.stream: must be \"stdout\" or \"stderr\"",
                            "header.stream");
    }
    const int attempt =
        int(r.opt_integer("attempt", 1, e.job.current().n).value_or(e.job.current().n));
    const std::int64_t offset = r.integer("offset", 0, protocol::kMaxFileBytes);
    const std::int64_t max = r.opt_integer("max", 1, std::int64_t(protocol::kMaxChunkBytes))
                                 .value_or(std::int64_t(protocol::kMaxChunkBytes));
    r.finish();
    no_payload(m);
    admit(routing, user, max + kPayloadHeaderBytes);
    const fs::path file = store_.log_file(e.job.id, attempt, stream);
    std::string data;
    std::int64_t size = 0;
    UniqueFd fd(::open(file.c_str(), O_RDONLY | O_CLOEXEC | O_NOFOLLOW));
    if (fd) {
        struct stat st {};
        ::fstat(fd.get(), &st);
        size = std::int64_t(st.st_size);
        if (offset < size) {
            data.resize(std::size_t(std::min(max, size - offset)));
            data.resize(pread_full(fd.get(), data.data(), data.size(), offset, file.string()));
        }
    }
    send(routing, protocol::Message(Type::LogData,
                                    {{"req", req},
                                     {"job", e.job.id},
                                     {"attempt", attempt},
                                     {"stream", stream},
                                     {"offset", offset},
                                     {"length", data.size()},
                                     {"size", size},
                                     {"state", protocol::to_string(e.job.state())},
                                     {"running", e.following && e.job.current().n == attempt}},
                                    {data}));
}

void Server::on_shutdown(const std::string& routing, const std::string& user,
                         const protocol::Message& m) {
    HeaderReader r(m.header);
    const auto req = req_of(r);
    r.finish();
    no_payload(m);
    if (user != cfg_.user)
        throw ProtocolError(Code::UnknownType, "shutdown is for the daemon's own user");
    send(routing, protocol::Message(Type::Done, {{"req", req}, {"state", "stopping"}}));
    stop_ = true;
}

} // namespace dlsm::server
