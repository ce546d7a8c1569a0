// The SSH tunnel's bridge thread (ssh_tunnel.hpp).
#include "ssh_tunnel.hpp"

#include <fcntl.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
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

// One bridged connection: the local socket and its channel.
struct Link {
    int fd = -1;
    ssh_channel ch = nullptr;
    std::string to_local;
    bool remote_eof = false;
};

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

SshTunnel::SshTunnel(std::unique_ptr<SshSession> session, SshTarget target, SshOptions options,
                     json info)
    : session_(std::move(session)), target_(std::move(target)), options_(std::move(options)),
      info_(std::move(info)) {
    const char* tmp = std::getenv("TMPDIR");
    std::string tmpl = std::string(tmp && *tmp ? tmp : "/tmp") + "/dlsm-ssh-XXXXXX";
    if (!::mkdtemp(tmpl.data()))
        throw Error(ErrorCode::Io, "mkdtemp " + tmpl + ": " + std::strerror(errno));
    dir_ = tmpl; // mode 0700
    const std::string path = dir_ + "/tunnel.sock";
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    if (path.size() >= sizeof addr.sun_path)
        throw Error(ErrorCode::Io, "TMPDIR is too long for a socket: " + path);
    std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);
    listen_fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (listen_fd_ < 0 ||
        ::bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 ||
        ::listen(listen_fd_, 16) != 0) {
        throw Error(ErrorCode::Io, "cannot listen on " + path + ": " + std::strerror(errno));
    }
    wake_fd_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
    if (wake_fd_ < 0)
        throw Error(ErrorCode::Io, std::string("eventfd: ") + std::strerror(errno));
    local_endpoint_ = "ipc://" + path;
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
    ::unlink((dir_ + "/tunnel.sock").c_str());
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

// The bridge. Owns session_ and every channel; nothing else touches them while it runs.
void SshTunnel::run() {
    std::vector<Link> links;
    std::vector<char> buf(kBuffer);
    const auto close_link = [](Link& l) {
        if (l.ch) {
            ssh_channel_send_eof(l.ch);
            ssh_channel_close(l.ch);
            ssh_channel_free(l.ch);
            l.ch = nullptr;
        }
        if (l.fd >= 0)
            ::close(l.fd);
        l.fd = -1;
    };
    // The session died: close every local connection (ZeroMQ reconnects), free the channels
    // before the session.
    const auto drop_session = [&](const std::string& why) {
        for (auto& l : links) {
            if (l.ch)
                ssh_channel_free(l.ch);
            l.ch = nullptr;
            if (l.fd >= 0)
                ::close(l.fd);
        }
        links.clear();
        session_.reset();
        set_error(why);
    };
    const auto endpoint = [&] {
        std::lock_guard<std::mutex> g(mu_);
        return info_.value("endpoint", std::string());
    };
    // A new local connection: a channel for it, reconnecting SSH first if it is gone.
    const auto open_link = [&](int fd) {
        std::string error;
        for (int attempt = 0; attempt < 2; ++attempt) {
            try {
                if (!session_ || !session_->connected()) {
                    session_.reset();
                    session_ = std::make_unique<SshSession>(target_, options_);
                    ++sessions_;
                    const json info = session_->daemon_info(options_, target_);
                    std::lock_guard<std::mutex> g(mu_);
                    info_ = info;
                }
                if (ssh_channel ch = open_channel(session_->handle(), endpoint(), error)) {
                    links.push_back(Link{fd, ch, {}, false});
                    set_error("");
                    return;
                }
                if (!session_->connected())
                    continue; // the old session was dead: a new one
                // The daemon may have moved (restarted on another port): ask again.
                const json info = session_->daemon_info(options_, target_);
                std::lock_guard<std::mutex> g(mu_);
                info_ = info;
            } catch (const std::exception& e) {
                error = e.what();
                if (session_ && !session_->connected())
                    session_.reset();
            }
        }
        set_error(error);
        ::close(fd);
    };

    bool busy = false; // data may wait in libssh's buffers: poll without waiting
    while (!stop_) {
        std::vector<pollfd> fds;
        fds.push_back({wake_fd_, POLLIN, 0});
        fds.push_back({listen_fd_, POLLIN, 0});
        const bool watch_ssh = session_ && !links.empty();
        if (watch_ssh)
            fds.push_back({ssh_get_fd(session_->handle()), POLLIN, 0});
        const std::size_t first_link = fds.size();
        for (const auto& l : links)
            fds.push_back({l.fd, short(l.to_local.empty() ? POLLIN : POLLIN | POLLOUT), 0});
        const int timeout = busy ? 0 : (links.empty() ? 1000 : 100);
        if (::poll(fds.data(), nfds_t(fds.size()), timeout) < 0 && errno != EINTR)
            break;
        if (fds[0].revents)
            break;
        busy = false;

        if (fds[1].revents & POLLIN) {
            const int c = ::accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
            if (c >= 0) {
                ucred cred{};
                socklen_t len = sizeof cred;
                if (::getsockopt(c, SOL_SOCKET, SO_PEERCRED, &cred, &len) != 0 ||
                    cred.uid != ::geteuid()) {
                    ::close(c); // only this user's processes may use the tunnel
                } else {
                    open_link(c);
                }
            }
        }

        bool dead = false;
        std::string why;
        for (std::size_t i = 0; i < links.size() && !dead; ++i) {
            Link& l = links[i];
            const short rev = first_link + i < fds.size() ? fds[first_link + i].revents : short(0);
            // Local → head node.
            if (rev & (POLLIN | POLLHUP | POLLERR)) {
                const ssize_t n = ::read(l.fd, buf.data(), buf.size());
                if (n > 0) {
                    if (!write_all_blocking(l.ch, buf.data(), std::size_t(n))) {
                        if (!ssh_is_connected(session_->handle())) {
                            dead = true;
                            why = std::string("the SSH connection was lost: ") +
                                  ssh_get_error(session_->handle());
                            break;
                        }
                        close_link(l);
                        continue;
                    }
                    busy = true;
                } else if (n == 0 || (errno != EAGAIN && errno != EINTR)) {
                    close_link(l); // ZeroMQ closed its connection
                    continue;
                }
            }
            // Head node → local.
            while (l.to_local.size() < kMaxToLocal && !l.remote_eof) {
                const int n =
                    ssh_channel_read_nonblocking(l.ch, buf.data(), std::uint32_t(buf.size()), 0);
                if (n > 0) {
                    l.to_local.append(buf.data(), std::size_t(n));
                } else if (n == 0) {
                    if (ssh_channel_is_eof(l.ch))
                        l.remote_eof = true;
                    break;
                } else if (n == SSH_EOF) {
                    l.remote_eof = true;
                } else {
                    if (!ssh_is_connected(session_->handle())) {
                        dead = true;
                        why = std::string("the SSH connection was lost: ") +
                              ssh_get_error(session_->handle());
                    } else {
                        l.remote_eof = true;
                    }
                    break;
                }
            }
            if (dead)
                break;
            if (l.to_local.size() >= kMaxToLocal)
                busy = true;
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
            if (l.remote_eof && l.to_local.empty())
                close_link(l); // the daemon closed it
        }
        if (!dead && session_ && !links.empty() && !ssh_is_connected(session_->handle())) {
            dead = true;
            why = "the SSH connection was lost";
        }
        if (dead) {
            drop_session(why);
            continue;
        }
        std::erase_if(links, [](const Link& l) { return l.fd < 0; });
    }
    for (auto& l : links)
        close_link(l);
}

} // namespace dlsm::client
