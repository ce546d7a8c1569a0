#pragma once
// Support of the daemon tests (tests/server, tests/integration): child processes with their
// output read line by line (poll with a deadline: tests wait on what the programs say, never on
// a fixed sleep), a real dlsmd on tcp://127.0.0.1:* with the port read back, a raw protocol
// client for bad input, small models from the client's builders, and HDF5 comparison.
#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <hdf5.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>
#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "../support/process.hpp"
#include "../support/temp_dir.hpp"
#include "builders/box.hpp"
#include "dlsm/base/hash.hpp"
#include "dlsm/model/model_data.hpp"
#include "dlsm/protocol/protocol.hpp"
#include "dlsm/protocol/protocol_names.hpp"

extern char** environ;

namespace dlsm::itest {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;
using std::chrono::seconds;

inline const std::string kClient = DLSM_CLIENT_EXE;
inline const std::string kDaemon = DLSM_DAEMON_EXE;
inline const std::string kSolver = DLSM_SOLVER_EXE;

// The environment mpirun needs as root in tests (one definition, in tests/support).
using dlsm::test::mpi_env;

// Polls `condition` until it holds or `timeout` passes (the check, not the sleep, synchronises).
inline bool wait_until(const std::function<bool()>& condition, milliseconds timeout) {
    const auto end = Clock::now() + timeout;
    while (Clock::now() < end) {
        if (condition())
            return true;
        std::this_thread::sleep_for(milliseconds(10));
    }
    return condition();
}

// A child process: stdout through a pipe (read line by line), stderr to a file.
class Proc {
public:
    Proc(const std::vector<std::string>& argv, const fs::path& err_file,
         const std::vector<std::string>& env = {}) {
        int fds[2];
        if (::pipe2(fds, O_CLOEXEC) != 0)
            throw std::runtime_error("pipe");
        posix_spawn_file_actions_t fa;
        posix_spawn_file_actions_init(&fa);
        posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
        posix_spawn_file_actions_adddup2(&fa, fds[1], 1);
        posix_spawn_file_actions_addopen(&fa, 2, err_file.c_str(), O_WRONLY | O_CREAT | O_APPEND,
                                         0644);
        std::map<std::string, std::string> envmap;
        for (char** e = environ; *e; ++e) {
            const std::string kv = *e;
            envmap[kv.substr(0, kv.find('='))] = kv;
        }
        for (const auto& kv : env)
            envmap[kv.substr(0, kv.find('='))] = kv;
        std::vector<std::string> envs;
        envs.reserve(envmap.size());
        for (auto& [k, v] : envmap)
            envs.push_back(v);
        std::vector<char*> a, e;
        for (const auto& s : argv)
            a.push_back(const_cast<char*>(s.c_str()));
        a.push_back(nullptr);
        for (const auto& s : envs)
            e.push_back(const_cast<char*>(s.c_str()));
        e.push_back(nullptr);
        const int rc = ::posix_spawn(&pid_, a[0], &fa, nullptr, a.data(), e.data());
        posix_spawn_file_actions_destroy(&fa);
        ::close(fds[1]);
        if (rc != 0)
            throw std::runtime_error("cannot start " + argv[0] + ": " + std::strerror(rc));
        fd_ = fds[0];
        err_ = err_file;
    }
    ~Proc() {
        if (pid_ > 0 && !status_) {
            ::kill(pid_, SIGKILL);
            wait_exit(seconds(10));
        }
        if (fd_ >= 0)
            ::close(fd_);
    }
    Proc(const Proc&) = delete;
    Proc& operator=(const Proc&) = delete;

    pid_t pid() const { return pid_; }
    // The next stdout line within `timeout`; nullopt at end of output or on timeout.
    std::optional<std::string> line(milliseconds timeout) {
        const auto end = Clock::now() + timeout;
        while (true) {
            const auto nl = buf_.find('\n');
            if (nl != std::string::npos) {
                std::string l = buf_.substr(0, nl);
                buf_.erase(0, nl + 1);
                out_ += l + "\n";
                return l;
            }
            if (eof_)
                return std::nullopt;
            const auto left = std::chrono::duration_cast<milliseconds>(end - Clock::now()).count();
            if (left <= 0)
                return std::nullopt;
            pollfd p{fd_, POLLIN, 0};
            if (::poll(&p, 1, int(left)) <= 0)
                continue;
            char b[65536];
            const ssize_t n = ::read(fd_, b, sizeof b);
            if (n <= 0) {
                eof_ = true;
            } else {
                buf_.append(b, std::size_t(n));
            }
        }
    }
    // Reads lines until one satisfies `pred` (returned) or the deadline passes.
    std::optional<std::string> line_where(const std::function<bool(const std::string&)>& pred,
                                          milliseconds timeout) {
        const auto end = Clock::now() + timeout;
        while (Clock::now() < end) {
            auto l = line(std::chrono::duration_cast<milliseconds>(end - Clock::now()));
            if (!l)
                return std::nullopt;
            if (pred(*l))
                return l;
        }
        return std::nullopt;
    }
    // Drains stdout and waits for the exit (status, or 128 + signal); nullopt on timeout.
    std::optional<int> wait_exit(milliseconds timeout) {
        const auto end = Clock::now() + timeout;
        while (line(std::chrono::duration_cast<milliseconds>(end - Clock::now()))) {
        }
        while (!status_) {
            int st = 0;
            const pid_t r = ::waitpid(pid_, &st, WNOHANG);
            if (r == pid_) {
                status_ = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
                break;
            }
            if (Clock::now() >= end)
                return std::nullopt;
            std::this_thread::sleep_for(milliseconds(5));
        }
        return status_;
    }
    void signal(int sig) { ::kill(pid_, sig); }
    // Everything read from stdout so far (lines returned by line()).
    const std::string& out() const { return out_; }
    std::string err() const {
        std::ifstream in(err_);
        std::stringstream s;
        s << in.rdbuf();
        return s.str();
    }

private:
    pid_t pid_ = -1;
    int fd_ = -1;
    fs::path err_;
    std::string buf_, out_;
    bool eof_ = false;
    std::optional<int> status_;
};

struct Result {
    int status = -1;
    std::string out, err;
};

// Runs `dlsm ARGS…` to its end.
inline Result run_client(const std::vector<std::string>& args, const fs::path& scratch,
                         const std::vector<std::string>& env = {},
                         milliseconds timeout = seconds(120)) {
    static std::atomic<int> n{0};
    const fs::path err = scratch / ("client-" + std::to_string(n++) + ".err");
    std::vector<std::string> argv{kClient};
    argv.insert(argv.end(), args.begin(), args.end());
    std::vector<std::string> e = mpi_env();
    e.insert(e.end(), env.begin(), env.end());
    Proc p(argv, err, e);
    const auto st = p.wait_exit(timeout);
    Result r;
    r.status = st ? *st : -1;
    r.out = p.out();
    r.err = p.err();
    return r;
}

// A dlsmd child on tcp://127.0.0.1:* in `state_dir`; the endpoint is read back from its stdout
// ("dlsmd: listening on …") and checked against STATE_DIR/endpoint. Plain text (loopback,
// --allow-plaintext) unless `curve` (tests/remote).
class Daemon {
public:
    // `env`: added to mpi_env() (e.g. a Slurm fixture's SLURM_CONF).
    Daemon(const fs::path& state_dir, std::vector<std::string> args = {}, bool curve = false,
           const std::vector<std::string>& env = {})
        : state_(state_dir) {
        std::vector<std::string> argv{kDaemon,       "--foreground",
                                      "--state-dir", state_dir.string(),
                                      "--endpoint",  "tcp://127.0.0.1:*",
                                      "--solver",    kSolver,
                                      "--log-level", "debug"};
        if (!curve)
            argv.emplace_back("--allow-plaintext");
        argv.insert(argv.end(), args.begin(), args.end());
        fs::create_directories(state_dir);
        std::vector<std::string> e = mpi_env();
        e.insert(e.end(), env.begin(), env.end());
        proc_ = std::make_unique<Proc>(argv, state_dir.string() + ".dlsmd.err", e);
        const auto l = proc_->line_where(
            [](const std::string& s) { return s.rfind("dlsmd: listening on ", 0) == 0; },
            seconds(30));
        if (!l)
            throw std::runtime_error("dlsmd did not start: " + proc_->err());
        endpoint_ = l->substr(std::string("dlsmd: listening on ").size());
        if (endpoint_.rfind("tcp://127.0.0.1:", 0) != 0)
            throw std::runtime_error("unexpected endpoint " + endpoint_);
    }
    ~Daemon() { stop(); }
    const std::string& endpoint() const { return endpoint_; }
    pid_t pid() const { return proc_ ? proc_->pid() : -1; }
    std::string log() const { return proc_ ? proc_->err() : std::string(); }
    void kill9() {
        proc_->signal(SIGKILL);
        proc_->wait_exit(seconds(10));
        proc_.reset();
    }
    void stop() {
        if (!proc_)
            return;
        proc_->signal(SIGTERM);
        proc_->wait_exit(seconds(20));
        proc_.reset();
    }
    bool alive() { return proc_ && ::waitpid(proc_->pid(), nullptr, WNOHANG) == 0; }

private:
    fs::path state_;
    std::unique_ptr<Proc> proc_;
    std::string endpoint_;
};

// A raw protocol client: frames in, frames out (for bad input).
class RawClient {
public:
    // `setup` sets socket options before the connect (CURVE keys, buffer sizes).
    explicit RawClient(const std::string& endpoint,
                       const std::function<void(zmq::socket_t&)>& setup = {})
        : sock_(ctx_, zmq::socket_type::dealer) {
        sock_.set(zmq::sockopt::linger, 0);
        if (setup)
            setup(sock_);
        sock_.connect(endpoint);
    }
    void send_frames(const std::vector<std::string>& frames) {
        for (std::size_t i = 0; i < frames.size(); ++i) {
            sock_.send(zmq::buffer(frames[i]),
                       i + 1 < frames.size() ? zmq::send_flags::sndmore : zmq::send_flags::none);
        }
    }
    std::optional<protocol::Message> receive(milliseconds timeout) {
        zmq::pollitem_t item{sock_.handle(), 0, ZMQ_POLLIN, 0};
        zmq::poll(&item, 1, timeout);
        if (!(item.revents & ZMQ_POLLIN))
            return std::nullopt;
        std::vector<zmq::message_t> parts;
        if (!zmq::recv_multipart(sock_, std::back_inserter(parts)))
            return std::nullopt;
        protocol::Frames f;
        for (auto& p : parts)
            f.push_back(p.to_string());
        return protocol::decode(f);
    }
    // Sends a request and returns the message answering `req` (others are kept in `pushes`).
    protocol::Message call(protocol::Type type, json header, std::vector<std::string> payload = {},
                           milliseconds timeout = seconds(10)) {
        const std::uint64_t req = next_++;
        header["req"] = req;
        send_frames(protocol::encode(protocol::Message(type, header, std::move(payload))));
        return reply_to(req, timeout);
    }
    protocol::Message reply_to(std::uint64_t req, milliseconds timeout = seconds(10)) {
        const auto end = Clock::now() + timeout;
        while (Clock::now() < end) {
            auto m = receive(std::chrono::duration_cast<milliseconds>(end - Clock::now()));
            if (!m)
                break;
            const auto r = protocol::request_id_of(m->header);
            if (r && *r == req)
                return *m;
            pushes.push_back(*m);
        }
        throw std::runtime_error("no reply to request " + std::to_string(req));
    }
    std::uint64_t next_req() { return next_++; }
    std::vector<protocol::Message> pushes;

private:
    zmq::context_t ctx_{1};
    zmq::socket_t sock_;
    std::uint64_t next_ = 1;
};

// Under AddressSanitizer (the asan preset: a Debug build whose solver runs ~50x slower) the
// jobs are 10x shorter at a 10x higher strain rate (the same final strain), so that the same
// code paths run within the tests' timeouts.
#if defined(__SANITIZE_ADDRESS__)
inline constexpr std::int64_t kSanitizerStepDivisor = 10;
#else
inline constexpr std::int64_t kSanitizerStepDivisor = 1;
#endif

// A small brittle bar in tension (the box builder): `cells` planes, `steps` steps (divided by
// kSanitizerStepDivisor), `frames` frames. 6x6x12 = 432 particles: a 2-rank run of 1,000 steps
// takes well under a second.
inline void make_bar(const fs::path& dir, std::int64_t steps, std::int64_t frames,
                     double strain_rate = 4.0, std::array<std::int64_t, 3> cells = {6, 6, 12}) {
    builders::BoxOptions o;
    o.cells = cells;
    o.strain_rate = strain_rate * double(kSanitizerStepDivisor); // the same final strain
    o.run.steps = std::max<std::int64_t>(steps / kSanitizerStepDivisor, frames + 1);
    o.run.frames = frames;
    const auto m = builders::build_box(o);
    save_model(dir, m.config, m.data);
}

// All datasets of an HDF5 file: path → (type size, raw bytes).
inline std::map<std::string, std::string> h5_datasets(const fs::path& file) {
    std::map<std::string, std::string> out;
    const hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    if (f < 0)
        throw std::runtime_error("cannot open " + file.string());
    struct Ctx {
        std::map<std::string, std::string>* out;
    } ctx{&out};
    H5Ovisit(
        f, H5_INDEX_NAME, H5_ITER_INC,
        [](hid_t obj, const char* name, const H5O_info_t* info, void* data) -> herr_t {
            if (info->type != H5O_TYPE_DATASET)
                return 0;
            auto* c = static_cast<Ctx*>(data);
            const hid_t d = H5Dopen2(obj, name, H5P_DEFAULT);
            const hid_t t = H5Dget_type(d);
            const hid_t s = H5Dget_space(d);
            const hssize_t n = H5Sget_simple_extent_npoints(s);
            const std::size_t sz = H5Tget_size(t);
            std::string bytes(std::size_t(n) * sz, '\0');
            if (n > 0)
                H5Dread(d, t, H5S_ALL, H5S_ALL, H5P_DEFAULT, bytes.data());
            (*c->out)[name] = std::to_string(sz) + ":" + bytes;
            H5Sclose(s);
            H5Tclose(t);
            H5Dclose(d);
            return 0;
        },
        &ctx);
    H5Fclose(f);
    return out;
}

inline std::vector<json> json_lines(const std::string& text) {
    std::vector<json> out;
    std::istringstream in(text);
    std::string line;
    while (std::getline(in, line)) {
        auto j = json::parse(line, nullptr, false);
        if (j.is_object())
            out.push_back(j);
    }
    return out;
}

// Live processes whose session id is `sid`.
inline std::vector<pid_t> session_members(pid_t sid) {
    std::vector<pid_t> out;
    for (const auto& e : fs::directory_iterator("/proc")) {
        const std::string name = e.path().filename().string();
        if (name.find_first_not_of("0123456789") != std::string::npos)
            continue;
        std::ifstream in(e.path() / "stat");
        std::string line;
        if (!std::getline(in, line))
            continue;
        const auto close = line.rfind(')');
        if (close == std::string::npos)
            continue;
        std::istringstream rest(line.substr(close + 1));
        char state = 0;
        long ppid = 0, pgid = 0, s = 0;
        rest >> state >> ppid >> pgid >> s;
        if (s == sid && state != 'Z' && state != 'X')
            out.push_back(pid_t(std::stol(name)));
    }
    return out;
}

inline std::string comm_of(pid_t pid) {
    std::ifstream in("/proc/" + std::to_string(pid) + "/comm");
    std::string c;
    std::getline(in, c);
    return c;
}

// `dlsm ARGS…` with a pseudo-terminal as its controlling terminal (forkpty: stdin, stdout and
// stderr on it, and /dev/tty), `columns` wide (0: the pty's default). The test reads what the
// client writes there and types answers.
class PtyClient {
public:
    PtyClient(const std::vector<std::string>& args, const std::vector<std::string>& env,
              unsigned short columns = 0) {
        std::vector<std::string> argv{kClient};
        argv.insert(argv.end(), args.begin(), args.end());
        std::map<std::string, std::string> envmap;
        for (char** e = environ; *e; ++e) {
            const std::string kv = *e;
            envmap[kv.substr(0, kv.find('='))] = kv;
        }
        for (const auto& kv : mpi_env())
            envmap[kv.substr(0, kv.find('='))] = kv;
        for (const auto& kv : env)
            envmap[kv.substr(0, kv.find('='))] = kv;
        std::vector<std::string> envs;
        envs.reserve(envmap.size());
        for (const auto& kv : envmap)
            envs.push_back(kv.second);
        std::vector<char*> a, e; // made before the fork: the child only calls execve
        a.reserve(argv.size() + 1);
        e.reserve(envs.size() + 1);
        for (const auto& w : argv)
            a.push_back(const_cast<char*>(w.c_str()));
        a.push_back(nullptr);
        for (const auto& w : envs)
            e.push_back(const_cast<char*>(w.c_str()));
        e.push_back(nullptr);
        winsize ws{};
        ws.ws_row = 24;
        ws.ws_col = columns;
        pid_ = ::forkpty(&master_, nullptr, nullptr, columns ? &ws : nullptr);
        if (pid_ < 0)
            throw std::runtime_error("forkpty failed");
        if (pid_ == 0) {
            ::execve(a[0], a.data(), e.data());
            ::_exit(127);
        }
    }
    ~PtyClient() {
        if (!status_) {
            ::kill(pid_, SIGKILL);
            ::waitpid(pid_, nullptr, 0);
        }
        ::close(master_);
    }
    PtyClient(const PtyClient&) = delete;
    PtyClient& operator=(const PtyClient&) = delete;

    // Reads the terminal until `text` appears after what earlier calls consumed; false at the
    // deadline or when the client closed the terminal.
    bool wait_for(const std::string& text, milliseconds timeout) {
        const auto end = Clock::now() + timeout;
        while (true) {
            if (const auto at = seen_.find(text, consumed_); at != std::string::npos) {
                consumed_ = at + text.size();
                return true;
            }
            const auto left = std::chrono::duration_cast<milliseconds>(end - Clock::now());
            if (left.count() <= 0 || !read_some(left))
                return false;
        }
    }
    void type(const std::string& text) {
        [[maybe_unused]] const ssize_t n = ::write(master_, text.data(), text.size());
    }
    // Reads to the end of the terminal and reaps the client: its exit status, nullopt on timeout.
    std::optional<int> wait_exit(milliseconds timeout) {
        const auto end = Clock::now() + timeout;
        while (read_some(std::chrono::duration_cast<milliseconds>(end - Clock::now()))) {
        }
        int st = 0;
        if (::waitpid(pid_, &st, 0) != pid_)
            return std::nullopt;
        status_ = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
        return status_;
    }
    // Everything the client wrote on the terminal (and what the terminal echoed).
    const std::string& seen() const { return seen_; }

private:
    bool read_some(milliseconds timeout) {
        if (timeout.count() <= 0)
            return false;
        pollfd p{master_, POLLIN, 0};
        if (::poll(&p, 1, int(timeout.count())) <= 0)
            return false;
        char buf[4096];
        const ssize_t n = ::read(master_, buf, sizeof buf);
        if (n <= 0)
            return false; // EIO: the client is gone
        seen_.append(buf, std::size_t(n));
        return true;
    }

    pid_t pid_ = -1;
    int master_ = -1;
    std::string seen_;
    std::size_t consumed_ = 0;
    std::optional<int> status_;
};

// Live dlsm-solve processes of this machine whose command line names `results`.
inline std::vector<pid_t> solver_processes(const fs::path& results) {
    std::vector<pid_t> out;
    for (const auto& e : fs::directory_iterator("/proc")) {
        const std::string name = e.path().filename().string();
        if (name.find_first_not_of("0123456789") != std::string::npos)
            continue;
        const pid_t pid = pid_t(std::stol(name));
        if (comm_of(pid) != "dlsm-solve")
            continue;
        std::ifstream in(e.path() / "cmdline");
        std::string cmd((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
        std::string stat;
        std::ifstream st(e.path() / "stat");
        std::getline(st, stat);
        const auto close = stat.rfind(')');
        const bool zombie =
            close != std::string::npos && close + 2 < stat.size() && stat[close + 2] == 'Z';
        if (!zombie && cmd.find(results.string()) != std::string::npos)
            out.push_back(pid);
    }
    return out;
}

// The jobs' side of the integration tests: `dlsm submit` (returns the job id), `dlsm status
// --json`, a `dlsm watch --json` child, and one event line's type. `env` is added to the
// client's environment.
inline std::string submit(const Daemon& d, const fs::path& model, const fs::path& scratch,
                          std::vector<std::string> extra = {},
                          const std::vector<std::string>& env = {}) {
    std::vector<std::string> args{"submit", model.string(), "--ranks",
                                  "2",      "--server",     d.endpoint()};
    args.insert(args.end(), extra.begin(), extra.end());
    const auto r = run_client(args, scratch, env);
    INFO(r.err);
    REQUIRE(r.status == 0);
    std::string id = r.out.substr(0, r.out.find('\n'));
    REQUIRE(dlsm::protocol::is_job_id(id));
    return id;
}

inline json status(const Daemon& d, const std::string& job, const fs::path& scratch) {
    const auto r = run_client({"status", job, "--json", "--server", d.endpoint()}, scratch);
    INFO(r.err);
    REQUIRE(r.status == 0);
    return json::parse(r.out);
}

// A `dlsm watch --json` child; its lines are the job's events.
inline std::unique_ptr<Proc> watch(const std::vector<std::string>& server_args,
                                   const std::string& job, const fs::path& scratch,
                                   const std::vector<std::string>& env = {}) {
    std::vector<std::string> argv{kClient, "watch", job, "--json"};
    argv.insert(argv.end(), server_args.begin(), server_args.end());
    auto e = mpi_env();
    e.insert(e.end(), env.begin(), env.end());
    return std::make_unique<Proc>(argv, scratch / ("watch-" + job + ".err"), e);
}

inline bool is_event(const std::string& line, const char* type) {
    const auto j = json::parse(line, nullptr, false);
    return j.is_object() && j.value("type", std::string()) == type;
}

// The merged results (every dataset, bit for bit) and history.csv of a fetched job against a
// local run of the same model (FOLDER/merged/results.h5, FOLDER/history.csv).
inline void require_same_results(const fs::path& fetched, const fs::path& local) {
    const auto a = h5_datasets(fetched / "merged" / "results.h5");
    const auto b = h5_datasets(local / "merged" / "results.h5");
    REQUIRE(a.size() > 10);
    REQUIRE(a.size() == b.size());
    for (const auto& [name, bytes] : a) {
        INFO(name);
        REQUIRE(b.count(name) == 1);
        CHECK(bytes == b.at(name)); // bit for bit
    }
    CHECK(dlsm::sha256_file(fetched / "history.csv") == dlsm::sha256_file(local / "history.csv"));
}

} // namespace dlsm::itest
