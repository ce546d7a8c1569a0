// `dlsm connect SERVER [--for 8h]` and `dlsm disconnect SERVER` (issue 24): one SSH login (a
// typed password or one-time code included) kept by a background process, the master, for the
// later commands to the same server, like OpenSSH's ControlMaster. The master is this client's
// own SSH tunnel (ssh_tunnel.hpp) listening on a control socket (0600, in control_dir(): 0700,
// checked; the tunnel also accepts only this user's processes, SO_PEERCRED); a later command
// finds it by the server's address (Connection::use_master) and logs in itself when there is
// none or it has died.
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <ctime>
#include <fstream>
#include <iostream>
#include <memory>
#include <thread>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "job_connection.hpp"
#include "job_keys.hpp"

namespace dlsm::client {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

struct ConnectArgs {
    ServerOptions server;
    std::string duration = "8h";
};

// "90", "90s", "30m", "8h", "2d" in seconds; UsageError naming --for otherwise.
std::chrono::seconds parse_duration(const std::string& text) {
    const auto bad = [&] {
        return UsageError("--for " + text + ": expected a duration such as 30m, 8h or 2d");
    };
    if (text.empty() || text.size() > 12)
        throw bad();
    std::size_t digits = text.find_first_not_of("0123456789");
    if (digits == 0)
        throw bad();
    const std::string unit = digits == std::string::npos ? "s" : text.substr(digits);
    const long long n = std::stoll(text.substr(0, digits));
    long long scale = 0;
    if (unit == "s")
        scale = 1;
    else if (unit == "m")
        scale = 60;
    else if (unit == "h")
        scale = 3600;
    else if (unit == "d")
        scale = 86400;
    if (scale == 0 || n <= 0 || n > 366LL * 86400 / scale)
        throw bad();
    return std::chrono::seconds(n * scale);
}

fs::path info_path(const fs::path& sock) {
    return sock.string() + ".json";
}

// SOCKET.json, written whole (a temporary file renamed), mode 0600.
void write_info(const fs::path& sock, const json& info) {
    const fs::path tmp = sock.string() + ".json.tmp";
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
    if (fd < 0)
        throw Error(ErrorCode::Io, tmp.string() + ": " + std::strerror(errno));
    const std::string text = info.dump() + "\n";
    const bool ok = ::write(fd, text.data(), text.size()) == ssize_t(text.size());
    ::close(fd);
    if (!ok || ::rename(tmp.c_str(), info_path(sock).c_str()) != 0)
        throw Error(ErrorCode::Io, info_path(sock).string() + ": cannot write it");
}

// The master, in the forked child: logs in (prompting on the terminal if the server asks),
// reports through `ready` ('k'), detaches (new session, stdio to /dev/null) and serves until
// `lifetime` has passed or SIGTERM, SIGINT or SIGHUP arrives. The signals are blocked before any
// thread exists, so every thread inherits the mask and only sigtimedwait takes them.
int run_master(ServerOptions options, const fs::path& sock, std::chrono::seconds lifetime,
               int ready) {
    sigset_t stop;
    sigemptyset(&stop);
    sigaddset(&stop, SIGTERM);
    sigaddset(&stop, SIGINT);
    sigaddset(&stop, SIGHUP);
    ::sigprocmask(SIG_BLOCK, &stop, nullptr);
    options.control_socket = sock;
    const auto until = std::chrono::system_clock::now() + lifetime;
    {
        Connection c(options);
        c.connect();
        const json info = c.ssh_info();
        write_info(sock, json{{"pid", ::getpid()},
                              {"until", std::chrono::system_clock::to_time_t(until)},
                              {"server", c.server()},
                              {"endpoint", info.value("endpoint", std::string())},
                              {"public_key", info.value("public_key", std::string())}});
        ::setsid();
        const int null = ::open("/dev/null", O_RDWR | O_CLOEXEC);
        if (null >= 0) {
            ::dup2(null, 0);
            ::dup2(null, 1);
            ::dup2(null, 2);
            ::close(null);
        }
        const char k = 'k';
        [[maybe_unused]] const ssize_t w = ::write(ready, &k, 1);
        ::close(ready);
        while (true) {
            const auto left = until - std::chrono::system_clock::now();
            if (left <= std::chrono::seconds(0))
                break;
            const auto s = std::chrono::duration_cast<std::chrono::seconds>(left);
            timespec ts{};
            ts.tv_sec = std::time_t(s.count()) + 1;
            const int sig = ::sigtimedwait(&stop, nullptr, &ts);
            if (sig > 0)
                break;
        }
        std::error_code ec;
        fs::remove(info_path(sock), ec);
    } // the tunnel (and its socket) and the SSH session end here
    return 0;
}

void run_connect(ConnectArgs& a) {
    apply_profile(a.server);
    if (!is_ssh_url(a.server.server)) {
        throw UsageError("dlsm connect: --server must be an ssh:// address (or a profile of one), "
                         "not \"" +
                         a.server.server + "\"");
    }
    const auto lifetime = parse_duration(a.duration);
    const fs::path sock = control_socket_path(a.server.server);
    if (master_alive(sock)) {
        std::cout << "already connected to " << a.server.server << " (" << sock.string()
                  << "); `dlsm disconnect` ends it\n";
        return;
    }
    int pipefd[2];
    if (::pipe2(pipefd, O_CLOEXEC) != 0)
        throw Error(ErrorCode::Io, std::string("pipe: ") + std::strerror(errno));
    std::cout.flush();
    std::cerr.flush();
    const pid_t pid = ::fork();
    if (pid < 0)
        throw Error(ErrorCode::Io, std::string("fork: ") + std::strerror(errno));
    if (pid == 0) {
        ::close(pipefd[0]);
        int code = 1;
        try {
            code = run_master(a.server, sock, lifetime, pipefd[1]);
        } catch (const std::exception& e) {
            std::cerr << "dlsm: error: " << e.what() << std::endl;
        }
        ::_exit(code);
    }
    ::close(pipefd[1]);
    char c = 0;
    ssize_t n = 0;
    do {
        n = ::read(pipefd[0], &c, 1);
    } while (n < 0 && errno == EINTR);
    ::close(pipefd[0]);
    if (n != 1 || c != 'k') {
        ::waitpid(pid, nullptr, 0);
        throw Unreachable("dlsm connect: no login to " + a.server.server + " (see above)");
    }
    std::cout << "connected to " << a.server.server << " for " << a.duration << " (pid " << pid
              << "); later commands to it use this login; `dlsm disconnect --server "
              << a.server.server << "` ends it\n";
}

void run_disconnect(ServerOptions& o) {
    apply_profile(o);
    const fs::path sock = control_socket_path(o.server);
    std::ifstream in(info_path(sock));
    const json info = json::parse(in, nullptr, false);
    if (!master_alive(sock) || !info.is_object()) {
        std::error_code ec;
        fs::remove(sock, ec);
        fs::remove(info_path(sock), ec);
        std::cout << "not connected to " << o.server << "\n";
        return;
    }
    ::kill(pid_t(info.value("pid", 0)), SIGTERM);
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    while (master_alive(sock) && std::chrono::steady_clock::now() < end)
        std::this_thread::sleep_for(std::chrono::milliseconds(20)); // polls the condition
    if (master_alive(sock))
        throw Error(ErrorCode::Io, "the master of " + o.server + " did not end within 20 s");
    std::cout << "disconnected from " << o.server << "\n";
}

} // namespace

void add_connect_commands(CLI::App& app) {
    auto a = std::make_shared<ConnectArgs>();
    auto* connect = app.add_subcommand(
        "connect", "log into an ssh:// server once and keep the login in the background for the "
                   "later commands to it (two-factor sites: one code, not one per command)");
    add_server_options(*connect, a->server);
    connect->add_option("server", a->server.server, "the ssh:// server (or --server)");
    connect->add_option("--for", a->duration,
                        "how long the login is kept: 30m, 8h (the default), 2d");
    connect->callback([a] { run_connect(*a); });

    auto d = std::make_shared<ServerOptions>();
    auto* disconnect =
        app.add_subcommand("disconnect", "end the background login of `dlsm connect`");
    add_server_options(*disconnect, *d);
    disconnect->add_option("server", d->server, "the ssh:// server (or --server)");
    disconnect->callback([d] { run_disconnect(*d); });
}

} // namespace dlsm::client
