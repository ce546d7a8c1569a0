#pragma once
// Support of the remote tests (tests/remote): a real OpenSSH sshd started on a loopback port
// with a generated host key and a generated user key (no fixed port: a free port is picked by
// binding port 0, and sshd's own "Server listening" line is waited for; a lost race is retried
// with another port), an ssh-agent, a client configuration folder with a CURVE key pair, a
// throw-away local user with a password, and the client run on a pseudo-terminal that the test
// types into. Like tests/integration, everything waits on conditions with deadlines, never on
// sleeps.
#include <netinet/in.h>
#include <poll.h>
#include <pty.h>
#include <sys/socket.h>
#include <sys/un.h>

#include <set>

#include "../support/ports.hpp"
#include "dlsm/protocol/curve_keys.hpp"
#include "support.hpp"

namespace dlsm::rtest {

using namespace dlsm::itest;

inline Result run(const std::vector<std::string>& argv, const fs::path& scratch,
                  const std::vector<std::string>& env = {}, milliseconds timeout = seconds(60)) {
    static std::atomic<int> n{0};
    Proc p(argv, scratch / ("run-" + std::to_string(n++) + ".err"), env);
    const auto st = p.wait_exit(timeout);
    return {st ? *st : -1, p.out(), p.err()};
}

inline void must_run(const std::vector<std::string>& argv, const fs::path& scratch,
                     const std::vector<std::string>& env = {}) {
    const auto r = run(argv, scratch, env);
    if (r.status != 0)
        throw std::runtime_error(argv[0] + " failed: " + r.err + r.out);
}

inline std::string slurp(const fs::path& p) {
    std::ifstream in(p);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
}

inline pid_t parent_of(pid_t pid) {
    std::ifstream in("/proc/" + std::to_string(pid) + "/stat");
    std::string line;
    if (!std::getline(in, line))
        return -1;
    std::istringstream rest(line.substr(line.rfind(')') + 1));
    char state = 0;
    long ppid = -1;
    rest >> state >> ppid;
    return pid_t(ppid);
}

// A real sshd on 127.0.0.1:port (root may log in with the generated key only). `extra`: lines
// of sshd_config placed before the defaults (sshd keeps the first value of a keyword), e.g.
// "PermitOpen 127.0.0.1:2222\n" or "AuthenticationMethods publickey,password\n".
class SshServer {
public:
    // `program`: the sshd to run (a link to /usr/sbin/sshd under another name: PamService).
    explicit SshServer(const fs::path& dir, const std::string& extra = {},
                       const fs::path& program = "/usr/sbin/sshd")
        : dir_(dir) {
        fs::create_directories(dir_);
        std::error_code ec;
        fs::create_directories("/run/sshd", ec); // sshd's privilege separation folder
        must_run({"/usr/bin/ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-C", "host", "-f",
                  (dir_ / "host_key").string()},
                 dir_);
        must_run({"/usr/bin/ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-C", "user", "-f",
                  (dir_ / "user_key").string()},
                 dir_);
        must_run({"/usr/bin/ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-C", "other", "-f",
                  (dir_ / "other_key").string()},
                 dir_);
        fs::copy_file(dir_ / "user_key.pub", dir_ / "authorized_keys",
                      fs::copy_options::overwrite_existing);
        std::string env;
        for (const auto& kv : mpi_env())
            env += " " + kv;
        for (int attempt = 0; attempt < 5 && !proc_; ++attempt) {
            port_ = dlsm::test::free_tcp_port();
            std::ofstream cfg(dir_ / "sshd_config");
            cfg << extra << "Port " << port_ << "\nListenAddress 127.0.0.1\nHostKey "
                << (dir_ / "host_key").string() << "\nAuthorizedKeysFile "
                << (dir_ / "authorized_keys").string()
                << "\nPidFile none\nStrictModes no\nUsePAM no\nPermitRootLogin prohibit-password\n"
                   "PasswordAuthentication no\nKbdInteractiveAuthentication "
                   "no\nPubkeyAuthentication yes\n"
                   "AllowTcpForwarding yes\nAllowStreamLocalForwarding yes\nSubsystem sftp "
                   "/usr/lib/openssh/sftp-server\n"
                   "LogLevel VERBOSE\nSetEnv"
                << env << "\n";
            cfg.close();
            const fs::path log = dir_ / ("sshd-" + std::to_string(attempt) + ".log");
            auto p =
                std::make_unique<Proc>(std::vector<std::string>{program.string(), "-D", "-e", "-f",
                                                                (dir_ / "sshd_config").string()},
                                       log);
            const std::string ready = "Server listening on 127.0.0.1 port " + std::to_string(port_);
            bool up = false, failed = false;
            wait_until(
                [&] {
                    const std::string t = slurp(log);
                    up = t.find(ready) != std::string::npos;
                    failed = t.find("Address already in use") != std::string::npos ||
                             ::waitpid(p->pid(), nullptr, WNOHANG) != 0;
                    return up || failed;
                },
                seconds(20));
            if (up) {
                proc_ = std::move(p);
                log_ = log;
            } else if (!failed) {
                throw std::runtime_error("sshd did not start: " + slurp(log));
            }
        }
        if (!proc_)
            throw std::runtime_error("sshd found no free port");
        // The host key as known_hosts knows it ([host]:port for a port other than 22).
        std::istringstream pub(slurp(dir_ / "host_key.pub"));
        std::string type, key;
        pub >> type >> key;
        known_line_ = "[127.0.0.1]:" + std::to_string(port_) + " " + type + " " + key + "\n";
    }
    ~SshServer() {
        kill_sessions();
        proc_.reset();
    }
    int port() const { return port_; }
    std::string url(const fs::path& state_dir = {}) const {
        return "ssh://root@127.0.0.1:" + std::to_string(port_) + state_dir.string();
    }
    // A known_hosts line for this server's host key.
    const std::string& known_line() const { return known_line_; }
    // SHA256:… of the host key, as ssh-keygen prints it.
    std::string fingerprint() const {
        const auto r = run(
            {"/usr/bin/ssh-keygen", "-l", "-E", "sha256", "-f", (dir_ / "host_key.pub").string()},
            dir_);
        std::istringstream in(r.out);
        std::string bits, fp;
        in >> bits >> fp;
        return fp;
    }
    fs::path user_key() const { return dir_ / "user_key"; }
    // Lets the key pair of `private_key` (its .pub beside it) log in too.
    void authorize(const fs::path& private_key) {
        std::ofstream(dir_ / "authorized_keys", std::ios::app)
            << slurp(fs::path(private_key.string() + ".pub"));
    }
    // Successful logins so far, as sshd logs them ("Accepted publickey for …", not VERBOSE's
    // "Accepted key … found at …").
    int logins() const {
        std::istringstream in(log());
        int n = 0;
        for (std::string line; std::getline(in, line);)
            n += line.rfind("Accepted ", 0) == 0 && line.find(" for ") != std::string::npos;
        return n;
    }
    // A known_hosts line for this server's address with another key (a changed host key).
    std::string changed_known_line() const {
        std::istringstream other(slurp(dir_ / "other_key.pub"));
        std::string type, key;
        other >> type >> key;
        return "[127.0.0.1]:" + std::to_string(port_) + " " + type + " " + key + "\n";
    }
    fs::path other_key() const { return dir_ / "other_key"; }
    std::string log() const { return slurp(log_); }
    // Kills every process below the listening sshd (each connection's sshd and what it runs):
    // every SSH connection drops at once. Returns how many were killed.
    int kill_sessions() {
        if (!proc_)
            return 0;
        int killed = 0;
        for (int round = 0; round < 3; ++round) {
            std::set<pid_t> below{proc_->pid()};
            bool grew = true;
            std::vector<pid_t> all;
            for (const auto& e : fs::directory_iterator("/proc")) {
                const std::string n = e.path().filename().string();
                if (n.find_first_not_of("0123456789") == std::string::npos)
                    all.push_back(pid_t(std::stol(n)));
            }
            while (grew) {
                grew = false;
                for (pid_t p : all) {
                    if (!below.count(p) && below.count(parent_of(p))) {
                        below.insert(p);
                        grew = true;
                    }
                }
            }
            below.erase(proc_->pid());
            for (pid_t p : below)
                killed += ::kill(p, SIGKILL) == 0;
        }
        return killed;
    }

private:
    fs::path dir_, log_;
    int port_ = 0;
    std::unique_ptr<Proc> proc_;
    std::string known_line_;
};

// An ssh-agent on a socket of its own (-D: in the foreground, a child of the test).
class Agent {
public:
    explicit Agent(const fs::path& dir) : sock_(dir / "agent.sock") {
        proc_ = std::make_unique<Proc>(
            std::vector<std::string>{"/usr/bin/ssh-agent", "-D", "-a", sock_.string()},
            dir / "agent.err");
        if (!wait_until([&] { return fs::exists(sock_); }, seconds(10)))
            throw std::runtime_error("ssh-agent did not start");
    }
    void add(const fs::path& key) {
        must_run({"/usr/bin/ssh-add", key.string()}, sock_.parent_path(), {env()});
    }
    std::string env() const { return "SSH_AUTH_SOCK=" + sock_.string(); }

private:
    fs::path sock_;
    std::unique_ptr<Proc> proc_;
};

// Whether something accepts connections on the Unix socket `path`.
inline bool accepts(const fs::path& path) {
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    const std::string p = path.string();
    if (p.size() >= sizeof a.sun_path)
        return false;
    std::memcpy(a.sun_path, p.c_str(), p.size() + 1);
    const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    const bool ok = fd >= 0 && ::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
    if (fd >= 0)
        ::close(fd);
    return ok;
}

// Ends every `dlsm connect` master whose SOCKET.json lies in `dir` when the test ends (also a
// failed one): a master would otherwise outlive the test by its --for time.
struct MastersStopper {
    fs::path dir;
    ~MastersStopper() {
        try {
            for (const auto& e : fs::directory_iterator(dir)) {
                if (e.path().extension() != ".json")
                    continue;
                const auto info = nlohmann::json::parse(slurp(e.path()), nullptr, false);
                if (info.is_object() && info.value("pid", 0) > 0)
                    ::kill(pid_t(info.value("pid", 0)), SIGTERM);
            }
        } catch (...) { // no folder: no master
        }
    }
};

// A local user for password logins (useradd, removed again by the destructor); its password is
// set from a SHA-512 crypt hash made by openssl, so nothing reads the password from a terminal.
class TestUser {
public:
    TestUser(const std::string& password, const fs::path& scratch)
        : name_("dlsmt" + std::to_string(::getpid())), scratch_(scratch) {
        const auto hash = run({"/usr/bin/openssl", "passwd", "-6", password}, scratch);
        if (hash.status != 0)
            throw std::runtime_error("openssl passwd failed: " + hash.err);
        run({"/usr/sbin/userdel", name_}, scratch); // a leftover of a killed run
        must_run({"/usr/sbin/useradd", "-M", "-N", "-d", "/", "-s", "/bin/sh", "-p",
                  hash.out.substr(0, hash.out.find('\n')), name_},
                 scratch);
    }
    ~TestUser() {
        try {
            run({"/usr/sbin/userdel", name_}, scratch_);
        } catch (...) { // cannot start userdel: the user stays (the next run removes it)
        }
    }
    TestUser(const TestUser&) = delete;
    TestUser& operator=(const TestUser&) = delete;
    const std::string& name() const { return name_; }

private:
    std::string name_;
    fs::path scratch_;
};

// A PAM service of the test's own for sshd's keyboard-interactive logins: sshd names its PAM
// service after its program name, so program() (a link to /usr/sbin/sshd named dlsm-sshd-PID)
// uses /etc/pam.d/dlsm-sshd-PID, which asks pam_unix's "Password: " and nothing else (no
// session modules that a container may lack). The destructor removes the file.
class PamService {
public:
    explicit PamService(const fs::path& dir) {
        const std::string name = "dlsm-sshd-" + std::to_string(::getpid());
        fs::create_directories(dir);
        program_ = dir / name;
        fs::create_symlink("/usr/sbin/sshd", program_);
        file_ = fs::path("/etc/pam.d") / name;
        std::ofstream(file_) << "auth required pam_unix.so\naccount required pam_unix.so\n"
                                "session required pam_permit.so\npassword required pam_deny.so\n";
    }
    ~PamService() {
        std::error_code ec;
        fs::remove(file_, ec);
    }
    PamService(const PamService&) = delete;
    PamService& operator=(const PamService&) = delete;
    const fs::path& program() const { return program_; }

private:
    fs::path program_, file_;
};

// One client identity: its configuration folder (CURVE key pair, pinned keys, profiles).
struct ClientConfig {
    fs::path dir;
    std::string public_key;
    ClientConfig(const fs::path& d, const fs::path& scratch) : dir(d) {
        const auto r = run_client({"keys", "init"}, scratch, env());
        if (r.status != 0)
            throw std::runtime_error("dlsm keys init failed: " + r.err);
        public_key = r.out.substr(0, r.out.find('\n'));
    }
    // An identity whose public key begins with `first` (one key in 83 begins with '-', which a
    // command line reads as an option).
    ClientConfig(const fs::path& d, char first) : dir(d) {
        dlsm::CurveKeyPair p;
        do {
            p = dlsm::make_curve_key_pair();
        } while (p.public_key[0] != first);
        fs::create_directories(dir);
        dlsm::save_key_pair(dir / "client.key", p);
        public_key = p.public_key;
    }
    std::vector<std::string> env(std::vector<std::string> more = {}) const {
        more.push_back("DLSM_CONFIG_DIR=" + dir.string());
        return more;
    }
};

// Appends `key` acting as `user` to the daemon's authorized_clients (dlsmd authorize).
inline void authorize(const fs::path& state, const std::string& user, const std::string& key,
                      const fs::path& scratch) {
    must_run({kDaemon, "authorize", "--state-dir", state.string(), "--", user, key}, scratch);
}

} // namespace dlsm::rtest
