// dlsmd's loop: the ROUTER socket, inotify and signals polled together; recovery at start;
// the outbox sent after the journals are synced (server_impl.hpp).
#include "server_impl.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/inotify.h>
#include <sys/resource.h>
#include <sys/signalfd.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>

#include <spdlog/spdlog.h>

#include "dlsm/base/atomic_file.hpp"
#include "dlsm/base/error.hpp"
#include "dlsm/protocol/curve_keys.hpp"
#include "dlsm/protocol/endpoint.hpp"
#include "dlsm/protocol/protocol_names.hpp"

namespace dlsm::server {

namespace fs = std::filesystem;
using nlohmann::json;
using protocol::Code;
using protocol::ProtocolError;
using protocol::Type;

std::string default_endpoint(const fs::path& state_dir) {
    return "ipc://" + (fs::absolute(state_dir) / "dlsmd.sock").string();
}

namespace {

std::unique_ptr<Backend> make_backend(const ServerConfig& cfg) {
    if (cfg.backend == "slurm") {
        SlurmConfig s = cfg.slurm;
        if (s.work_dir.empty())
            s.work_dir = cfg.state_dir / "slurm";
        return make_slurm_backend(s);
    }
    if (cfg.backend != "local-mpirun" && cfg.backend != "local")
        throw Error(ErrorCode::InvalidConfig,
                    "backend \"" + cfg.backend + "\": must be local (local-mpirun) or slurm");
    return make_local_backend(cfg.shepherd.empty()
                                  ? std::vector<std::string>{cfg.self_exe.string(), "shepherd"}
                                  : cfg.shepherd);
}

} // namespace

Server::Server(ServerConfig config)
    : cfg_(std::move(config)), epoch_(std::to_string(unix_ms()) + "-" + random_hex(4)),
      started_ms_(unix_ms()), store_(cfg_.state_dir), backend_(make_backend(cfg_)),
      validator_(std::make_unique<Validator>(
          std::vector<std::string>{cfg_.self_exe.string(), "validate-model", "--serve"},
          Validator::Deadline{cfg_.validate_timeout_ms, 250,
                              std::max<std::int64_t>(cfg_.validate_timeout_ms, 3600000)})),
      ctx_(1), sock_(ctx_, zmq::socket_type::router) {}

Server::~Server() = default;

void Server::lock_state_dir() {
    const fs::path path = cfg_.state_dir / "dlsmd.lock";
    lock_fd_.reset(::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC | O_NOFOLLOW, 0600));
    if (!lock_fd_)
        throw Error(ErrorCode::Io, path.string() + ": " + std::strerror(errno));
    if (!try_lock(lock_fd_.get())) {
        const auto text = read_file_if_exists(path).value_or("");
        throw AlreadyRunning{"another dlsmd serves " + cfg_.state_dir.string() +
                             (text.empty() ? std::string() : " (" + text + ")")};
    }
}

void Server::open_socket() {
    std::string ep = cfg_.endpoint.empty() ? default_endpoint(cfg_.state_dir) : cfg_.endpoint;
    if (ep.rfind("ipc://", 0) == 0) {
        const std::string path = ep.substr(6);
        if (path.size() >= sizeof(sockaddr_un{}.sun_path)) {
            throw Error(ErrorCode::InvalidConfig,
                        "--endpoint " + ep + ": a Unix socket path has at most " +
                            std::to_string(sizeof(sockaddr_un{}.sun_path) - 1) +
                            " bytes; choose a shorter --state-dir or --endpoint");
        }
        make_private_dir(fs::path(path).parent_path());
    }
    std::string curve_public;
    if (ep.rfind("tcp://", 0) == 0) {
        if (cfg_.allow_plaintext) {
            if (!protocol::is_loopback_endpoint(ep)) {
                throw Error(
                    ErrorCode::InvalidConfig,
                    "--endpoint " + ep +
                        ": plain-text TCP (--allow-plaintext) is allowed only on a loopback "
                        "address (127.0.0.1, [::1]); drop --allow-plaintext to use CURVE");
            }
            spdlog::warn(
                "{}: plain-text TCP (--allow-plaintext): every local user can connect as {}", ep,
                cfg_.user);
        } else {
            // CURVE: the daemon's key pair (made on first start) and the ZAP handler that
            // accepts only authorised client keys (auth.hpp).
            const CurveKeyPair keys = load_or_make_key_pair(cfg_.state_dir / "server.key");
            zap_ = std::make_unique<ZapHandler>(ctx_, cfg_.state_dir / "authorized_clients");
            sock_.set(zmq::sockopt::curve_server, 1);
            sock_.set(zmq::sockopt::curve_secretkey, keys.secret_key);
            sock_.set(zmq::sockopt::zap_domain, "dlsm");
            curve_public = keys.public_key;
        }
    }
    sock_.set(zmq::sockopt::router_mandatory, 1);
    sock_.set(zmq::sockopt::maxmsgsize, protocol::kTransportMaxFrameBytes);
    sock_.set(zmq::sockopt::heartbeat_ivl, protocol::kHeartbeatIvlMs);
    sock_.set(zmq::sockopt::heartbeat_timeout, protocol::kHeartbeatTimeoutMs);
    sock_.set(zmq::sockopt::heartbeat_ttl, protocol::kHeartbeatTimeoutMs);
    sock_.set(zmq::sockopt::linger, 0);
    // High-water marks (messages per connection). Large replies are bounded in bytes by the
    // ledger (admit()); what is never refused (pongs, acknowledgements, errors: < 1 KiB each)
    // is bounded by the send HWM: at it a reply is dropped (ZMQ_ROUTER_MANDATORY: send() says
    // EAGAIN instead of dropping silently; flush() logs it). Honest clients have at most
    // kMaxWindow + a few requests in flight. The receive HWM only slows a sender down.
    sock_.set(zmq::sockopt::sndhwm, 1000);
    sock_.set(zmq::sockopt::rcvhwm, 1000);
    try {
        sock_.bind(ep);
    } catch (const zmq::error_t& e) {
        throw Error(ErrorCode::Io, "cannot listen on " + ep + ": " + e.what());
    }
    endpoint_ = sock_.get(zmq::sockopt::last_endpoint);
    if (endpoint_.rfind("ipc://", 0) == 0)
        ::chmod(endpoint_.substr(6).c_str(), 0600);
    // Line 2, with CURVE: the daemon's public key (`dlsmd info`, local clients).
    write_file_atomic(cfg_.state_dir / "endpoint",
                      endpoint_ + "\n" +
                          (curve_public.empty() ? std::string() : "curve " + curve_public + "\n"),
                      {.mode = 0600});
    const std::string info =
        json{{"pid", ::getpid()}, {"endpoint", endpoint_}, {"epoch", epoch_}}.dump();
    if (::ftruncate(lock_fd_.get(), 0) == 0)
        pwrite_all(lock_fd_.get(), info.data(), info.size(), 0, "dlsmd.lock");
}

int Server::run() {
    lock_state_dir();
    // Each connection, upload and followed attempt holds descriptors (idle jobs none): raise
    // the descriptor limit to the hard limit.
    rlimit rl{};
    if (::getrlimit(RLIMIT_NOFILE, &rl) == 0 && rl.rlim_cur < rl.rlim_max) {
        rl.rlim_cur = rl.rlim_max;
        ::setrlimit(RLIMIT_NOFILE, &rl);
    }
    inotify_.reset(::inotify_init1(IN_NONBLOCK | IN_CLOEXEC));
    if (!inotify_)
        throw Error(ErrorCode::Io, std::string("inotify_init1: ") + std::strerror(errno));
    sigset_t set;
    sigemptyset(&set);
    for (int sig : {SIGTERM, SIGINT, SIGHUP, SIGCHLD})
        sigaddset(&set, sig);
    signal_fd_.reset(::signalfd(-1, &set, SFD_NONBLOCK | SFD_CLOEXEC));
    if (!signal_fd_)
        throw Error(ErrorCode::Io, std::string("signalfd: ") + std::strerror(errno));

    // What `dlsmd info` tells of the backend (the Slurm cluster and its partitions).
    write_file_atomic(cfg_.state_dir / "backend.json", backend_->describe().dump() + "\n");
    recover();
    open_socket();
    spdlog::info("dlsmd {} listening on {} (state {}, max {} jobs, {} cores, backend {})", epoch_,
                 endpoint_, cfg_.state_dir.string(), cfg_.max_jobs, cfg_.max_cores,
                 backend_->name());
    if (cfg_.on_ready)
        cfg_.on_ready(endpoint_);

    while (!stop_) {
        // The ROUTER, inotify, signals, then the ZAP handler and the validator when present.
        std::vector<zmq::pollitem_t> items{{sock_.handle(), 0, ZMQ_POLLIN, 0},
                                           {nullptr, inotify_.get(), ZMQ_POLLIN, 0},
                                           {nullptr, signal_fd_.get(), ZMQ_POLLIN, 0}};
        if (zap_)
            items.push_back({zap_->socket().handle(), 0, ZMQ_POLLIN, 0});
        if (validator_->fd() >= 0)
            items.push_back({nullptr, validator_->fd(), ZMQ_POLLIN, 0});
        try {
            zmq::poll(items, std::chrono::milliseconds(next_timeout_ms()));
        } catch (const zmq::error_t& e) {
            if (e.num() != EINTR)
                throw;
        }
        try {
            if (zap_)
                zap_->handle_all();
            if (items[2].revents)
                handle_signals();
            if (items[1].revents)
                handle_inotify();
            for (const auto& v : validator_->poll()) {
                if (auto j = jobs_.find(v.job); j != jobs_.end())
                    validation_done(j->second, v.valid, v.message);
            }
            receive_all();
            const std::int64_t now = unix_ms();
            const bool backend_changed = backend_->tick(now);
            const bool scan = backend_changed || now >= next_scan_ms_;
            if (scan)
                next_scan_ms_ = now + 1000;
            for (auto& [id, e] : jobs_) {
                if (e.following && (e.dirty || scan))
                    check_attempt(e);
                e.dirty = false;
            }
            schedule();
            if (now >= next_housekeeping_ms_) {
                housekeeping();
                next_housekeeping_ms_ = now + 30000;
            }
            serve_parked(false);
        } catch (const std::exception& e) {
            // A failure of one step (disk full, …) is logged; the loop keeps serving.
            spdlog::error("{}", e.what());
        }
        flush();
    }
    spdlog::info("dlsmd {} stopping; running jobs keep running under their shepherds", epoch_);
    flush();
    std::error_code ec;
    fs::remove(cfg_.state_dir / "endpoint", ec);
    return 0;
}

std::int64_t Server::next_timeout_ms() const {
    const std::int64_t now = unix_ms();
    std::int64_t next = std::min(next_housekeeping_ms_, next_scan_ms_);
    for (const auto& p : parked_)
        next = std::min(next, p.deadline_ms);
    if (validator_->deadline_ms())
        next = std::min(next, validator_->deadline_ms());
    if (const std::int64_t b = backend_->next_tick_ms(); b > 0)
        next = std::min(next, b);
    for (const auto& [id, e] : jobs_) {
        if (e.pending_progress)
            next = std::min(next, e.last_progress_ms + 500);
        if (e.upload && e.upload->in_flight() > 0)
            next = std::min(next, e.upload->last_request_ms + 30000);
    }
    return std::clamp<std::int64_t>(next - now, 0, 1000);
}

// ---------------------------------------------------------------------------------------------
// Receiving

void Server::receive_all() {
    for (int n = 0; n < 256; ++n) {
        zmq::message_t id;
        if (!sock_.recv(id, zmq::recv_flags::dontwait))
            return;
        // The user of the connection: the ZAP handler's User-Id (CURVE, auth.hpp), else the
        // daemon's own user (ipc in a 0700 folder, plain-text loopback TCP). libzmq attaches
        // the connection's metadata to the frames it received, not to the routing-id frame
        // the ROUTER makes up: it is read from the first frame of the message.
        std::string user = cfg_.user, key;
        bool have_user = false;
        protocol::Frames frames;
        bool more = id.more();
        while (more) {
            zmq::message_t part;
            if (!sock_.recv(part, zmq::recv_flags::dontwait))
                break;
            more = part.more();
            if (!have_user) {
                have_user = true;
                try {
                    if (const char* u = part.gets("User-Id"); u && *u)
                        user = u;
                } catch (const zmq::error_t&) {
                }
                if (zap_) {
                    try {
                        if (const char* k = part.gets(ZapHandler::kKeyProperty); k)
                            key = k;
                    } catch (const zmq::error_t&) {
                    }
                }
            }
            // Keep at most kMaxFrames + 1 frames: enough to refuse the message as too long.
            if (frames.size() <= protocol::kMaxFrames)
                frames.push_back(part.to_string());
        }
        handle_frames(id.to_string(), user, key, frames);
    }
}

void Server::handle_frames(const std::string& routing, const std::string& user,
                           const std::string& key, protocol::Frames& frames) {
    std::optional<std::uint64_t> req;
    if (frames.size() >= 3 && frames[2].size() <= protocol::kMaxHeaderBytes) {
        req = protocol::request_id_of(json::parse(frames[2], nullptr, false));
    }
    ledger_.bind(routing, user, unix_ms());
    try {
        // CURVE: the key must still be authorised, as the same user, at every request (a key
        // removed from authorized_clients loses its open connections too).
        if (zap_ && !zap_->still_authorised(key, user)) {
            throw ProtocolError(Code::Unauthorized,
                                "client key " + (key.empty() ? std::string("(unknown)") : key) +
                                    " of user " + user + " is no longer in " +
                                    (cfg_.state_dir / "authorized_clients").string() +
                                    ": ask the daemon's administrator (`dlsmd authorize`)");
        }
        protocol::Message m = protocol::decode(frames);
        if (!protocol::is_request(m.type)) {
            throw ProtocolError(Code::UnknownType, std::string("\"") + protocol::to_string(m.type) +
                                                       "\" is not a request");
        }
        dispatch(routing, user, m);
    } catch (const ProtocolError& e) {
        spdlog::debug("refused a message: {}: {}", protocol::to_string(e.code()), e.what());
        send_error(routing, e, req);
    } catch (const Error& e) {
        spdlog::error("request failed: {}", e.what());
        send_error(routing, ProtocolError(Code::Internal, e.what()), req);
    } catch (const std::exception& e) {
        spdlog::error("request failed: {}", e.what());
        send_error(routing, ProtocolError(Code::Internal, e.what()), req);
    }
}

// ---------------------------------------------------------------------------------------------
// Sending: everything goes through the outbox, sent by flush() after the journals are synced.

void Server::admit(const std::string& routing, const std::string& user, std::int64_t reply_bytes) {
    const std::int64_t conn = ledger_.connection_bytes(routing);
    if (conn + reply_bytes > cfg_.max_unread_connection_bytes) {
        throw ProtocolError(Code::Busy,
                            "this connection has " + std::to_string(conn) +
                                " bytes of replies it has not read; with this one (up to " +
                                std::to_string(reply_bytes) +
                                ") they would exceed --max-unread-per-connection (" +
                                std::to_string(cfg_.max_unread_connection_bytes) +
                                " bytes): read the replies before asking for more");
    }
    const std::int64_t all = ledger_.user_bytes(user);
    if (all + reply_bytes > cfg_.max_unread_user_bytes) {
        throw ProtocolError(Code::Busy,
                            "the connections of " + user + " have " + std::to_string(all) +
                                " bytes of replies they have not read; with this one (up to " +
                                std::to_string(reply_bytes) +
                                ") they would exceed --max-unread-per-user (" +
                                std::to_string(cfg_.max_unread_user_bytes) +
                                " bytes): read the replies before asking for more");
    }
}

void Server::send(const std::string& routing, const protocol::Message& message) {
    Outgoing out;
    out.frames.emplace_back(routing.data(), routing.size());
    for (const auto& f : protocol::encode(message)) {
        out.frames.push_back(ledger_.frame(routing, f));
        outbox_bytes_ += f.size();
    }
    outbox_.push_back(std::move(out));
    if (outbox_bytes_ > (32u << 20))
        flush();
}

void Server::send_error(const std::string& routing, const ProtocolError& error,
                        std::optional<std::uint64_t> req, const json& extra) {
    json h = protocol::error_header(error, req);
    if (extra.is_object()) {
        for (const auto& [k, v] : extra.items())
            h[k] = v;
    }
    send(routing, protocol::Message(Type::Error, h));
}

void Server::send_chunk(const std::string& routing, const json& header, const std::string& job,
                        const std::string& path, std::int64_t offset, std::int64_t length) {
    char* buf = nullptr;
    zmq::message_t payload = ledger_.frame(routing, std::size_t(length), &buf);
    const UniqueFd dir = open_dir(store_.results_dir(job));
    read_result_chunk(dir.get(), path, offset, length, buf);
    Outgoing out;
    out.frames.emplace_back(routing.data(), routing.size());
    for (const auto& f : protocol::encode(protocol::Message(Type::Chunk, header))) {
        out.frames.push_back(ledger_.frame(routing, f));
    }
    out.frames.push_back(std::move(payload));
    outbox_bytes_ += std::size_t(length);
    outbox_.push_back(std::move(out));
    if (outbox_bytes_ > (32u << 20))
        flush();
}

void Server::flush() {
    for (auto& [id, e] : jobs_) {
        if (!e.journal)
            continue;
        if (e.journal->dirty()) {
            try {
                e.journal->sync();
            } catch (const Error& err) {
                spdlog::error("{}", err.what());
            }
        }
        e.journal->release(); // an idle job holds no descriptor (journal.hpp)
    }
    for (auto& out : outbox_) {
        try {
            const std::size_t n = out.frames.size();
            for (std::size_t i = 0; i < n; ++i) {
                const auto flags = (i + 1 < n ? zmq::send_flags::sndmore : zmq::send_flags::none) |
                                   zmq::send_flags::dontwait;
                if (!sock_.send(out.frames[i], flags)) {
                    spdlog::debug("peer queue full: a reply was dropped (the client retries)");
                    break;
                }
            }
        } catch (const zmq::error_t& e) {
            // EHOSTUNREACH: the peer has gone; nothing to do.
            spdlog::debug("reply not delivered: {}", e.what());
        }
    }
    outbox_.clear();
    outbox_bytes_ = 0;
}

// ---------------------------------------------------------------------------------------------
// Signals and children

void Server::handle_signals() {
    signalfd_siginfo si{};
    while (::read(signal_fd_.get(), &si, sizeof si) == ssize_t(sizeof si)) {
        if (si.ssi_signo == SIGCHLD) {
            reap_children();
        } else if (si.ssi_signo == SIGTERM || si.ssi_signo == SIGINT) {
            spdlog::info("signal {}: stopping", si.ssi_signo);
            stop_ = true;
        }
    }
}

void Server::reap_children() {
    while (true) {
        int st = 0;
        const pid_t pid = ::waitpid(-1, &st, WNOHANG);
        if (pid <= 0)
            return;
        // Shepherds are observed through their files; reaping them is all we do for them.
        if (!backend_->reaped(pid, st))
            validator_->reaped(pid, st);
    }
}

// ---------------------------------------------------------------------------------------------
// Recovery: jobs, events and results from disk; running attempts re-adopted.

void Server::recover() {
    std::vector<std::string> problems;
    auto loaded = store_.load_all(problems);
    for (const auto& p : problems)
        spdlog::error("job store: {} (left as it is)", p);
    for (auto& job : loaded) {
        const std::string id = job.id;
        JobEntry& e = jobs_[id];
        e.job = std::move(job);
        try {
            e.journal = std::make_unique<Journal>(store_.journal_file(id));
        } catch (const Error& err) {
            spdlog::error("job {}: {}", id, err.what());
            jobs_.erase(id);
            continue;
        }
        // Rebuild from the journal: result hashes, the offsets already journaled, the last
        // state event (to repair a crash between job.json and its event).
        std::string last_state;
        int last_state_attempt = 0;
        const int attempt = e.job.current().n;
        e.journal->for_each([&](const json& ev) {
            const std::string type = ev.value("type", std::string());
            if (type == protocol::kEventResult)
                e.results.remember(ev);
            if (type == protocol::kEventState) {
                last_state = ev.value("state", std::string());
                last_state_attempt = ev.value("attempt", 0);
            }
            if (ev.value("attempt", 0) != attempt)
                return;
            if (type == protocol::kEventProgress) {
                e.progress_offset =
                    std::max(e.progress_offset, ev.value("offset", std::int64_t(0)));
                e.last_progress = ev;
            }
            if (type == protocol::kEventLog) {
                const int s = ev.value("stream", std::string()) == "stderr" ? 1 : 0;
                e.log_offset[s] = std::max(e.log_offset[s], ev.value("offset", std::int64_t(0)));
                ++e.log_events;
            }
        });
        e.journal->release(); // one job's journal open at a time while recovering
        e.progress_offset = std::max(e.progress_offset, e.job.current().progress_start);
        if (!e.job.client.empty())
            submit_keys_[{e.job.owner, e.job.client, e.job.key}] = id;
        if (last_state != protocol::to_string(e.job.state()) || last_state_attempt != attempt) {
            append_event(e, {{"type", protocol::kEventState},
                             {"state", protocol::to_string(e.job.state())},
                             {"attempt", attempt},
                             {"message", e.job.current().message}});
        }
    }
    // Act on what each job's state says.
    for (auto& [id, e] : jobs_) {
        try {
            switch (e.job.state()) {
            case JobState::Uploading:
                e.upload = std::make_unique<Upload>(store_.input_dir(id), e.job.files);
                e.upload->last_activity_ms = unix_ms();
                if (e.upload->done())
                    start_validation(e);
                break;
            case JobState::Starting:
            case JobState::Running:
            case JobState::Cancelling: {
                const fs::path dir = store_.attempt_dir(id, e.job.current().n);
                const Observation ob = backend_->observe(dir);
                if (ob.kind == Observation::Kind::NotStarted &&
                    e.job.state() == JobState::Starting) {
                    // The launch intent was saved but no shepherd ever ran: launch it now.
                    append_event(e, {{"type", protocol::kEventNote},
                                     {"message", "dlsmd restarted: launching attempt " +
                                                     std::to_string(e.job.current().n) +
                                                     " (it had not started)"}});
                    launch(e);
                    break;
                }
                if (ob.kind == Observation::Kind::Running ||
                    ob.kind == Observation::Kind::Starting) {
                    append_event(
                        e, {{"type", protocol::kEventNote},
                            {"message",
                             "dlsmd restarted (epoch " + epoch_ + "): re-adopted attempt " +
                                 std::to_string(e.job.current().n) + " (" + ob.handle + ")"}});
                    spdlog::info("job {}: re-adopted attempt {} ({})", id, e.job.current().n,
                                 ob.handle);
                }
                if (e.job.state() == JobState::Cancelling) {
                    e.kill_after_ms = unix_ms() + std::int64_t(cfg_.cancel_grace_s * 1000);
                }
                start_following(e);
                check_attempt(e);
                break;
            }
            default:
                break;
            }
        } catch (const std::exception& err) {
            spdlog::error("job {}: recovery: {}", id, err.what());
        }
    }
    housekeeping();
    next_housekeeping_ms_ = unix_ms() + 30000;
}

// ---------------------------------------------------------------------------------------------

int run_server(const ServerConfig& config) {
    // Signals are taken by the loop's signalfd: block them before ZeroMQ starts its threads,
    // which inherit the mask.
    sigset_t set;
    sigemptyset(&set);
    for (int sig : {SIGTERM, SIGINT, SIGHUP, SIGCHLD})
        sigaddset(&set, sig);
    ::pthread_sigmask(SIG_BLOCK, &set, nullptr);
    ::signal(SIGPIPE, SIG_IGN);
    Server server(config);
    return server.run();
}

} // namespace dlsm::server
