// One SSH session to a head node (ssh_session.hpp).
#include "ssh_session.hpp"

#include <fcntl.h>
#include <libssh/libssh.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <optional>
#include <sstream>
#include <thread>
#include <utility>

#include "job_connection.hpp"

namespace dlsm::client {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

bool is_ssh_url(const std::string& url) {
    return url.rfind("ssh://", 0) == 0;
}

SshTarget parse_ssh_url(const std::string& url) {
    const auto bad = [&](const std::string& why) {
        return UsageError("--server " + url + ": " + why +
                          " (expected ssh://[user@]host[:port][/STATE_DIR])");
    };
    if (!is_ssh_url(url))
        throw bad("not an ssh:// address");
    SshTarget t;
    t.url = url;
    std::string rest = url.substr(6);
    const auto slash = rest.find('/');
    std::string authority = rest.substr(0, slash);
    if (slash != std::string::npos) {
        t.state_dir = rest.substr(slash); // keeps the leading '/': an absolute path
        if (t.state_dir.size() > 1 && t.state_dir.back() == '/')
            t.state_dir.pop_back();
        if (t.state_dir == "/")
            t.state_dir.clear();
    }
    if (const auto at = authority.rfind('@'); at != std::string::npos) {
        t.user = authority.substr(0, at);
        authority = authority.substr(at + 1);
        if (t.user.empty())
            throw bad("empty user name");
    }
    std::string port;
    if (!authority.empty() && authority[0] == '[') { // [IPv6]:port
        const auto close = authority.find(']');
        if (close == std::string::npos)
            throw bad("unclosed '[' in the host");
        t.host = authority.substr(1, close - 1);
        const std::string after = authority.substr(close + 1);
        if (!after.empty()) {
            if (after[0] != ':')
                throw bad("unexpected \"" + after + "\" after the host");
            port = after.substr(1);
        }
    } else {
        const auto colon = authority.rfind(':');
        t.host = authority.substr(0, colon);
        if (colon != std::string::npos)
            port = authority.substr(colon + 1);
    }
    if (t.host.empty())
        throw bad("no host");
    for (char c : t.host + t.user) {
        if (static_cast<unsigned char>(c) < 0x21 || c == '\'' || c == '"' || c == '\\') {
            throw bad("the user and host may not contain spaces, quotes or control characters");
        }
    }
    if (!port.empty()) {
        if (port.size() > 5 || port.find_first_not_of("0123456789") != std::string::npos) {
            throw bad("port \"" + port + "\" is not a number in [1, 65535]");
        }
        t.port = std::stoi(port);
        if (t.port < 1 || t.port > 65535)
            throw bad("port " + port + " is not in [1, 65535]");
    }
    return t;
}

std::string shell_quote(const std::vector<std::string>& argv) {
    std::string out;
    for (const auto& word : argv) {
        if (!out.empty())
            out += ' ';
        out += '\'';
        for (char c : word) {
            if (c == '\'') {
                out += "'\\''";
            } else {
                out += c;
            }
        }
        out += '\'';
    }
    return out;
}

SshTarget parse_jump_host(const std::string& spec, const std::string& what) {
    SshTarget t;
    try {
        t = parse_ssh_url("ssh://" + spec);
    } catch (const UsageError&) {
        t.host.clear();
    }
    if (t.host.empty() || !t.state_dir.empty() || spec.find('/') != std::string::npos) {
        throw UsageError(what + " \"" + spec +
                         "\": expected [user@]host[:port] (several: separated by commas)");
    }
    t.url = "ssh://" + spec;
    return t;
}

namespace {

std::string target_name(const std::string& user, const std::string& host, int port) {
    const bool v6 = host.find(':') != std::string::npos;
    return "ssh://" + (user.empty() ? std::string() : user + "@") + (v6 ? "[" + host + "]" : host) +
           ":" + std::to_string(port);
}

// The jump hosts of libssh 0.10's ProxyJump, which its config parser turns into the
// ProxyCommand `ssh [-l USER] [-p PORT] [-J NEXT,…] -W '[%h]:%p' HOST` (config.c,
// ssh_config_parse_proxy_jump): first hop first. nullopt for any other command (a ProxyCommand
// the user wrote, which libssh runs itself).
std::optional<std::vector<std::string>> jumps_of_proxy_command(const std::string& command) {
    std::istringstream in(command);
    std::vector<std::string> w;
    for (std::string word; in >> word;)
        w.push_back(word);
    if (w.size() < 4 || w[0] != "ssh")
        return std::nullopt;
    std::string user, port, next;
    bool forward = false;
    std::size_t i = 1;
    for (; i + 1 < w.size() && w[i].size() == 2 && w[i][0] == '-'; i += 2) {
        const std::string& v = w[i + 1];
        switch (w[i][1]) {
        case 'l':
            user = v;
            break;
        case 'p':
            port = v;
            break;
        case 'J':
            next = v;
            break;
        case 'W':
            if (v != "'[%h]:%p'")
                return std::nullopt;
            forward = true;
            break;
        default:
            return std::nullopt;
        }
    }
    if (!forward || i + 1 != w.size())
        return std::nullopt;
    const std::string& host = w[i];
    std::vector<std::string> hops{(user.empty() ? "" : user + "@") +
                                  (host.find(':') != std::string::npos ? "[" + host + "]" : host) +
                                  (port.empty() ? "" : ":" + port)};
    std::istringstream rest(next);
    for (std::string hop; std::getline(rest, hop, ',');) {
        if (!hop.empty())
            hops.push_back(hop);
    }
    return hops;
}

std::vector<std::string> split_commas(const std::string& list) {
    std::vector<std::string> out;
    std::istringstream in(list);
    for (std::string item; std::getline(in, item, ',');) {
        if (!item.empty())
            out.push_back(item);
    }
    return out;
}

std::string option_text(ssh_session s, ssh_options_e what) {
    char* v = nullptr;
    if (ssh_options_get(s, what, &v) != SSH_OK || !v)
        return {};
    std::string out = v;
    ssh_string_free_char(v);
    return out;
}

// "ssh-ed25519 SHA256:…" of the server's key.
std::string fingerprint(ssh_session s) {
    ssh_key key = nullptr;
    if (ssh_get_server_publickey(s, &key) != SSH_OK)
        return "(no host key)";
    unsigned char* hash = nullptr;
    size_t len = 0;
    std::string out = ssh_key_type_to_char(ssh_key_type(key));
    if (ssh_get_publickey_hash(key, SSH_PUBLICKEY_HASH_SHA256, &hash, &len) == 0) {
        char* fp = ssh_get_fingerprint_hash(SSH_PUBLICKEY_HASH_SHA256, hash, len);
        if (fp) {
            out += std::string(" ") + fp;
            ssh_string_free_char(fp);
        }
        ssh_clean_pubkey_hash(&hash);
    }
    ssh_key_free(key);
    return out;
}

std::string known_hosts_name(const SshOptions& o) {
    return o.known_hosts.empty() ? std::string("~/.ssh/known_hosts") : o.known_hosts.string();
}

} // namespace

// A jump host's session, relaying one direct-tcpip channel (to the next hop or the target) to a
// socketpair whose other end the next session uses as its connection (SSH_OPTIONS_FD). Its
// thread owns the hop's session once started; the destructor stops it and closes the channel
// before the session.
class SshSession::JumpRelay {
public:
    JumpRelay(std::unique_ptr<SshSession> hop, const std::string& host, int port)
        : hop_(std::move(hop)) {
        const std::string to = target_name("", host, port).substr(6);
        ch_ = ssh_channel_new(hop_->handle());
        if (!ch_ || ssh_channel_open_forward(ch_, host.c_str(), port, "127.0.0.1", 0) != SSH_OK) {
            const std::string e = ssh_get_error(hop_->handle());
            if (ch_)
                ssh_channel_free(ch_);
            throw Unreachable(hop_->what() + ": the jump host did not open a connection to " + to +
                              ": " + e);
        }
        int sv[2];
        if (::socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0 ||
            (wake_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK)) < 0) {
            ssh_channel_free(ch_);
            throw Error(ErrorCode::Io, std::string("socketpair/eventfd: ") + std::strerror(errno));
        }
        inner_ = sv[0];
        outer_ = sv[1];
        ::fcntl(inner_, F_SETFL, ::fcntl(inner_, F_GETFL) | O_NONBLOCK);
        thread_ = std::thread([this] { run(); });
    }
    ~JumpRelay() {
        const std::uint64_t one = 1;
        [[maybe_unused]] const ssize_t n = ::write(wake_, &one, sizeof one);
        if (thread_.joinable())
            thread_.join();
        ssh_channel_close(ch_);
        ssh_channel_free(ch_);
        hop_.reset();
        ::close(inner_);
        if (outer_ >= 0)
            ::close(outer_);
        ::close(wake_);
    }
    JumpRelay(const JumpRelay&) = delete;
    JumpRelay& operator=(const JumpRelay&) = delete;

    // The next session's connection; the caller owns it from now on.
    int take_outer() { return std::exchange(outer_, -1); }

private:
    // The relay thread: socket → channel (blocking writes: libssh keeps reading meanwhile),
    // channel → socket through a bounded buffer (non-blocking), until either side ends; then
    // shuts the socket down so that the next session sees its connection lost.
    void run() {
        constexpr std::size_t kMax = 1 << 20;
        std::vector<char> buf(64 * 1024);
        std::string to_inner;
        bool busy = false, eof = false;
        ssh_session s = hop_->handle();
        while (true) {
            pollfd fds[3] = {{wake_, POLLIN, 0},
                             {inner_, short(to_inner.empty() ? POLLIN : POLLIN | POLLOUT), 0},
                             {ssh_get_fd(s), POLLIN, 0}};
            if (::poll(fds, 3, busy ? 0 : 100) < 0 && errno != EINTR)
                break;
            if (fds[0].revents)
                break;
            busy = false;
            if (fds[1].revents & (POLLIN | POLLHUP | POLLERR)) {
                const ssize_t n = ::read(inner_, buf.data(), buf.size());
                if (n > 0) {
                    if (!write_all(buf.data(), std::size_t(n)))
                        break;
                    busy = true;
                } else if (n == 0 || (errno != EAGAIN && errno != EINTR)) {
                    ssh_channel_send_eof(ch_);
                    break;
                }
            }
            while (!eof && to_inner.size() < kMax) {
                const int n =
                    ssh_channel_read_nonblocking(ch_, buf.data(), std::uint32_t(buf.size()), 0);
                if (n > 0) {
                    to_inner.append(buf.data(), std::size_t(n));
                    busy = true;
                    continue;
                }
                eof = n < 0 || ssh_channel_is_eof(ch_) || !ssh_is_connected(s);
                break;
            }
            while (!to_inner.empty()) {
                const ssize_t w = ::send(inner_, to_inner.data(), to_inner.size(), MSG_NOSIGNAL);
                if (w <= 0) {
                    if (w < 0 && errno != EAGAIN && errno != EINTR)
                        eof = true, to_inner.clear();
                    break;
                }
                to_inner.erase(0, std::size_t(w));
            }
            if (eof && to_inner.empty())
                break;
        }
        ::shutdown(inner_, SHUT_RDWR);
    }
    bool write_all(const char* data, std::size_t n) {
        while (n > 0) {
            const int w =
                ssh_channel_write(ch_, data, std::uint32_t(std::min<std::size_t>(n, 1 << 20)));
            if (w == SSH_ERROR)
                return false;
            data += w;
            n -= std::size_t(w);
        }
        return true;
    }

    std::unique_ptr<SshSession> hop_;
    ssh_channel ch_ = nullptr;
    int inner_ = -1, outer_ = -1, wake_ = -1;
    std::thread thread_;
};

SshSession::SshSession(const SshTarget& target, const SshOptions& options,
                       std::vector<std::string>* jumps, ConfigureOnly) {
    configure(target, options, jumps);
}

// The target through its jump hosts: each hop is configured (its own Host entry of the
// ssh_config applies), connected through the previous hop's relay, its host key checked and
// logged into like the target's, then made the relay to the next one.
SshSession::SshSession(const SshTarget& target, const SshOptions& options) {
    std::vector<std::string> jumps;
    configure(target, options, &jumps);
    try {
        SshOptions hop_options = options;
        hop_options.jump = "none";
        std::unique_ptr<SshSession> previous;
        for (const auto& spec : jumps) {
            const SshTarget ht = parse_jump_host(spec, "jump host");
            std::unique_ptr<SshSession> hop(
                new SshSession(ht, hop_options, nullptr, ConfigureOnly{}));
            hop->where_ += " (jump host)";
            int fd = -1;
            if (previous) {
                relays_.push_back(
                    std::make_unique<JumpRelay>(std::move(previous), hop->host_, hop->port_));
                fd = relays_.back()->take_outer();
            }
            hop->login(hop_options, fd);
            previous = std::move(hop);
        }
        int fd = -1;
        if (previous) {
            relays_.push_back(std::make_unique<JumpRelay>(std::move(previous), host_, port_));
            fd = relays_.back()->take_outer();
        }
        login(options, fd);
    } catch (...) {
        close_all();
        throw;
    }
}

// The URL, then the ssh_config, then the URL's explicit parts again where libssh's parser
// would let the file override them (it sets HostName and Port unconditionally; it keeps a User
// set before it), then --known-hosts. ConnectTimeout of the file overrides
// options.connect_timeout_s. A ProxyJump is taken out of libssh's hands (it would run `ssh -W`)
// and returned in `jumps`; nullptr (a jump host's own session): ignored.
void SshSession::configure(const SshTarget& target, const SshOptions& options,
                           std::vector<std::string>* jumps) {
    session_ = ssh_new();
    if (!session_)
        throw Error(ErrorCode::Internal, "ssh_new failed");
    try {
        ssh_options_set(session_, SSH_OPTIONS_HOST, target.host.c_str());
        if (!target.user.empty())
            ssh_options_set(session_, SSH_OPTIONS_USER, target.user.c_str());
        const long timeout = options.connect_timeout_s;
        ssh_options_set(session_, SSH_OPTIONS_TIMEOUT, &timeout);
        if (options.ssh_config == "none") {
            const bool process = false; // libssh reads a bool here
            ssh_options_set(session_, SSH_OPTIONS_PROCESS_CONFIG, &process);
        } else {
            const bool given = !options.ssh_config.empty();
            if (given && ::access(options.ssh_config.c_str(), R_OK) != 0) {
                throw UsageError("--ssh-config " + options.ssh_config.string() +
                                 ": cannot read it (" + std::strerror(errno) + ")");
            }
            if (ssh_options_parse_config(session_, given ? options.ssh_config.c_str() : nullptr) !=
                0) {
                throw UsageError(
                    (given ? options.ssh_config.string() : std::string("~/.ssh/config")) + ": " +
                    ssh_get_error(session_));
            }
        }
        if (target.port != 0) {
            const unsigned port = unsigned(target.port);
            ssh_options_set(session_, SSH_OPTIONS_PORT, &port);
        }
        if (!options.known_hosts.empty()) {
            ssh_options_set(session_, SSH_OPTIONS_KNOWNHOSTS, options.known_hosts.c_str());
            // Only the file given: the system-wide list would be a second source of trust.
            ssh_options_set(session_, SSH_OPTIONS_GLOBAL_KNOWNHOSTS, "/dev/null");
        }
        const auto proxy_jumps =
            jumps_of_proxy_command(option_text(session_, SSH_OPTIONS_PROXYCOMMAND));
        if (proxy_jumps || !options.jump.empty())
            ssh_options_set(session_, SSH_OPTIONS_PROXYCOMMAND, "none");
        if (jumps) {
            if (!options.jump.empty()) {
                if (options.jump != "none")
                    *jumps = split_commas(options.jump);
            } else if (proxy_jumps) {
                *jumps = *proxy_jumps;
            }
        }
        host_ = option_text(session_, SSH_OPTIONS_HOST);
        unsigned port = 22;
        ssh_options_get_port(session_, &port);
        port_ = int(port);
        user_ = option_text(session_, SSH_OPTIONS_USER);
        where_ = target_name(user_, host_, port_);
    } catch (...) {
        ssh_free(session_);
        session_ = nullptr;
        throw;
    }
}

void SshSession::login(const SshOptions& options, int fd) {
    fd_ = fd;
    if (fd >= 0)
        ssh_options_set(session_, SSH_OPTIONS_FD, &fd);
    connect_called_ = true;
    if (ssh_connect(session_) != SSH_OK)
        throw Unreachable(where_ + ": cannot connect: " + ssh_get_error(session_));
    if (user_.empty()) { // libssh's default (the local user) is known once connected
        user_ = option_text(session_, SSH_OPTIONS_USER);
        const std::string suffix = where_.substr(
            where_.find(" (") == std::string::npos ? where_.size() : where_.find(" ("));
        where_ = target_name(user_, host_, port_) + suffix;
    }
    verify_host_key(options);
    authenticate(options);
}

// The session, then the relays, last hop first. A relay socket is closed here unless libssh
// closed it already (it does on some errors, never on ssh_disconnect).
void SshSession::close_all() noexcept {
    if (session_) {
        const bool ours = fd_ >= 0 && (!connect_called_ || ssh_get_fd(session_) == fd_);
        ssh_disconnect(session_);
        ssh_free(session_);
        session_ = nullptr;
        if (ours)
            ::close(fd_);
        fd_ = -1;
    }
    while (!relays_.empty())
        relays_.pop_back();
}

SshSession::~SshSession() {
    close_all();
}

bool SshSession::connected() const {
    return session_ && ssh_is_connected(session_);
}

void SshSession::verify_host_key(const SshOptions& o) {
    const std::string fp = fingerprint(session_);
    switch (ssh_session_is_known_server(session_)) {
    case SSH_KNOWN_HOSTS_OK:
        return;
    case SSH_KNOWN_HOSTS_CHANGED:
        throw UsageError(
            where_ + ": the host key has CHANGED (the server now shows " + fp +
            "); refusing to connect. "
            "Someone may be intercepting the connection, or the key was replaced: ask the "
            "administrator, and if it was replaced remove the old entry from " +
            known_hosts_name(o));
    case SSH_KNOWN_HOSTS_OTHER:
        throw UsageError(where_ + ": " + known_hosts_name(o) +
                         " holds a key of another type for this host, the server "
                         "shows " +
                         fp + "; refusing to connect (ask the administrator)");
    case SSH_KNOWN_HOSTS_UNKNOWN:
    case SSH_KNOWN_HOSTS_NOT_FOUND:
        if (!o.accept_new_host_key) {
            throw UsageError(
                where_ + ": unknown host key " + fp + " (not in " + known_hosts_name(o) +
                "); refusing to connect. Check the fingerprint with the administrator, then pass "
                "--accept-new-host-key once to trust and record it");
        }
        if (!o.known_hosts.empty()) {
            std::error_code ec;
            fs::create_directories(o.known_hosts.parent_path(), ec);
        }
        if (ssh_session_update_known_hosts(session_) != SSH_OK) {
            throw Error(ErrorCode::Io, where_ + ": cannot record the host key in " +
                                           known_hosts_name(o) + ": " + ssh_get_error(session_));
        }
        return;
    case SSH_KNOWN_HOSTS_ERROR:
    default:
        throw UsageError(where_ + ": cannot check the host key against " + known_hosts_name(o) +
                         ": " + ssh_get_error(session_));
    }
}

namespace {

// The first line of a passphrase file, refused unless only its owner may read it (as ssh refuses
// a private key others can read).
std::string read_passphrase(const fs::path& file) {
    struct stat st {};
    if (::stat(file.c_str(), &st) != 0) {
        throw UsageError("--ssh-key-passphrase-file " + file.string() + ": cannot read it (" +
                         std::strerror(errno) + ")");
    }
    if ((st.st_mode & 077) != 0) {
        char mode[8];
        std::snprintf(mode, sizeof mode, "%04o", unsigned(st.st_mode & 07777));
        throw UsageError("--ssh-key-passphrase-file " + file.string() + ": mode " + mode +
                         " lets others read the passphrase; make it readable by its owner only "
                         "(chmod 600)");
    }
    std::ifstream in(file);
    std::string line;
    if (!in || !std::getline(in, line)) {
        throw UsageError("--ssh-key-passphrase-file " + file.string() +
                         ": cannot read a first line");
    }
    if (!line.empty() && line.back() == '\r')
        line.pop_back();
    return line;
}

// libssh's passphrase prompt (ssh_pki_import_privkey_file): on the terminal, without echo.
int ask_passphrase(const char* prompt, char* buf, size_t len, int echo, int verify, void*) {
    return ssh_getpass(prompt, buf, len, echo, verify);
}

} // namespace

// --ssh-key: the key as it is, or decrypted with the passphrase of --ssh-key-passphrase-file, or
// with one typed on the terminal (only when stdin is one).
ssh_key_struct* SshSession::load_identity(const SshOptions& o) {
    const std::string name = "--ssh-key " + o.identity.string();
    if (::access(o.identity.c_str(), R_OK) != 0) {
        throw UsageError(name + ": cannot read the private key (" + std::strerror(errno) + ")");
    }
    ssh_key key = nullptr;
    if (!o.passphrase_file.empty()) {
        const std::string pass = read_passphrase(o.passphrase_file);
        if (ssh_pki_import_privkey_file(o.identity.c_str(), pass.c_str(), nullptr, nullptr, &key) !=
            SSH_OK) {
            throw UsageError(name + ": cannot read the private key with the passphrase of " +
                             o.passphrase_file.string() +
                             " (wrong passphrase, or not a private key)");
        }
        return key;
    }
    if (ssh_pki_import_privkey_file(o.identity.c_str(), nullptr, nullptr, nullptr, &key) == SSH_OK)
        return key;
    if (!o.batch && ::isatty(STDIN_FILENO) &&
        ssh_pki_import_privkey_file(o.identity.c_str(), nullptr, ask_passphrase, nullptr, &key) ==
            SSH_OK) {
        return key;
    }
    throw UsageError(
        name +
        ": cannot read the private key (not a private key, or protected by a passphrase: then "
        "give it with --ssh-key-passphrase-file FILE, type it on a terminal, or add the key to "
        "the agent with ssh-add and leave out --ssh-key)");
}

namespace {

// Asks on the controlling terminal (/dev/tty, not stdin: stdin may be a pipe of data), echo off
// unless `echo`; `text` (the server's name and instruction) is shown first. Echo is turned off
// before the prompt is written, so a prompt on the terminal means typing is not echoed.
// nullopt when there is no terminal.
std::optional<std::string> ask_terminal(const std::string& text, const std::string& prompt,
                                        bool echo) {
    const int fd = ::open("/dev/tty", O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (fd < 0)
        return std::nullopt;
    termios old{};
    const bool restore = !echo && ::tcgetattr(fd, &old) == 0;
    if (restore) {
        termios quiet = old;
        quiet.c_lflag &= ~tcflag_t(ECHO);
        quiet.c_lflag |= ECHONL;
        ::tcsetattr(fd, TCSANOW, &quiet);
    }
    const std::string out = text + prompt;
    [[maybe_unused]] const ssize_t w = ::write(fd, out.data(), out.size());
    std::string line;
    char c = 0;
    while (line.size() < 4096) {
        const ssize_t n = ::read(fd, &c, 1);
        if (n < 0 && errno == EINTR)
            continue;
        if (n <= 0 || c == '\n')
            break;
        line += c;
    }
    if (restore)
        ::tcsetattr(fd, TCSANOW, &old);
    ::close(fd);
    if (!line.empty() && line.back() == '\r')
        line.pop_back();
    return line;
}

bool has_terminal() {
    const int fd = ::open("/dev/tty", O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (fd < 0)
        return false;
    ::close(fd);
    return true;
}

void wipe(std::string& secret) {
    std::fill(secret.begin(), secret.end(), '\0');
    secret.clear();
}

std::string methods_text(int methods) {
    std::string out;
    const auto add = [&](int bit, const char* name) {
        if (methods & bit)
            out += (out.empty() ? "" : ", ") + std::string(name);
    };
    add(SSH_AUTH_METHOD_PUBLICKEY, "publickey");
    add(SSH_AUTH_METHOD_INTERACTIVE, "keyboard-interactive");
    add(SSH_AUTH_METHOD_PASSWORD, "password");
    add(SSH_AUTH_METHOD_GSSAPI_MIC, "gssapi-with-mic");
    add(SSH_AUTH_METHOD_HOSTBASED, "hostbased");
    return out.empty() ? std::string("none") : out;
}

} // namespace

[[noreturn]] void SshSession::cannot_prompt(const SshOptions& o, const std::string& method) {
    throw UsageError(where_ + ": the server asks for " + method + " (a password or a one-time " +
                     "code) and " +
                     (o.batch ? std::string("--batch never prompts")
                              : std::string("there is no terminal (/dev/tty) to ask on")) +
                     "; log in with a key the server accepts alone (--ssh-key, ssh-add), or run "
                     "the command on a terminal");
}

// OpenSSH's order: the agent, then the key file (--ssh-key, else the ssh_config's IdentityFile
// and ~/.ssh/id_*). Returns libssh's result of the last attempt.
int SshSession::try_keys(const SshOptions& o, std::vector<std::string>& tried) {
    int rc = SSH_AUTH_DENIED;
    const char* agent = std::getenv("SSH_AUTH_SOCK");
    if (agent && *agent) {
        rc = ssh_userauth_agent(session_, nullptr);
        if (rc == SSH_AUTH_SUCCESS || rc == SSH_AUTH_PARTIAL || rc == SSH_AUTH_ERROR)
            return rc;
        tried.push_back(std::string("the agent at SSH_AUTH_SOCK=") + agent + " (no key accepted)");
    } else {
        tried.emplace_back("no agent (SSH_AUTH_SOCK is not set)");
    }
    if (!o.identity.empty()) {
        ssh_key key = load_identity(o);
        rc = ssh_userauth_publickey(session_, nullptr, key);
        ssh_key_free(key);
        if (rc != SSH_AUTH_DENIED)
            return rc;
        tried.push_back("the key file " + o.identity.string() + " (refused)");
    } else {
        rc = ssh_userauth_publickey_auto(session_, nullptr, nullptr);
        if (rc != SSH_AUTH_DENIED)
            return rc;
        tried.emplace_back("the ssh_config's IdentityFile and ~/.ssh/id_* (none accepted)");
    }
    return rc;
}

// Keyboard-interactive: every prompt shown as the server words it (after its name and
// instruction), answered from the terminal, echo as the server asks (off for secrets).
int SshSession::try_kbdint(std::vector<std::string>& tried) {
    int rc = ssh_userauth_kbdint(session_, nullptr, nullptr);
    for (int round = 0; rc == SSH_AUTH_INFO && round < 16; ++round) {
        std::string text;
        const std::string name = ssh_userauth_kbdint_getname(session_);
        const std::string instruction = ssh_userauth_kbdint_getinstruction(session_);
        if (!name.empty())
            text += name + "\n";
        if (!instruction.empty())
            text += instruction + "\n";
        const int n = ssh_userauth_kbdint_getnprompts(session_);
        for (int i = 0; i < n; ++i) {
            char echo = 0;
            const char* prompt = ssh_userauth_kbdint_getprompt(session_, unsigned(i), &echo);
            auto answer =
                ask_terminal(i == 0 ? text : std::string(), prompt ? prompt : "", echo != 0);
            if (!answer)
                return SSH_AUTH_DENIED;
            ssh_userauth_kbdint_setanswer(session_, unsigned(i), answer->c_str());
            wipe(*answer);
        }
        rc = ssh_userauth_kbdint(session_, nullptr, nullptr);
    }
    if (rc == SSH_AUTH_DENIED)
        tried.emplace_back("keyboard-interactive (refused)");
    return rc;
}

// A password, asked as OpenSSH asks it; three tries, as its NumberOfPasswordPrompts.
int SshSession::try_password(std::vector<std::string>& tried) {
    int rc = SSH_AUTH_DENIED;
    for (int attempt = 0; attempt < 3 && rc == SSH_AUTH_DENIED; ++attempt) {
        auto pw = ask_terminal(attempt == 0 ? std::string()
                                            : std::string("Permission denied, please try again.\n"),
                               user_ + "@" + host_ + "'s password: ", false);
        if (!pw)
            break;
        rc = ssh_userauth_password(session_, nullptr, pw->c_str());
        wipe(*pw);
    }
    if (rc == SSH_AUTH_DENIED)
        tried.emplace_back("a password (refused)");
    return rc;
}

// Each method the server still lists is tried once, in OpenSSH's order; a partial success
// (AuthenticationMethods publickey,keyboard-interactive) asks the server again what it wants
// next. Methods that prompt fail at once under --batch or without a terminal.
void SshSession::authenticate(const SshOptions& o) {
    int rc = ssh_userauth_none(session_, nullptr);
    if (rc == SSH_AUTH_SUCCESS)
        return;
    std::vector<std::string> tried;
    bool keys = false, kbdint = false, password = false;
    int methods = 0;
    while (rc != SSH_AUTH_SUCCESS) {
        if (rc == SSH_AUTH_ERROR)
            throw Unreachable(where_ + ": authentication failed: " + ssh_get_error(session_));
        if (rc == SSH_AUTH_PARTIAL)
            tried.emplace_back("(accepted; the server asks for more)");
        methods = ssh_userauth_list(session_, nullptr);
        if ((methods & SSH_AUTH_METHOD_PUBLICKEY) && !keys) {
            keys = true;
            rc = try_keys(o, tried);
        } else if ((methods & SSH_AUTH_METHOD_INTERACTIVE) && !kbdint) {
            if (o.batch || !has_terminal())
                cannot_prompt(o, "keyboard-interactive");
            kbdint = true;
            rc = try_kbdint(tried);
        } else if ((methods & SSH_AUTH_METHOD_PASSWORD) && !password) {
            if (o.batch || !has_terminal())
                cannot_prompt(o, "password");
            password = true;
            rc = try_password(tried);
        } else {
            break;
        }
    }
    if (rc == SSH_AUTH_SUCCESS)
        return;
    std::string list;
    for (const auto& t : tried)
        list += (list.empty() ? "" : "; ") + t;
    throw UsageError(where_ + ": authentication failed for user " + user_ + ": tried " + list +
                     " (the server accepts: " + methods_text(methods) +
                     "). Give the right key with --ssh-key FILE or load it into the agent "
                     "(ssh-add)");
}

SshSession::ExecResult SshSession::exec(const std::vector<std::string>& argv,
                                        std::chrono::milliseconds timeout) {
    const std::string command = shell_quote(argv);
    ssh_channel ch = ssh_channel_new(session_);
    if (!ch)
        throw Unreachable(where_ + ": cannot open a channel: " + ssh_get_error(session_));
    struct Closer {
        ssh_channel ch;
        ~Closer() {
            ssh_channel_close(ch);
            ssh_channel_free(ch);
        }
    } closer{ch};
    if (ssh_channel_open_session(ch) != SSH_OK ||
        ssh_channel_request_exec(ch, command.c_str()) != SSH_OK) {
        throw Unreachable(where_ + ": cannot run " + command + ": " + ssh_get_error(session_));
    }
    ExecResult r;
    const auto deadline = Clock::now() + timeout;
    char buf[16384];
    while (true) {
        bool any = false;
        for (int is_err = 0; is_err < 2; ++is_err) {
            const int n = ssh_channel_read_timeout(ch, buf, sizeof buf, is_err, is_err ? 0 : 100);
            if (n == SSH_ERROR)
                throw Unreachable(where_ + ": " + command + ": " + ssh_get_error(session_));
            if (n > 0) {
                (is_err ? r.err : r.out).append(buf, std::size_t(n));
                any = true;
            }
        }
        if (!any && ssh_channel_is_eof(ch))
            break;
        if (Clock::now() > deadline) {
            throw Unreachable(where_ + ": " + command + " did not finish within " +
                              std::to_string(timeout.count() / 1000) + " s");
        }
    }
    r.status = ssh_channel_get_exit_status(ch);
    return r;
}

namespace {

std::vector<std::string> dlsmd_argv(const SshOptions& o, const SshTarget& t,
                                    std::vector<std::string> args) {
    std::vector<std::string> argv{o.remote_dlsmd};
    argv.insert(argv.end(), args.begin(), args.end());
    if (!t.state_dir.empty()) {
        argv.emplace_back("--state-dir");
        argv.push_back(t.state_dir);
    }
    return argv;
}

std::string first_line(const std::string& s) {
    std::string l = s.substr(0, s.find('\n'));
    return l.empty() ? std::string("(no output)") : l;
}

} // namespace

json SshSession::daemon_info(const SshOptions& o, const SshTarget& t) {
    const auto r = exec(dlsmd_argv(o, t, {"info"}), std::chrono::seconds(30));
    if (r.status == 127) {
        throw UsageError(where_ + ": there is no " + o.remote_dlsmd + " on the head node (" +
                         first_line(r.err) + "); give its path with --remote-dlsmd PATH");
    }
    std::istringstream in(r.out);
    std::string line, last;
    while (std::getline(in, line)) {
        if (!line.empty())
            last = line;
    }
    json info = json::parse(last, nullptr, false);
    if (r.status != 0 || !info.is_object()) {
        throw Error(ErrorCode::Io, where_ + ": `" + o.remote_dlsmd + " info` failed (exit status " +
                                       std::to_string(r.status) +
                                       "): " + first_line(r.err + r.out));
    }
    return info;
}

std::string SshSession::authorize_key(const SshOptions& o, const SshTarget& t,
                                      const std::string& user, const std::string& key) {
    // `--`: a Z85 key may begin with '-' and must not be read as an option.
    std::vector<std::string> argv = dlsmd_argv(o, t, {"authorize"});
    argv.emplace_back("--");
    argv.push_back(user);
    argv.push_back(key);
    const auto r = exec(argv, std::chrono::seconds(30));
    return r.status == 0 ? std::string() : first_line(r.err + r.out);
}

std::string SshSession::start_daemon(const SshOptions& o, const SshTarget& t,
                                     const std::vector<std::string>& daemon_args) {
    std::vector<std::string> args{"--endpoint", "tcp://127.0.0.1:*"};
    args.insert(args.end(), daemon_args.begin(), daemon_args.end());
    const auto r = exec(dlsmd_argv(o, t, args), std::chrono::seconds(60));
    if (r.status != 0 && r.status != 3) { // 3: another dlsmd already serves the state folder
        throw Error(ErrorCode::Io, where_ + ": could not start " + o.remote_dlsmd +
                                       " (exit status " + std::to_string(r.status) +
                                       "): " + first_line(r.err + r.out));
    }
    return r.out + r.err;
}

} // namespace dlsm::client
