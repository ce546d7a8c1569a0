#pragma once
// One SSH session to a head node (libssh): the `ssh://[user@]host[:port][/STATE_DIR]` server
// syntax, the user's ssh_config (Host aliases: HostName, User, Port, IdentityFile,
// UserKnownHostsFile, ProxyJump, ConnectTimeout), jump hosts reached through direct-tcpip
// channels opened here (no `ssh` program runs), host-key verification of every hop against
// known_hosts, authentication in OpenSSH's order (agent, keys, keyboard-interactive, password;
// partial success followed), and remote commands run from an argv vector (each word quoted for
// the remote shell).
// A session is used by one thread at a time (libssh sessions are not thread-safe); the tunnel
// (ssh_tunnel.hpp) hands it to its bridge thread, which then owns it. Each jump host's session
// is owned by a thread of its own that relays the next hop's bytes (JumpRelay, in the .cpp).

#include <chrono>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

struct ssh_session_struct;
struct ssh_key_struct;

namespace dlsm::client {

// Where the head node is: parsed from `ssh://[user@]host[:port][/STATE_DIR]`.
struct SshTarget {
    std::string url;       // as given (the key of pinned daemon keys)
    std::string user;      // "" = the local user (libssh's default)
    std::string host;      // a host name, an address or a Host alias of the ssh_config
    int port = 0;          // 0 = not given: the ssh_config's Port, else 22
    std::string state_dir; // the daemon's state folder on the head node ("" = its default)
};

// Throws UsageError naming --server and the value when `url` is not of that form.
SshTarget parse_ssh_url(const std::string& url);
bool is_ssh_url(const std::string& url);

// How to reach the head node (command-line options, a saved profile).
struct SshOptions {
    bool accept_new_host_key = false;      // an unknown host key is refused unless this is set
    std::filesystem::path known_hosts;     // "" = ~/.ssh/known_hosts
    std::filesystem::path identity;        // a private key file; "" = the agent, then ~/.ssh/id_*
    std::filesystem::path passphrase_file; // the identity's passphrase (first line; owner-only
                                           // file); "" = asked on the terminal, if there is one
    std::string remote_dlsmd;              // the daemon's program on the head node ("" = dlsmd)
    int connect_timeout_s = 10;            // unless the ssh_config's ConnectTimeout says otherwise
    std::filesystem::path ssh_config;      // --ssh-config: "" = ~/.ssh/config, then
                                           // /etc/ssh/ssh_config; "none" = no file at all
    std::string jump;   // --ssh-jump: [user@]host[:port][,…] (first hop first);
                        // "" = the ssh_config's ProxyJump; "none" = direct
    bool batch = false; // --batch: never prompt (passwords, codes, passphrases)
};

// "[user@]host[:port]" of a jump host (--ssh-jump, ProxyJump). Throws UsageError naming `what`.
SshTarget parse_jump_host(const std::string& spec, const std::string& what);

// Words of a remote command line, each in single quotes ('\'' for a quote) so that the remote
// shell passes them unchanged: no word is ever interpreted by it.
std::string shell_quote(const std::vector<std::string>& argv);

class SshSession {
public:
    // Connects, verifies the host key and authenticates. Throws UsageError when the host key is
    // refused (changed: with its SHA-256 fingerprint; unknown: how to accept it) or no
    // authentication method works; Unreachable when the host cannot be reached.
    SshSession(const SshTarget& target, const SshOptions& options);
    ~SshSession();
    SshSession(const SshSession&) = delete;
    SshSession& operator=(const SshSession&) = delete;

    struct ExecResult {
        int status = -1;
        std::string out, err;
    };
    // Runs argv on the head node (through the remote user's shell, every word quoted).
    ExecResult exec(const std::vector<std::string>& argv, std::chrono::milliseconds timeout);

    // `dlsmd info` on the head node: {running, endpoint, public_key, state_dir, pid}.
    nlohmann::json daemon_info(const SshOptions& options, const SshTarget& target);
    // `dlsmd authorize USER KEY` on the head node (idempotent). Returns "" or why it failed (the
    // SSH user may not own a shared daemon: then its administrator authorises keys).
    std::string authorize_key(const SshOptions& options, const SshTarget& target,
                              const std::string& user, const std::string& key);
    // Starts a detached dlsmd on the head node (loopback TCP, CURVE); returns its output.
    std::string start_daemon(const SshOptions& options, const SshTarget& target,
                             const std::vector<std::string>& daemon_args = {});

    ssh_session_struct* handle() { return session_; }
    bool connected() const;
    std::string what() const { return where_; } // "ssh://user@host:port"

private:
    class JumpRelay;
    struct ConfigureOnly {};
    // A session configured (URL, ssh_config, options) but not connected; `jumps` receives the
    // jump hosts it must go through (--ssh-jump, else the ssh_config's ProxyJump).
    SshSession(const SshTarget& target, const SshOptions& options, std::vector<std::string>* jumps,
               ConfigureOnly);
    void configure(const SshTarget& target, const SshOptions& options,
                   std::vector<std::string>* jumps);
    // Connects (over `fd`, a relay's socket, when >= 0; libssh then uses it and this session
    // closes it), verifies the host key and authenticates.
    void login(const SshOptions& options, int fd);
    void close_all() noexcept;
    void verify_host_key(const SshOptions& options);
    void authenticate(const SshOptions& options);
    int try_keys(const SshOptions& options, std::vector<std::string>& tried);
    int try_kbdint(std::vector<std::string>& tried);
    int try_password(std::vector<std::string>& tried);
    [[noreturn]] void cannot_prompt(const SshOptions& options, const std::string& method);
    static ssh_key_struct* load_identity(const SshOptions& options); // --ssh-key, decrypted

    ssh_session_struct* session_ = nullptr;
    std::string where_;
    std::string host_; // as resolved by the ssh_config (HostName), what a previous hop reaches
    int port_ = 22;
    std::string user_;
    int fd_ = -1; // the relay socket given to libssh, -1 = libssh's own TCP connection
    bool connect_called_ = false;
    std::vector<std::unique_ptr<JumpRelay>> relays_; // first hop first
};

} // namespace dlsm::client
