// The SSH tunnel's bridge thread (ssh_tunnel.hpp).
#include "ssh_tunnel.hpp"

#include <fcntl.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <libssh/libssh.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "job_connection.hpp"

namespace dlsm::client {

using nlohmann::json;

namespace {

constexpr std::size_t kBuffer = 256 * 1024; // one read from either side
constexpr std::size_t kMaxToLocal =
    4 << 20; // pending bytes towards ZeroMQ before we stop reading SSH

// Opens a channel to the daemon's endpoint (tcp://HOST:PORT or ipc://PATH) on the head node.
ssh_channel open_channel(ssh_session s, const std::string& endpoint, std::string& error) {
    ssh_channel ch = ssh_channel_new(s);
    if (!ch) {
        error = std::string("cannot make a channel: ") + ssh_get_error(s);
        return nullptr;
    }
    int rc = SSH_ERROR;
    if (endpoint.rfind("tcp://", 0) == 0) {
        const std::string hp = endpoint.substr(6);
        const auto colon = hp.rfind(':');
        std::string host = hp.substr(0, colon);
        if (host.size() > 1 && host.front() == '[')
            host = host.substr(1, host.size() - 2);
        const int port = colon == std::string::npos ? 0 : std::atoi(hp.c_str() + colon + 1);
        rc = ssh_channel_open_forward(ch, host.c_str(), port, "127.0.0.1", 0);
    } else if (endpoint.rfind("ipc://", 0) == 0) {
        rc = ssh_channel_open_forward_unix(ch, endpoint.substr(6).c_str(), "127.0.0.1", 0);
    } else {
        error = "the daemon's endpoint " + endpoint + " is neither tcp:// nor ipc://";
        ssh_channel_free(ch);
        return nullptr;
    }
    if (rc != SSH_OK) {
        error = "the head node refused a channel to " + endpoint + ": " + ssh_get_error(s);
        ssh_channel_free(ch);
        return nullptr;
    }
    return ch;
}

bool write_all_blocking(ssh_channel ch, const char* data, std::size_t n) {
    while (n > 0) {
        const int w = ssh_channel_write(ch, data, std::uint32_t(std::min<std::size_t>(n, 1 << 20)));
        if (w == SSH_ERROR)
            return false;
        data += w;
        n -= std::size_t(w);
    }
    return true;
}

} // namespace

// One bridged connection: the local socket and its channel.
struct SshTunnel::Link {
    int fd = -1;
    ssh_channel ch = nullptr;
    std::string to_local;
    bool remote_eof = false;

    // Ends the link in order: EOF and close on the channel, then the local socket.
    void close() {
        if (ch) {
            ssh_channel_send_eof(ch);
            ssh_channel_close(ch);
            ssh_channel_free(ch);
            ch = nullptr;
        }
        if (fd >= 0)
            ::close(fd);
        fd = -1;
    }
    // The session is dead: only frees the channel (nothing can be sent) and closes the socket.
    void abandon() {
        if (ch)
            ssh_channel_free(ch);
        ch = nullptr;
        if (fd >= 0)
            ::close(fd);
        fd = -1;
    }
};

SshTunnel::SshTunnel(std::unique_ptr<SshSession> session, SshTarget target, SshOptions options,
                     json info, const std::string& socket_path)
    : session_(std::move(session)), target_(std::move(target)), options_(std::move(options)),
      info_(std::move(info)) {
    if (socket_path.empty()) {
        const char* tmp = std::getenv("TMPDIR");
        std::string tmpl = std::string(tmp && *tmp ? tmp : "/tmp") + "/dlsm-ssh-XXXXXX";
        if (!::mkdtemp(tmpl.data()))
            throw Error(ErrorCode::Io, "mkdtemp " + tmpl + ": " + std::strerror(errno));
        dir_ = tmpl; // mode 0700
        path_ = dir_ + "/tunnel.sock";
    } else {
        path_ = socket_path;
        ::unlink(path_.c_str()); // a dead master's socket
    }
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    if (path_.size() >= sizeof addr.sun_path)
        throw Error(ErrorCode::Io, "the socket path is too long: " + path_);
    std::memcpy(addr.sun_path, path_.c_str(), path_.size() + 1);
    listen_fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (listen_fd_ < 0 ||
        ::bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 ||
        ::chmod(path_.c_str(), 0600) != 0 || ::listen(listen_fd_, 16) != 0) {
        throw Error(ErrorCode::Io, "cannot listen on " + path_ + ": " + std::strerror(errno));
    }
    wake_fd_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
    if (wake_fd_ < 0)
        throw Error(ErrorCode::Io, std::string("eventfd: ") + std::strerror(errno));
    local_endpoint_ = "ipc://" + path_;
    thread_ = std::thread([this] { run(); });
}

SshTunnel::~SshTunnel() {
    stop_ = true;
    const std::uint64_t one = 1;
    [[maybe_unused]] const ssize_t n = ::write(wake_fd_, &one, sizeof one);
    if (thread_.joinable())
        thread_.join();
    session_.reset();
    if (listen_fd_ >= 0)
        ::close(listen_fd_);
    if (wake_fd_ >= 0)
        ::close(wake_fd_);
    ::unlink(path_.c_str());
    if (!dir_.empty())
        ::rmdir(dir_.c_str());
}

std::string SshTunnel::last_error() const {
    std::lock_guard<std::mutex> g(mu_);
    return error_;
}

json SshTunnel::info() const {
    std::lock_guard<std::mutex> g(mu_);
    return info_;
}

void SshTunnel::set_error(const std::string& e) {
    std::lock_guard<std::mutex> g(mu_);
    error_ = e;
}

// The bridge. Owns session_ and every channel; nothing else touches them while it runs. Each
// pass polls the wake-up eventfd, the listening socket, the SSH socket (when links exist) and
// every link's local socket, then accepts a new local connection and pumps every link.
void SshTunnel::run() {
    buf_.resize(kBuffer);
    bool busy = false; // data may wait in libssh's buffers: poll without waiting
    while (!stop_) {
        std::vector<pollfd> fds;
        fds.push_back({wake_fd_, POLLIN, 0});
        fds.push_back({listen_fd_, POLLIN, 0});
        if (session_ && !links_.empty())
            fds.push_back({ssh_get_fd(session_->handle()), POLLIN, 0});
        const std::size_t first_link = fds.size();
        for (const auto& l : links_)
            fds.push_back({l.fd, short(l.to_local.empty() ? POLLIN : POLLIN | POLLOUT), 0});
        const int timeout = busy ? 0 : (links_.empty() ? 1000 : 100);
        if (::poll(fds.data(), nfds_t(fds.size()), timeout) < 0 && errno != EINTR)
            break;
        if (fds[0].revents)
            break;
        busy = false;

        if (fds[1].revents & POLLIN)
            accept_local();

        // A link accepted just now has no poll entry yet: it is pumped with no events.
        bool dead = false;
        std::string why;
        for (std::size_t i = 0; i < links_.size() && !dead; ++i) {
            const short rev = first_link + i < fds.size() ? fds[first_link + i].revents : short(0);
            dead = !pump(links_[i], rev, busy, why);
        }
        if (!dead && session_ && !links_.empty() && !ssh_is_connected(session_->handle())) {
            dead = true;
            why = "the SSH connection was lost";
        }
        if (dead) {
            drop_session(why);
            continue;
        }
        std::erase_if(links_, [](const Link& l) { return l.fd < 0; });
    }
    for (auto& l : links_)
        l.close();
}

// A new local connection: only this user's processes may use the tunnel (SO_PEERCRED).
void SshTunnel::accept_local() {
    const int c = ::accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (c < 0)
        return;
    ucred cred{};
    socklen_t len = sizeof cred;
    if (::getsockopt(c, SOL_SOCKET, SO_PEERCRED, &cred, &len) != 0 || cred.uid != ::geteuid()) {
        ::close(c);
        return;
    }
    open_link(c);
}

// A channel for the local connection `fd`, reconnecting SSH first if it is gone. Two attempts:
// a failure on a session found dead, or a refused channel (the daemon may have moved), gets a
// second one. On failure `fd` is closed and the error kept for last_error().
void SshTunnel::open_link(int fd) {
    std::string error;
    for (int attempt = 0; attempt < 2; ++attempt) {
        try {
            reconnect_if_needed();
            if (ssh_channel ch = open_channel(session_->handle(), endpoint(), error)) {
                links_.push_back(Link{fd, ch, {}, false});
                set_error("");
                return;
            }
            if (!session_->connected())
                continue; // the old session was dead: a new one
            // The daemon may have moved (restarted on another port): ask again.
            refresh_info();
        } catch (const std::exception& e) {
            error = e.what();
            if (session_ && !session_->connected())
                session_.reset();
        }
    }
    set_error(error);
    ::close(fd);
}

// A new session (same host key check, same authentication) when there is none or it died,
// and the daemon's endpoint learned again over it.
void SshTunnel::reconnect_if_needed() {
    if (session_ && session_->connected())
        return;
    session_.reset();
    session_ = std::make_unique<SshSession>(target_, options_);
    ++sessions_;
    refresh_info();
}

// Asks the head node for the daemon's info (its endpoint) and keeps it.
void SshTunnel::refresh_info() {
    const json info = session_->daemon_info(options_, target_);
    std::lock_guard<std::mutex> g(mu_);
    info_ = info;
}

std::string SshTunnel::endpoint() const {
    std::lock_guard<std::mutex> g(mu_);
    return info_.value("endpoint", std::string());
}

// One pass over a link: local → head node (when its socket has events), head node → local,
// then what is pending towards ZeroMQ. Returns false when the SSH session was found lost
// (`why` says so); a link closed by either side is left with fd -1 for the caller to erase.
bool SshTunnel::pump(Link& l, short revents, bool& busy, std::string& why) {
    if (revents & (POLLIN | POLLHUP | POLLERR)) {
        const Flow flow = local_to_remote(l, busy, why);
        if (flow == Flow::SessionLost)
            return false;
        if (flow == Flow::Closed)
            return true;
    }
    if (remote_to_local(l, why) == Flow::SessionLost)
        return false;
    if (l.to_local.size() >= kMaxToLocal)
        busy = true;
    flush_to_local(l);
    if (l.remote_eof && l.to_local.empty())
        l.close(); // the daemon closed it
    return true;
}

// Local → head node: one read from the local socket, written whole to the channel.
SshTunnel::Flow SshTunnel::local_to_remote(Link& l, bool& busy, std::string& why) {
    const ssize_t n = ::read(l.fd, buf_.data(), buf_.size());
    if (n > 0) {
        if (!write_all_blocking(l.ch, buf_.data(), std::size_t(n))) {
            if (!ssh_is_connected(session_->handle())) {
                why = lost_session();
                return Flow::SessionLost;
            }
            l.close();
            return Flow::Closed;
        }
        busy = true;
    } else if (n == 0 || (errno != EAGAIN && errno != EINTR)) {
        l.close(); // ZeroMQ closed its connection
        return Flow::Closed;
    }
    return Flow::Open;
}

// Head node → local: reads the channel into the link's pending bytes, up to kMaxToLocal (the
// rest waits in libssh) or the channel's end.
SshTunnel::Flow SshTunnel::remote_to_local(Link& l, std::string& why) {
    while (l.to_local.size() < kMaxToLocal && !l.remote_eof) {
        const int n =
            ssh_channel_read_nonblocking(l.ch, buf_.data(), std::uint32_t(buf_.size()), 0);
        if (n > 0) {
            l.to_local.append(buf_.data(), std::size_t(n));
        } else if (n == 0) {
            if (ssh_channel_is_eof(l.ch))
                l.remote_eof = true;
            break;
        } else if (n == SSH_EOF) {
            l.remote_eof = true;
        } else {
            if (!ssh_is_connected(session_->handle())) {
                why = lost_session();
                return Flow::SessionLost;
            }
            l.remote_eof = true;
            break;
        }
    }
    return Flow::Open;
}

// Sends what the local socket takes now of the pending bytes; a local side that is gone
// drops them and marks the link ended.
void SshTunnel::flush_to_local(Link& l) {
    while (!l.to_local.empty()) {
        const ssize_t w = ::send(l.fd, l.to_local.data(), l.to_local.size(), MSG_NOSIGNAL);
        if (w > 0) {
            l.to_local.erase(0, std::size_t(w));
        } else {
            if (w < 0 && errno != EAGAIN && errno != EINTR) { // ZeroMQ's side is gone
                l.remote_eof = true;
                l.to_local.clear();
            }
            break;
        }
    }
}

// The session died: close every local connection (ZeroMQ reconnects), free the channels
// before the session.
void SshTunnel::drop_session(const std::string& why) {
    for (auto& l : links_)
        l.abandon();
    links_.clear();
    session_.reset();
    set_error(why);
}

std::string SshTunnel::lost_session() const {
    return std::string("the SSH connection was lost: ") + ssh_get_error(session_->handle());
}

} // namespace dlsm::client
