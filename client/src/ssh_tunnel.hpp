#pragma once
// The client's ZeroMQ connection through SSH: a thread that owns the SSH session bridges a
// local socket to the daemon's endpoint on the head node (direct-tcpip to its loopback port,
// or direct-streamlocal to its Unix socket). ZeroMQ cannot speak over a libssh channel, so
// the DEALER connects to the local side: a Unix socket in a fresh 0700 folder (no other local
// user can reach it) that accepts only this process's user (SO_PEERCRED).
//
// Each accepted local connection gets its own channel. When the SSH session drops, every local
// connection is closed (ZeroMQ notices and reconnects with its back-off); the next connection
// makes a new session (same host key check, same authentication) and asks the head node for
// the daemon's endpoint again, which may have changed if the daemon was restarted.

#include <atomic>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "ssh_session.hpp"

namespace dlsm::client {

class SshTunnel {
public:
    // Takes over `session` (already authenticated) and the daemon's `info` (its endpoint);
    // starts the bridge thread. Throws Error(Io) when the local socket cannot be made.
    // `socket_path`: listen there (mode 0600; the caller made its folder private: `dlsm
    // connect`'s control socket) instead of in a fresh 0700 folder; removed by the destructor.
    SshTunnel(std::unique_ptr<SshSession> session, SshTarget target, SshOptions options,
              nlohmann::json info, const std::string& socket_path = {});
    ~SshTunnel();
    SshTunnel(const SshTunnel&) = delete;
    SshTunnel& operator=(const SshTunnel&) = delete;

    // ipc://…/tunnel.sock: where the DEALER connects.
    const std::string& local_endpoint() const { return local_endpoint_; }
    // The latest failure of the bridge ("" if none): why a reconnect does not get through.
    std::string last_error() const;
    // The daemon's info as last learned over SSH.
    nlohmann::json info() const;
    // Sessions opened so far (1 + reconnects).
    int sessions() const { return sessions_; }

private:
    struct Link; // one bridged connection: a local socket and its channel
    // What one step of the bridge left of a link.
    enum class Flow {
        Open,        // nothing changed, or data moved
        Closed,      // the link was closed (by either side)
        SessionLost, // the SSH session is gone: every link must be dropped
    };

    // The bridge thread's loop and its steps; only that thread calls them.
    void run();
    void accept_local();
    void open_link(int fd);
    void reconnect_if_needed();
    void refresh_info();
    std::string endpoint() const;
    bool pump(Link& link, short revents, bool& busy, std::string& why);
    Flow local_to_remote(Link& link, bool& busy, std::string& why);
    Flow remote_to_local(Link& link, std::string& why);
    void flush_to_local(Link& link);
    void drop_session(const std::string& why);
    std::string lost_session() const;
    void set_error(const std::string& e);

    std::unique_ptr<SshSession> session_; // owned by the bridge thread once it runs
    SshTarget target_;
    SshOptions options_;
    nlohmann::json info_;
    std::string dir_, path_, local_endpoint_; // dir_: "" when the caller gave the path
    int listen_fd_ = -1;
    int wake_fd_ = -1; // eventfd: stop
    std::atomic<bool> stop_{false};
    std::atomic<int> sessions_{1};
    mutable std::mutex mu_; // error_, info_
    std::string error_;
    std::vector<Link> links_; // the bridge thread's
    std::vector<char> buf_;   // the bridge thread's: one read from either side
    std::thread thread_;
};

} // namespace dlsm::client
