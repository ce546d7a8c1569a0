// The client's connection to dlsmd (job_connection.hpp).
#include "job_connection.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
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

#include "dlsm/base/hash.hpp"
#include "dlsm/base/hex.hpp"
#include "dlsm/protocol/curve_keys.hpp"
#include "job_keys.hpp"
#include "job_process.hpp"
#include "ssh_tunnel.hpp"

namespace dlsm::client {

namespace fs = std::filesystem;
using nlohmann::json;
using protocol::Type;

namespace {

std::string local_user() {
    if (const char* u = std::getenv("USER"); u && *u)
        return u;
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
        const bool ok = (c >= '0' && c <= '9') || (c >= 'a' && c <= 'z') ||
                        (c >= 'A' && c <= 'Z') || c == '.' || c == '_' || c == ':' || c == '@' ||
                        c == '-';
        if (!ok)
            c = '_';
    }
    return s.substr(0, 128);
}

fs::path find_program(const char* env, const char* name, const char* build_dir) {
    if (env) {
        if (const char* e = std::getenv(env); e && *e)
            return e;
    }
    if (auto p = find_companion(name, build_dir))
        return *p;
    throw Error(ErrorCode::Io, std::string("cannot find ") + name + " (next to dlsm, in ../" +
                                   build_dir + "/ or in PATH)" +
                                   (env ? std::string("; set ") + env : std::string()));
}

} // namespace

void add_server_options(CLI::App& cmd, ServerOptions& o) {
    cmd.add_option(
        "--server", o.server,
        "daemon: tcp://HOST:PORT, ipc://PATH, ssh://[user@]host[:port][/STATE_DIR] or a profile "
        "name (servers.json); default: the local dlsmd, started on demand");
    cmd.add_flag("--no-start", o.no_start, "never start a local daemon (also DLSM_NO_AUTOSTART=1)");
    cmd.add_flag("--accept-new-host-key", o.ssh.accept_new_host_key,
                 "ssh://: trust and record the head node's host key if known_hosts has none (never "
                 "a changed one)");
    cmd.add_option("--ssh-key", o.ssh.identity,
                   "ssh://: private key file (default: the agent, then ~/.ssh/id_*)");
    cmd.add_option("--ssh-key-passphrase-file", o.ssh.passphrase_file,
                   "ssh://: file whose first line is the --ssh-key file's passphrase (readable by "
                   "its owner only; "
                   "default: asked on the terminal)");
    cmd.add_option("--known-hosts", o.ssh.known_hosts,
                   "ssh://: known_hosts file (default ~/.ssh/known_hosts)");
    cmd.add_option("--ssh-config", o.ssh.ssh_config,
                   "ssh://: ssh_config file for Host aliases (HostName, User, Port, IdentityFile, "
                   "UserKnownHostsFile, ProxyJump, ConnectTimeout), as ssh -F; \"none\": no file "
                   "(default ~/.ssh/config, then /etc/ssh/ssh_config)");
    cmd.add_option("--ssh-jump", o.ssh.jump,
                   "ssh://: jump hosts [user@]host[:port][,...], first hop first, as ssh -J "
                   "(default: the ssh_config's ProxyJump; \"none\": direct)");
    cmd.add_flag("--batch", o.ssh.batch,
                 "ssh://: never prompt for a password, a one-time code or a passphrase: fail at "
                 "once instead (scripts, cron)");
    cmd.add_option("--remote-dlsmd", o.ssh.remote_dlsmd,
                   "ssh://: the dlsmd program on the head node (default dlsmd)");
    cmd.add_option("--server-key", o.server_key,
                   "tcp://: the daemon's CURVE public key (Z85; else the pinned one)");
    cmd.add_flag("--plaintext", o.plaintext,
                 "tcp://: no CURVE (only for a daemon on loopback started with --allow-plaintext)");
}

fs::path find_daemon_program() {
    return find_program("DLSM_DAEMON", "dlsmd", "server");
}
fs::path find_solver_program() {
    return find_program("DLSM_SOLVER", "dlsm-solve", "solver");
}

[[noreturn]] void throw_remote(const protocol::Message& m) {
    const std::string code_name = m.header.value("code", std::string("internal"));
    const auto code = protocol::code_from_string(code_name).value_or(protocol::Code::Internal);
    const std::string message = m.header.value("message", std::string("(no message)"));
    if (code == protocol::Code::Internal)
        throw Error(ErrorCode::Io, "dlsmd failed: " + message);
    throw RemoteError(code, message + " [" + code_name + "]", m.header);
}

int exit_code_of_state(const std::string& state) {
    if (state == "completed")
        return 0;
    if (state == "rejected")
        return 2;
    if (state == "cancelled")
        return 3;
    return 1;
}

// ---------------------------------------------------------------------------------------------

Connection::Connection(ServerOptions options) : options_(std::move(options)) {
    if (options_.state_dir.empty())
        options_.state_dir = default_state_dir();
    apply_profile(options_);
    if (options_.ssh.remote_dlsmd.empty())
        options_.ssh.remote_dlsmd = "dlsmd";
    if (const char* e = std::getenv("DLSM_NO_AUTOSTART"); e && std::string(e) == "1")
        options_.no_start = true;
    client_id_ = key_safe(local_user() + "@" + hostname());
    ctx_ = std::make_unique<zmq::context_t>(1);
}

json Connection::ssh_info() const {
    return tunnel_ ? tunnel_->info() : json::object();
}

Connection::~Connection() {
    monitor_.reset();
    sock_.reset();
    ctx_.reset();
    tunnel_.reset();
}

std::string Connection::new_key() {
    return random_hex(16);
}

std::string Connection::local_daemon_key() const {
    std::ifstream in(options_.state_dir / "endpoint");
    std::string line;
    while (std::getline(in, line)) {
        if (line.rfind("curve ", 0) == 0)
            return line.substr(6);
    }
    return {};
}

std::optional<std::string> Connection::resolve_endpoint() const {
    if (!options_.server.empty())
        return options_.server;
    std::ifstream in(options_.state_dir / "endpoint");
    std::string ep;
    if (in && std::getline(in, ep) && !ep.empty())
        return ep;
    return std::nullopt;
}

bool Connection::local_daemon_running() const {
    const fs::path lock = options_.state_dir / "dlsmd.lock";
    const int fd = ::open(lock.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0)
        return false;
    const bool free = ::flock(fd, LOCK_SH | LOCK_NB) == 0;
    ::close(fd);
    return !free;
}

void Connection::start_local_daemon() {
    const fs::path dlsmd = find_daemon_program();
    // dlsmd detaches by itself (own session) and exits once it listens.
    std::vector<std::string> argv{dlsmd.string(), "--state-dir", options_.state_dir.string()};
    argv.insert(argv.end(), options_.daemon_args.begin(), options_.daemon_args.end());
    const ProcessResult r = run_and_capture(argv);
    if (r.status != 0 && r.status != 3) {
        throw Unreachable(
            "could not start the local daemon (" + dlsmd.string() +
            "): " + (r.output.empty() ? "exit status " + std::to_string(r.status) : r.output));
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
    if (!curve_server_key_.empty()) {
        const CurveKeyPair mine = client_key_pair();
        sock_->set(zmq::sockopt::curve_serverkey, curve_server_key_);
        sock_->set(zmq::sockopt::curve_publickey, mine.public_key);
        sock_->set(zmq::sockopt::curve_secretkey, mine.secret_key);
    }
    // Disconnects are reported on an inproc PAIR socket (libzmq's socket monitor).
    static std::atomic<int> monitors{0};
    const std::string addr = "inproc://dlsm-monitor-" + std::to_string(monitors++);
    if (zmq_socket_monitor(sock_->handle(), addr.c_str(),
                           ZMQ_EVENT_DISCONNECTED | ZMQ_EVENT_HANDSHAKE_FAILED_AUTH |
                               ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL |
                               ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL) != 0) {
        throw Error(ErrorCode::Internal, "zmq_socket_monitor failed");
    }
    monitor_ = std::make_unique<zmq::socket_t>(*ctx_, zmq::socket_type::pair);
    monitor_->set(zmq::sockopt::linger, 0);
    monitor_->connect(addr);
    try {
        sock_->connect(socket_endpoint_.empty() ? endpoint_ : socket_endpoint_);
    } catch (const zmq::error_t& e) {
        throw UsageError("--server " + endpoint_ + ": " + e.what() +
                         " (expected tcp://HOST:PORT or ipc://PATH)");
    }
}

void Connection::setup_curve(const std::string& server_key) {
    if (!is_z85_key(server_key)) {
        throw UsageError("--server-key " + server_key +
                         ": not a CURVE public key (40 Z85 characters)");
    }
    curve_server_key_ = server_key;
}

fs::path control_dir() {
    fs::path dir;
    if (const char* e = std::getenv("DLSM_CONTROL_DIR"); e && *e) {
        dir = e;
    } else if (const char* x = std::getenv("XDG_RUNTIME_DIR"); x && *x && fs::is_directory(x)) {
        dir = fs::path(x) / "dlsm";
    } else {
        dir = "/tmp/dlsm-" + std::to_string(::geteuid());
    }
    if (::mkdir(dir.c_str(), 0700) != 0 && errno != EEXIST)
        throw UsageError(dir.string() +
                         ": cannot make the control folder: " + std::strerror(errno));
    struct stat st {};
    if (::lstat(dir.c_str(), &st) != 0 || !S_ISDIR(st.st_mode) || st.st_uid != ::geteuid() ||
        (st.st_mode & 077) != 0) {
        throw UsageError(dir.string() +
                         ": the control folder must be a folder of this user with mode 0700 "
                         "(another user could reach a logged-in SSH session through it)");
    }
    return dir;
}

fs::path control_socket_path(const std::string& server) {
    return control_dir() / (sha256_hex(server).substr(0, 24) + ".sock");
}

bool master_alive(const fs::path& socket) {
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    const std::string p = socket.string();
    if (p.size() >= sizeof addr.sun_path)
        return false;
    std::memcpy(addr.sun_path, p.c_str(), p.size() + 1);
    const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (fd < 0)
        return false;
    const bool ok = ::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0;
    ::close(fd);
    return ok;
}

// A `dlsm connect` master for this server: no SSH login of our own, the DEALER connects to the
// master's control socket (its tunnel). CURVE with the key the master learned over SSH (and
// pinned). A dead master's files are removed and false returned: the caller logs in itself.
bool Connection::use_master() {
    if (!options_.control_socket.empty())
        return false;
    const fs::path sock = control_socket_path(options_.server);
    const fs::path info_file = sock.string() + ".json";
    if (!fs::exists(info_file))
        return false;
    if (!master_alive(sock)) {
        std::error_code ec;
        fs::remove(sock, ec);
        fs::remove(info_file, ec);
        return false;
    }
    std::ifstream in(info_file);
    const json info = json::parse(in, nullptr, false);
    if (!info.is_object())
        return false;
    const std::string remote = info.value("endpoint", std::string());
    if (remote.rfind("tcp://", 0) == 0 && !options_.plaintext)
        setup_curve(info.value("public_key", std::string()));
    endpoint_ = options_.server;
    socket_endpoint_ = "ipc://" + sock.string();
    return true;
}

// ssh://: one SSH session (host key, authentication), `dlsmd info` on the head node for the
// daemon's endpoint and public key (pinned on first use), then the tunnel (ssh_tunnel.hpp). A
// reconnect keeps the tunnel: its thread makes a new SSH session when the old one has dropped.
json Connection::connect_ssh() {
    if (!tunnel_ && use_master()) {
        return open_and_greet([&] {
            return "no answer from dlsmd through the `dlsm connect` master of " + options_.server +
                   " (" + socket_endpoint_ + ")";
        });
    }
    if (!tunnel_) {
        const SshTarget target = parse_ssh_url(options_.server);
        auto session = std::make_unique<SshSession>(target, options_.ssh);
        json info = session->daemon_info(options_.ssh, target);
        if (!info.value("running", false)) {
            const std::string where = session->what() + " (state folder " +
                                      info.value("state_dir", std::string("(default)")) + ")";
            if (!options_.start_remote) {
                throw Unreachable("no dlsmd is running on " + where +
                                  "; start one with `dlsm server start --server " +
                                  options_.server + "`");
            }
            session->start_daemon(options_.ssh, target, options_.daemon_args);
            info = session->daemon_info(options_.ssh, target);
            if (!info.value("running", false))
                throw Unreachable("the dlsmd started on " + where + " is not running");
        }
        const std::string remote = info.value("endpoint", std::string());
        if (remote.rfind("tcp://", 0) == 0 && !options_.plaintext) {
            // CURVE: the key learned over the authenticated SSH session, pinned on first use.
            const std::string key = info.value("public_key", std::string());
            if (key.empty()) {
                throw UsageError(
                    options_.server + ": the daemon listens on " + remote +
                    " but has no CURVE key (started with --allow-plaintext?); pass --plaintext");
            }
            const bool first_use = !pinned_daemon_key(options_.server);
            pin_daemon_key(options_.server, key);
            setup_curve(key);
            // The SSH user is authenticated: on first use (and by `server start`) the client's
            // key is authorised as that user, if the SSH user may (it owns the daemon).
            if ((first_use || options_.start_remote) &&
                !info.value("user", std::string()).empty()) {
                authorize_error_ =
                    session->authorize_key(options_.ssh, target, info.value("user", std::string()),
                                           client_key_pair().public_key);
            }
        }
        tunnel_ = std::make_unique<SshTunnel>(std::move(session), target, options_.ssh, info,
                                              options_.control_socket.string());
    }
    endpoint_ = options_.server;
    socket_endpoint_ = tunnel_->local_endpoint();
    return open_and_greet([&] {
        const std::string why = tunnel_->last_error();
        return "no answer from dlsmd through " + options_.server +
               (why.empty() ? std::string(" (is it running?)") : ": " + why);
    });
}

json Connection::connect() {
    if (is_ssh_url(options_.server))
        return connect_ssh();
    const bool local = options_.server.empty();
    if (local && !local_daemon_running()) {
        if (options_.no_start) {
            throw Unreachable("no dlsmd is running for " + options_.state_dir.string() +
                              "; start one with `dlsm server start`");
        }
        start_local_daemon();
    }
    const auto ep = resolve_endpoint();
    if (!ep) {
        throw Unreachable("the local dlsmd has not published its endpoint in " +
                          (options_.state_dir / "endpoint").string());
    }
    endpoint_ = *ep;
    curve_server_key_.clear();
    unverified_key_ = false;
    if (endpoint_.rfind("tcp://", 0) == 0 && !options_.plaintext) {
        // CURVE: --server-key, else the key pinned for this address, else (the local daemon)
        // the key it published in STATE_DIR/endpoint. A loopback daemon with no known key is
        // spoken to in plain text (it must have been started with --allow-plaintext).
        std::string key = options_.server_key;
        if (key.empty() && local)
            key = local_daemon_key();
        if (key.empty())
            key = pinned_daemon_key(endpoint_).value_or("");
        if (!key.empty()) {
            setup_curve(key);
            if (!options_.server_key.empty()) {
                // A given key must agree with a pinned one; it is pinned only once the daemon
                // has answered over CURVE with it (below).
                check_daemon_key(endpoint_, key);
                unverified_key_ = !pinned_daemon_key(endpoint_);
            }
        } else if (!protocol::is_loopback_endpoint(endpoint_)) {
            throw UsageError(
                "--server " + endpoint_ +
                ": the daemon's CURVE public key is unknown: give --server-key KEY "
                "(`dlsmd info` on its machine prints it) or reach it with ssh://, which learns it");
        }
    }
    json pong = open_and_greet([&] {
        if (unverified_key_) {
            // A CURVE server whose key is not the one given drops the handshake without a
            // word (ZeroMQ reports only that the connection closed): the likeliest cause.
            return "no answer from dlsmd at " + endpoint_ +
                   (handshake_drops_ > 0
                        ? " (it closed the connection during the CURVE handshake " +
                              std::to_string(handshake_drops_) + " times)"
                        : " within " + std::to_string(kFirstPingMs / 1000) + " s") +
                   ": wrong server key? --server-key " + curve_server_key_ +
                   " is not pinned for this address and may not be this daemon's public key "
                   "(`dlsmd info` on "
                   "its machine prints it); nothing was pinned";
        }
        return "no answer from dlsmd at " + endpoint_ +
               (local ? " (is it stuck? see " + (options_.state_dir / "dlsmd.log").string() + ")"
                : curve_server_key_.empty()
                    ? " (is it running? is the address right? a CURVE daemon needs --server-key)"
                : handshake_drops_ > 0
                    ? " (it closed the connection during the CURVE handshake " +
                          std::to_string(handshake_drops_) +
                          " times: has the daemon's key changed? `dlsmd info` on its machine "
                          "prints it)"
                    : " (is it running? is the address right? is this client's key, `dlsm keys "
                      "show`, in the daemon's authorized_clients?)");
    });
    if (unverified_key_) {
        // The pong came over CURVE with this key: the daemon holds its secret half.
        pin_daemon_key(endpoint_, curve_server_key_);
        unverified_key_ = false;
    }
    return pong;
}

// A new socket and its first ping; the daemon's epoch is kept. No answer: Unreachable with
// `no_answer()` as its message.
json Connection::open_and_greet(const std::function<std::string()>& no_answer) {
    open_socket();
    try {
        const auto pong = first_ping();
        epoch_ = pong.header.value("epoch", std::string());
        return pong.header;
    } catch (const Unreachable&) {
        throw Unreachable(no_answer());
    }
}

// The first ping of a new socket. A dropped connection is not final yet (ZeroMQ tries again
// within 100 ms): a security handshake that fails, which a disconnect may precede, is what
// this is waiting to tell apart from a daemon that does not answer.
protocol::Message Connection::first_ping() {
    first_ping_ = true;
    handshake_drops_ = 0;
    try {
        auto pong = call(Type::Ping, json::object(), Ms(kFirstPingMs));
        first_ping_ = false;
        return pong;
    } catch (...) {
        first_ping_ = false;
        throw;
    }
}

json Connection::reconnect() {
    monitor_.reset();
    sock_.reset();
    return connect();
}

std::uint64_t Connection::send(Type type, json header, std::vector<std::string> payload) {
    if (!sock_)
        throw Unreachable("not connected");
    const std::uint64_t req = next_req_++;
    header["req"] = req;
    const auto frames =
        protocol::encode(protocol::Message(type, std::move(header), std::move(payload)));
    for (std::size_t i = 0; i < frames.size(); ++i) {
        const auto flags = i + 1 < frames.size() ? zmq::send_flags::sndmore : zmq::send_flags::none;
        sock_->send(zmq::buffer(frames[i]), flags);
    }
    return req;
}

std::optional<protocol::Message> Connection::receive(Ms timeout) {
    auto in = receive_incoming(timeout);
    if (!in)
        return std::nullopt;
    for (std::size_t i = 0; i < in->payloads(); ++i)
        in->message.payload.emplace_back(in->payload(i));
    return std::move(in->message);
}

std::optional<Incoming> Connection::receive_incoming(Ms timeout) {
    if (!sock_)
        throw Unreachable("not connected");
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (true) {
        const auto left =
            std::chrono::duration_cast<Ms>(deadline - std::chrono::steady_clock::now());
        zmq::pollitem_t items[2] = {{sock_->handle(), 0, ZMQ_POLLIN, 0},
                                    {monitor_->handle(), 0, ZMQ_POLLIN, 0}};
        zmq::poll(items, 2, std::max(left, Ms(0)));
        if (items[1].revents & ZMQ_POLLIN) {
            std::vector<zmq::message_t> event;
            if (zmq::recv_multipart(*monitor_, std::back_inserter(event),
                                    zmq::recv_flags::dontwait) &&
                !event.empty() && event[0].size() >= 2) {
                std::uint16_t id = 0;
                std::memcpy(&id, event[0].data(), sizeof id);
                if (id == ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL && first_ping_ &&
                    !curve_server_key_.empty()) {
                    // The peer closed the connection before the CURVE handshake completed:
                    // what a CURVE server does with a HELLO for another server key (libzmq
                    // 4.3 sends the client no ERROR then). Twice in a row with a key not
                    // verified yet: give up now rather than after the first ping's timeout.
                    if (++handshake_drops_ >= kWrongKeyDrops && unverified_key_) {
                        throw Unreachable("the CURVE handshake was dropped");
                    }
                }
                if (id == ZMQ_EVENT_DISCONNECTED && !first_ping_) {
                    throw Unreachable("the connection to dlsmd at " + endpoint_ + " was lost");
                }
                if (id == ZMQ_EVENT_HANDSHAKE_FAILED_AUTH) {
                    throw UsageError(
                        "dlsmd at " + endpoint_ + " refused this client: its CURVE key " +
                        client_key_pair().public_key +
                        " is not in the daemon's authorized_clients (" +
                        (authorize_error_.empty()
                             ? std::string("ask its administrator: `dlsmd authorize -- USER KEY`")
                             : "authorising it over SSH failed: " + authorize_error_) +
                        ")");
                }
                if (id == ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL) {
                    throw UsageError(
                        "dlsmd at " + endpoint_ + " refused the connection: " +
                        (curve_server_key_.empty()
                             ? std::string(
                                   "it requires CURVE (give --server-key KEY, or use ssh://)")
                             : std::string(
                                   "security handshake failed (wrong --server-key? a plain-text "
                                   "daemon?)")));
                }
            }
            continue;
        }
        if (!(items[0].revents & ZMQ_POLLIN))
            return std::nullopt;
        Incoming in;
        if (!zmq::recv_multipart(*sock_, std::back_inserter(in.frames), zmq::recv_flags::dontwait))
            continue;
        std::vector<std::string_view> views;
        for (const auto& f : in.frames)
            views.emplace_back(static_cast<const char*>(f.data()), f.size());
        try {
            in.message = protocol::decode(views, false);
            return in;
        } catch (const protocol::ProtocolError&) {
            // Not a message of this protocol version: ignored.
        }
        if (std::chrono::steady_clock::now() >= deadline)
            return std::nullopt;
    }
}

protocol::Message Connection::call(Type type, json header, Ms timeout,
                                   std::vector<std::string> payload) {
    const std::uint64_t req = send(type, std::move(header), std::move(payload));
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (true) {
        const auto left =
            std::chrono::duration_cast<Ms>(deadline - std::chrono::steady_clock::now());
        if (left <= Ms(0))
            break;
        auto m = receive(left);
        if (!m)
            break;
        const auto r = protocol::request_id_of(m->header);
        if (r && *r == req) {
            if (m->type == Type::Error)
                throw_remote(*m);
            return std::move(*m);
        }
        if (on_push)
            on_push(*m);
    }
    throw Unreachable("no reply from dlsmd at " + endpoint_ + " within " +
                      std::to_string(timeout.count() / 1000) + " s");
}

} // namespace dlsm::client
