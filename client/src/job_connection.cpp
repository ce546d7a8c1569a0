// The client's connection to dlsmd (job_connection.hpp).
#include "job_connection.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/random.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <thread>

#include <CLI/CLI.hpp>
#include <zmq_addon.hpp>

#include "job_process.hpp"

namespace dlsm::client {

namespace fs = std::filesystem;
using nlohmann::json;
using protocol::Type;

namespace {

std::string local_user() {
    if (const char* u = std::getenv("USER"); u && *u) return u;
    return "uid" + std::to_string(::getuid());
}

std::string hostname() {
    char buf[256] = {};
    ::gethostname(buf, sizeof buf - 1);
    return buf[0] ? buf : "localhost";
}

// A key-safe rendering ([A-Za-z0-9._:@-]) of user@host.
std::string key_safe(std::string s) {
    for (char& c : s) {
        const bool ok = (c >= '0' && c <= '9') || (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') ||
                        c == '.' || c == '_' || c == ':' || c == '@' || c == '-';
        if (!ok) c = '_';
    }
    return s.substr(0, 128);
}

fs::path exe_dir() {
    std::error_code ec;
    return fs::read_symlink("/proc/self/exe", ec).parent_path();
}

fs::path find_program(const char* env, const char* name, const char* build_dir) {
    if (env) {
        if (const char* e = std::getenv(env); e && *e) return e;
    }
    const fs::path dir = exe_dir();
    for (const fs::path& p : {dir / name, dir / ".." / build_dir / name}) {
        if (::access(p.c_str(), X_OK) == 0) return fs::weakly_canonical(p);
    }
    if (auto p = find_in_path(name)) return *p;
    throw Error(ErrorCode::Io, std::string("cannot find ") + name + " (next to dlsm, in ../" + build_dir +
                                   "/ or in PATH)" + (env ? std::string("; set ") + env : std::string()));
}

} // namespace

void add_server_options(CLI::App& cmd, ServerOptions& o) {
    cmd.add_option("--server", o.server,
                   "daemon endpoint (tcp://HOST:PORT or ipc://PATH); default: the local dlsmd, started "
                   "on demand");
    cmd.add_flag("--no-start", o.no_start, "never start a local daemon (also DLSM_NO_AUTOSTART=1)");
}

fs::path default_state_dir() {
    if (const char* d = std::getenv("DLSM_STATE_DIR"); d && *d) return d;
    if (const char* x = std::getenv("XDG_STATE_HOME"); x && *x) return fs::path(x) / "dlsm";
    const char* home = std::getenv("HOME");
    return fs::path(home && *home ? home : "/tmp") / ".local" / "state" / "dlsm";
}

fs::path find_daemon_program() { return find_program("DLSM_DAEMON", "dlsmd", "server"); }
fs::path find_solver_program() { return find_program("DLSM_SOLVER", "dlsm-solve", "solver"); }

[[noreturn]] void throw_remote(const protocol::Message& m) {
    const std::string code_name = m.header.value("code", std::string("internal"));
    const auto code = protocol::code_from_string(code_name).value_or(protocol::Code::Internal);
    const std::string message = m.header.value("message", std::string("(no message)"));
    if (code == protocol::Code::Internal) throw Error(ErrorCode::Io, "dlsmd failed: " + message);
    throw RemoteError(code, message + " [" + code_name + "]", m.header);
}

int exit_code_of_state(const std::string& state) {
    if (state == "completed") return 0;
    if (state == "rejected") return 2;
    if (state == "cancelled") return 3;
    return 1;
}

// ---------------------------------------------------------------------------------------------

Connection::Connection(ServerOptions options) : options_(std::move(options)) {
    if (options_.state_dir.empty()) options_.state_dir = default_state_dir();
    if (const char* e = std::getenv("DLSM_NO_AUTOSTART"); e && std::string(e) == "1") options_.no_start = true;
    client_id_ = key_safe(local_user() + "@" + hostname());
    ctx_ = std::make_unique<zmq::context_t>(1);
}

Connection::~Connection() {
    monitor_.reset();
    sock_.reset();
    ctx_.reset();
}

std::string Connection::new_key() {
    unsigned char b[16];
    if (::getrandom(b, sizeof b, 0) != ssize_t(sizeof b)) {
        throw Error(ErrorCode::Io, "getrandom failed");
    }
    static const char* hex = "0123456789abcdef";
    std::string s;
    for (unsigned char c : b) {
        s += hex[c >> 4];
        s += hex[c & 15];
    }
    return s;
}

std::optional<std::string> Connection::resolve_endpoint() const {
    if (!options_.server.empty()) return options_.server;
    std::ifstream in(options_.state_dir / "endpoint");
    std::string ep;
    if (in && std::getline(in, ep) && !ep.empty()) return ep;
    return std::nullopt;
}

bool Connection::local_daemon_running() const {
    const fs::path lock = options_.state_dir / "dlsmd.lock";
    const int fd = ::open(lock.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) return false;
    const bool free = ::flock(fd, LOCK_SH | LOCK_NB) == 0;
    ::close(fd);
    return !free;
}

void Connection::start_local_daemon() {
    const fs::path dlsmd = find_daemon_program();
    // dlsmd detaches by itself (own session) and exits once it listens.
    const ProcessResult r = run_and_capture({dlsmd.string(), "--state-dir", options_.state_dir.string()});
    if (r.status != 0 && r.status != 3) {
        throw Unreachable("could not start the local daemon (" + dlsmd.string() + "): " +
                          (r.output.empty() ? "exit status " + std::to_string(r.status) : r.output));
    }
}

void Connection::open_socket() {
    sock_ = std::make_unique<zmq::socket_t>(*ctx_, zmq::socket_type::dealer);
    sock_->set(zmq::sockopt::linger, 0);
    sock_->set(zmq::sockopt::maxmsgsize, protocol::kTransportMaxFrameBytes);
    sock_->set(zmq::sockopt::heartbeat_ivl, protocol::kHeartbeatIvlMs);
    sock_->set(zmq::sockopt::heartbeat_timeout, protocol::kHeartbeatTimeoutMs);
    sock_->set(zmq::sockopt::heartbeat_ttl, protocol::kHeartbeatTimeoutMs);
    sock_->set(zmq::sockopt::reconnect_ivl, 100);
    sock_->set(zmq::sockopt::reconnect_ivl_max, 2000);
    sock_->set(zmq::sockopt::sndhwm, 10000);
    sock_->set(zmq::sockopt::rcvhwm, 10000);
    // Disconnects are reported on an inproc PAIR socket (libzmq's socket monitor).
    static std::atomic<int> monitors{0};
    const std::string addr = "inproc://dlsm-monitor-" + std::to_string(monitors++);
    if (zmq_socket_monitor(sock_->handle(), addr.c_str(), ZMQ_EVENT_DISCONNECTED) != 0) {
        throw Error(ErrorCode::Internal, "zmq_socket_monitor failed");
    }
    monitor_ = std::make_unique<zmq::socket_t>(*ctx_, zmq::socket_type::pair);
    monitor_->set(zmq::sockopt::linger, 0);
    monitor_->connect(addr);
    try {
        sock_->connect(endpoint_);
    } catch (const zmq::error_t& e) {
        throw UsageError("--server " + endpoint_ + ": " + e.what() + " (expected tcp://HOST:PORT or ipc://PATH)");
    }
}

json Connection::connect() {
    const bool local = options_.server.empty();
    if (local && !local_daemon_running()) {
        if (options_.no_start) {
            throw Unreachable("no dlsmd is running for " + options_.state_dir.string() +
                              "; start one with `dlsm server start` (or drop --no-start)");
        }
        start_local_daemon();
    }
    const auto ep = resolve_endpoint();
    if (!ep) {
        throw Unreachable("the local dlsmd has not published its endpoint in " +
                          (options_.state_dir / "endpoint").string());
    }
    endpoint_ = *ep;
    open_socket();
    try {
        const auto pong = call(Type::Ping, json::object(), Ms(5000));
        epoch_ = pong.header.value("epoch", std::string());
        return pong.header;
    } catch (const Unreachable&) {
        throw Unreachable("no answer from dlsmd at " + endpoint_ +
                          (local ? " (is it stuck? see " + (options_.state_dir / "dlsmd.log").string() + ")"
                                 : " (is it running? is the address right?)"));
    }
}

json Connection::reconnect() {
    monitor_.reset();
    sock_.reset();
    return connect();
}

std::uint64_t Connection::send(Type type, json header, std::vector<std::string> payload) {
    if (!sock_) throw Unreachable("not connected");
    const std::uint64_t req = next_req_++;
    header["req"] = req;
    const auto frames = protocol::encode(protocol::Message(type, std::move(header), std::move(payload)));
    for (std::size_t i = 0; i < frames.size(); ++i) {
        const auto flags = i + 1 < frames.size() ? zmq::send_flags::sndmore : zmq::send_flags::none;
        sock_->send(zmq::buffer(frames[i]), flags);
    }
    return req;
}

std::optional<protocol::Message> Connection::receive(Ms timeout) {
    auto in = receive_incoming(timeout);
    if (!in) return std::nullopt;
    for (std::size_t i = 0; i < in->payloads(); ++i) in->message.payload.emplace_back(in->payload(i));
    return std::move(in->message);
}

std::optional<Incoming> Connection::receive_incoming(Ms timeout) {
    if (!sock_) throw Unreachable("not connected");
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (true) {
        const auto left = std::chrono::duration_cast<Ms>(deadline - std::chrono::steady_clock::now());
        zmq::pollitem_t items[2] = {{sock_->handle(), 0, ZMQ_POLLIN, 0}, {monitor_->handle(), 0, ZMQ_POLLIN, 0}};
        zmq::poll(items, 2, std::max(left, Ms(0)));
        if (items[1].revents & ZMQ_POLLIN) {
            std::vector<zmq::message_t> event;
            if (zmq::recv_multipart(*monitor_, std::back_inserter(event), zmq::recv_flags::dontwait) &&
                !event.empty() && event[0].size() >= 2) {
                std::uint16_t id = 0;
                std::memcpy(&id, event[0].data(), sizeof id);
                if (id == ZMQ_EVENT_DISCONNECTED) {
                    throw Unreachable("the connection to dlsmd at " + endpoint_ + " was lost");
                }
            }
            continue;
        }
        if (!(items[0].revents & ZMQ_POLLIN)) return std::nullopt;
        Incoming in;
        if (!zmq::recv_multipart(*sock_, std::back_inserter(in.frames), zmq::recv_flags::dontwait)) continue;
        std::vector<std::string_view> views;
        for (const auto& f : in.frames) views.emplace_back(static_cast<const char*>(f.data()), f.size());
        try {
            in.message = protocol::decode(views, false);
            return in;
        } catch (const protocol::ProtocolError&) {
            // Not a message of this protocol version: ignored.
        }
        if (std::chrono::steady_clock::now() >= deadline) return std::nullopt;
    }
}

protocol::Message Connection::call(Type type, json header, Ms timeout, std::vector<std::string> payload) {
    const std::uint64_t req = send(type, std::move(header), std::move(payload));
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (true) {
        const auto left = std::chrono::duration_cast<Ms>(deadline - std::chrono::steady_clock::now());
        if (left <= Ms(0)) break;
        auto m = receive(left);
        if (!m) break;
        const auto r = protocol::request_id_of(m->header);
        if (r && *r == req) {
            if (m->type == Type::Error) throw_remote(*m);
            return std::move(*m);
        }
        if (on_push) on_push(*m);
    }
    throw Unreachable("no reply from dlsmd at " + endpoint_ + " within " +
                      std::to_string(timeout.count() / 1000) + " s");
}

} // namespace dlsm::client
