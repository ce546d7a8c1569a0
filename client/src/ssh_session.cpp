// One SSH session to a head node (ssh_session.hpp).
#include "ssh_session.hpp"

#include <libssh/libssh.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>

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

namespace {

std::string target_name(const SshTarget& t) {
    return "ssh://" + (t.user.empty() ? std::string() : t.user + "@") + t.host + ":" +
           std::to_string(t.port);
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

SshSession::SshSession(const SshTarget& target, const SshOptions& options)
    : where_(target_name(target)) {
    session_ = ssh_new();
    if (!session_)
        throw Error(ErrorCode::Internal, "ssh_new failed");
    ssh_options_set(session_, SSH_OPTIONS_HOST, target.host.c_str());
    const unsigned port = unsigned(target.port);
    ssh_options_set(session_, SSH_OPTIONS_PORT, &port);
    if (!target.user.empty())
        ssh_options_set(session_, SSH_OPTIONS_USER, target.user.c_str());
    if (!options.known_hosts.empty()) {
        ssh_options_set(session_, SSH_OPTIONS_KNOWNHOSTS, options.known_hosts.c_str());
        // Only the file given: the system-wide list would be a second source of trust.
        ssh_options_set(session_, SSH_OPTIONS_GLOBAL_KNOWNHOSTS, "/dev/null");
    }
    const long timeout = options.connect_timeout_s;
    ssh_options_set(session_, SSH_OPTIONS_TIMEOUT, &timeout);
    if (ssh_connect(session_) != SSH_OK) {
        const std::string e = ssh_get_error(session_);
        ssh_free(session_);
        session_ = nullptr;
        throw Unreachable(where_ + ": cannot connect: " + e);
    }
    try {
        verify_host_key(options);
        char* user = nullptr;
        ssh_options_get(session_, SSH_OPTIONS_USER, &user);
        const std::string u = user ? user : target.user;
        if (user)
            ssh_string_free_char(user);
        authenticate(options, u);
    } catch (...) {
        ssh_disconnect(session_);
        ssh_free(session_);
        session_ = nullptr;
        throw;
    }
}

SshSession::~SshSession() {
    if (session_) {
        ssh_disconnect(session_);
        ssh_free(session_);
    }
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
    if (::isatty(STDIN_FILENO) &&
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

void SshSession::authenticate(const SshOptions& o, const std::string& user) {
    if (ssh_userauth_none(session_, nullptr) == SSH_AUTH_SUCCESS)
        return;
    std::vector<std::string> tried;
    if (!o.identity.empty()) {
        ssh_key key = load_identity(o);
        const int rc = ssh_userauth_publickey(session_, nullptr, key);
        ssh_key_free(key);
        if (rc == SSH_AUTH_SUCCESS)
            return;
        tried.push_back("the key file " + o.identity.string() + " (refused)");
    }
    const char* agent = std::getenv("SSH_AUTH_SOCK");
    if (agent && *agent) {
        if (ssh_userauth_agent(session_, nullptr) == SSH_AUTH_SUCCESS)
            return;
        tried.push_back(std::string("the agent at SSH_AUTH_SOCK=") + agent + " (no key accepted)");
    } else {
        tried.emplace_back("no agent (SSH_AUTH_SOCK is not set)");
    }
    if (o.identity.empty()) {
        if (ssh_userauth_publickey_auto(session_, nullptr, nullptr) == SSH_AUTH_SUCCESS)
            return;
        tried.emplace_back("the default keys ~/.ssh/id_* (none accepted)");
    }
    std::string list;
    for (const auto& t : tried)
        list += (list.empty() ? "" : "; ") + t;
    throw UsageError(
        where_ + ": authentication failed for user " + user + ": tried " + list +
        ". Give the right key with --ssh-key FILE or load it into the agent (ssh-add)");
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
