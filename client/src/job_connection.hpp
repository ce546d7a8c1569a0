#pragma once
// The client's side of the dlsm protocol (docs/PROTOCOL.md): one DEALER socket to dlsmd, request
// ids, replies matched to requests, errors turned into exceptions, reconnection, and finding
// (or starting) the local daemon. Used by every job command (job_*.cpp).

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli_support.hpp"
#include "dlsm/protocol/endpoint.hpp"
#include "dlsm/protocol/protocol.hpp"
#include "ssh_session.hpp"

#include <zmq.hpp>

namespace CLI {
class App;
}

namespace dlsm::client {

class SshTunnel;
using Ms = std::chrono::milliseconds;

// An `error` reply. Codes a user can cause (unknown job, invalid state, bad model …) are
// UsageErrors (exit 2); `internal` is reported by run_app with exit 1 through DaemonFailure.
class RemoteError : public UsageError {
public:
    RemoteError(protocol::Code code, const std::string& message, nlohmann::json header)
        : UsageError(message), code_(code), header_(std::move(header)) {}
    protocol::Code code() const { return code_; }
    const nlohmann::json& header() const { return header_; }

private:
    protocol::Code code_;
    nlohmann::json header_;
};

// No reply in time (daemon down, network gone).
class Unreachable : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

// Where the daemon is and whether the client may start it.
struct ServerOptions {
    // --server ENDPOINT: tcp://HOST:PORT, ipc://PATH, ssh://[user@]host[:port][/STATE_DIR], or
    // the name of a profile in CONFIG_DIR/servers.json; "" = the local daemon
    std::string server;
    bool no_start = false;           // --no-start or DLSM_NO_AUTOSTART=1: never start a daemon
    std::filesystem::path state_dir; // the local daemon's state folder (default_state_dir())
    SshOptions ssh;                  // ssh:// servers
    bool start_remote = false; // `dlsm server start`: start a dlsmd on the head node if none runs
    // Options for a dlsmd this client starts (`dlsm server start --backend slurm`); fixed
    // words only, never a user's free text.
    std::vector<std::string> daemon_args;
    std::string server_key; // --server-key Z85: the daemon's CURVE public key (tcp:// servers)
    bool plaintext = false; // --plaintext: no CURVE on a loopback tcp:// server
    // `dlsm connect` (the master itself): its tunnel listens on this control socket; "" = a
    // command that uses a running master for its server if there is one.
    std::filesystem::path control_socket;
};
// Adds --server and --no-start to a subcommand.
void add_server_options(CLI::App& cmd, ServerOptions& options);

// `dlsm connect`'s private folder: $DLSM_CONTROL_DIR, else $XDG_RUNTIME_DIR/dlsm, else
// /tmp/dlsm-UID; made 0700 if missing. Throws UsageError unless it is a real folder (not a
// link) owned by this user that only this user may enter.
std::filesystem::path control_dir();
// The control socket of a `dlsm connect` master for `server` (an ssh:// URL) and, beside it,
// SOCKET.json: {pid, until, endpoint, public_key} (mode 0600).
std::filesystem::path control_socket_path(const std::string& server);
// True when a master accepts connections on `socket` (a refused or missing socket is stale).
bool master_alive(const std::filesystem::path& socket);

// $DLSM_STATE_DIR, else $XDG_STATE_HOME/dlsm, else ~/.local/state/dlsm (the daemon's default).
using protocol::default_state_dir;
// dlsmd: $DLSM_DAEMON, next to dlsm, ../server/dlsmd (build tree), else PATH.
std::filesystem::path find_daemon_program();
// dlsm-solve: next to dlsm, ../solver/dlsm-solve (build tree), else PATH.
std::filesystem::path find_solver_program();

// A received message whose payload stays in ZeroMQ's frames (no copy): message.payload is
// empty, payload(i) views frame 3 + i.
struct Incoming {
    protocol::Message message;
    std::vector<zmq::message_t> frames;
    std::size_t payloads() const { return frames.size() > 3 ? frames.size() - 3 : 0; }
    std::string_view payload(std::size_t i) const {
        const auto& f = frames.at(3 + i);
        return {static_cast<const char*>(f.data()), f.size()};
    }
};

class Connection {
public:
    // The first ping of a new socket waits this long for the pong (ms).
    static constexpr int kFirstPingMs = 5000;
    // Dropped CURVE handshakes after which a key given by hand (not pinned) is taken to be
    // wrong, before kFirstPingMs has passed.
    static constexpr int kWrongKeyDrops = 2;

    explicit Connection(ServerOptions options);
    ~Connection();
    Connection(const Connection&) = delete;
    Connection& operator=(const Connection&) = delete;

    // Makes sure a daemon answers a ping (starting the local one when allowed) and returns its
    // pong header. Throws Unreachable with a message saying what to do.
    nlohmann::json connect();
    // ssh://: the daemon's info as the tunnel last learned it ({} without a tunnel of ours).
    nlohmann::json ssh_info() const;
    // The server address after the profile was applied (an ssh:// URL for ssh servers).
    const std::string& server() const { return options_.server; }
    // Sends a request and waits for the reply with the same `req`; other messages that arrive
    // meanwhile go to on_push (dropped if unset). Throws RemoteError for an `error` reply,
    // Unreachable after `timeout`.
    protocol::Message call(protocol::Type type, nlohmann::json header, Ms timeout = Ms(10000),
                           std::vector<std::string> payload = {});
    // Low level: send without waiting; receive the next message (nullopt on timeout). Throws
    // Unreachable when the connection drops (a reply in flight would be lost: the caller asks
    // again, with the same idempotency key).
    std::uint64_t send(protocol::Type type, nlohmann::json header,
                       std::vector<std::string> payload = {});
    std::optional<protocol::Message> receive(Ms timeout);
    std::optional<Incoming> receive_incoming(Ms timeout);
    // Closes the socket and connects again (re-reading the local daemon's endpoint; starting it
    // when allowed). Throws Unreachable when it does not answer.
    nlohmann::json reconnect();

    const std::string& endpoint() const { return endpoint_; }
    const std::string& epoch() const { return epoch_; }
    // The client id sent with idempotency keys: user@host.
    const std::string& client_id() const { return client_id_; }
    // A fresh idempotency key.
    static std::string new_key();

    std::function<void(protocol::Message&)> on_push;

private:
    void open_socket();
    nlohmann::json connect_ssh();
    bool use_master(); // a `dlsm connect` master for this server: the DEALER goes through it
    protocol::Message first_ping();
    nlohmann::json open_and_greet(const std::function<std::string()>& no_answer);
    void setup_curve(const std::string& server_key);
    std::optional<std::string> resolve_endpoint() const;
    std::string local_daemon_key() const;
    bool local_daemon_running() const;
    void start_local_daemon();

    ServerOptions options_;
    std::unique_ptr<zmq::context_t> ctx_;
    std::unique_ptr<zmq::socket_t> sock_;
    std::unique_ptr<zmq::socket_t> monitor_; // the socket's disconnect events
    std::string endpoint_, epoch_, client_id_;
    std::string socket_endpoint_;  // where the DEALER connects (the tunnel's local side for ssh://)
    std::string curve_server_key_; // "" = plain text
    // curve_server_key_ came from --server-key (or a profile) and is not pinned yet: pinned
    // once the daemon answers over CURVE with it, never before (a wrong key would lock the
    // user out with "key CHANGED").
    bool unverified_key_ = false;
    int handshake_drops_ = 0;     // CURVE handshakes the peer dropped during the first ping
    std::string authorize_error_; // why `dlsmd authorize` over SSH failed, if it did
    std::uint64_t next_req_ = 1;
    bool first_ping_ = false;
    std::unique_ptr<SshTunnel> tunnel_; // ssh:// servers
};

// Raises the RemoteError of an `error` reply.
[[noreturn]] void throw_remote(const protocol::Message& error);

// Exit code of `watch`, `fetch --follow` for a job's final state: completed 0, failed 1,
// rejected 2, cancelled 3.
int exit_code_of_state(const std::string& state);

} // namespace dlsm::client
