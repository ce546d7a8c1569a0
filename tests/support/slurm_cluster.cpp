#include "slurm_cluster.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <pthread.h>
#include <signal.h>
#include <sys/random.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "dlsm/base/process.hpp"

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

namespace dlsm::test {

namespace {

constexpr const char* kInstallHint = "install slurm-wlm munge: scripts/install-deps.sh test";

// The absolute path of a program: PATH first, then the sbin folders root's PATH may lack.
std::string find_program(const std::string& name) {
    std::vector<std::string> dirs;
    if (const char* path = std::getenv("PATH")) {
        std::stringstream s(path);
        for (std::string d; std::getline(s, d, ':');)
            if (!d.empty())
                dirs.push_back(d);
    }
    for (const char* d : {"/usr/sbin", "/sbin", "/usr/bin", "/bin"})
        dirs.emplace_back(d);
    for (const auto& d : dirs) {
        const fs::path p = fs::path(d) / name;
        if (::access(p.c_str(), X_OK) == 0)
            return p.string();
    }
    throw std::runtime_error("Slurm fixture: " + name + " not found: " + kInstallHint);
}

std::string short_hostname() {
    std::array<char, 256> buf{};
    if (::gethostname(buf.data(), buf.size() - 1) != 0)
        throw std::runtime_error("Slurm fixture: gethostname failed");
    std::string h = buf.data();
    return h.substr(0, h.find('.'));
}

void write_file(const fs::path& p, const std::string& text, mode_t mode = 0644) {
    const int fd = ::open(p.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, mode);
    if (fd < 0)
        throw std::runtime_error("Slurm fixture: cannot write " + p.string() + ": " +
                                 std::strerror(errno));
    std::size_t done = 0;
    while (done < text.size()) {
        const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
        if (n < 0 && errno == EINTR)
            continue;
        if (n < 0) {
            ::close(fd);
            throw std::runtime_error("Slurm fixture: cannot write " + p.string());
        }
        done += static_cast<std::size_t>(n);
    }
    ::fchmod(fd, mode);
    ::close(fd);
}

std::string slurp(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
}

// The last `lines` lines of `text`.
std::string tail_lines(const std::string& text, int lines) {
    std::size_t start = text.size();
    if (start > 0 && text[start - 1] == '\n')
        --start;
    for (int i = 0; i < lines && start > 0; ++i) {
        const std::size_t nl = text.rfind('\n', start - 1);
        start = nl == std::string::npos ? 0 : nl;
    }
    return text.substr(start < text.size() && text[start] == '\n' ? start + 1 : start);
}

// True once `pid` (our child) has exited; reaps it. A pid that is not our child counts as gone.
bool reaped(pid_t pid) {
    int status = 0;
    const pid_t r = ::waitpid(pid, &status, WNOHANG);
    return r == pid || (r < 0 && errno == ECHILD);
}

// Stops our child `pid`: SIGTERM, SIGKILL after `grace`, reaped either way.
void stop_child(pid_t pid, std::chrono::milliseconds grace) {
    if (pid <= 0 || reaped(pid))
        return;
    ::kill(pid, SIGTERM);
    const auto end = Clock::now() + grace;
    while (Clock::now() < end) {
        if (reaped(pid))
            return;
        std::this_thread::sleep_for(10ms);
    }
    ::kill(pid, SIGKILL);
    dlsm::wait_for(pid);
}

// A process's state letter from /proc/<pid>/stat ('Z' zombie), its parent; false when gone.
bool proc_stat(pid_t pid, char& state, pid_t& ppid) {
    const std::string s = slurp("/proc/" + std::to_string(pid) + "/stat");
    const auto close = s.rfind(')');
    if (close == std::string::npos || close + 4 > s.size())
        return false;
    std::istringstream rest(s.substr(close + 2));
    rest >> state >> ppid;
    return static_cast<bool>(rest);
}

bool is_descendant_of_self(pid_t pid) {
    const pid_t self = ::getpid();
    for (int depth = 0; depth < 64 && pid > 1; ++depth) {
        char state = 0;
        pid_t ppid = 0;
        if (!proc_stat(pid, state, ppid))
            return false;
        if (ppid == self)
            return true;
        pid = ppid;
    }
    return false;
}

// The entries of /proc/<pid>/environ (the environment it was started with).
std::vector<std::string> environ_of(pid_t pid) {
    const std::string env = slurp("/proc/" + std::to_string(pid) + "/environ");
    std::vector<std::string> out;
    std::size_t pos = 0;
    while (pos < env.size()) {
        const std::size_t end = std::min(env.find('\0', pos), env.size());
        out.push_back(env.substr(pos, end - pos));
        pos = end + 1;
    }
    return out;
}

bool under(const fs::path& p, const std::string& prefix) {
    const std::string s = p.string();
    return s.size() >= prefix.size() && s.compare(0, prefix.size(), prefix) == 0 &&
           (s.size() == prefix.size() || s[prefix.size()] == '/');
}

// A slurmstepd, or a process of a job (SLURM_JOB_ID in its environment): what the teardown may
// kill once the daemons are gone. Not, say, a shell someone opened in the fixture's folder.
bool is_job_leftover(pid_t pid) {
    const std::string comm = slurp("/proc/" + std::to_string(pid) + "/comm");
    if (comm.rfind("slurmstepd", 0) == 0)
        return true;
    const auto env = environ_of(pid);
    return std::any_of(env.begin(), env.end(),
                       [](const std::string& e) { return e.rfind("SLURM_JOB_ID=", 0) == 0; });
}

} // namespace

SlurmCluster::SlurmCluster(const fs::path& dir, int cpus_per_node)
    : SlurmCluster(dir, Options{cpus_per_node, 4000, {}, 30s}) {}

SlurmCluster::SlurmCluster(const fs::path& dir, const Options& options)
    : dir_(fs::absolute(dir)), conf_(dir_ / "slurm.conf"), options_(options) {
    if (::geteuid() != 0)
        throw std::runtime_error("Slurm fixture: must run as root (SlurmUser=root, slurmd)");
    try {
        start();
    } catch (...) {
        stop_all();
        throw;
    }
}

SlurmCluster::~SlurmCluster() {
    stop_all();
}

std::vector<std::string> SlurmCluster::env() const {
    return {"SLURM_CONF=" + conf_.string(), "OMPI_MCA_btl=self,tcp"};
}

std::vector<pid_t> SlurmCluster::daemon_pids() const {
    std::vector<pid_t> out;
    for (const pid_t p : {munged_, ctld_, slurmd1_, slurmd2_})
        if (p > 0)
            out.push_back(p);
    return out;
}

std::string SlurmCluster::log_tail(const std::string& log_name) const {
    std::string text;
    for (const auto& f : {log_dir() / (log_name + ".log"), log_dir() / (log_name + ".out")}) {
        const std::string t = tail_lines(slurp(f), 15);
        if (!t.empty())
            text += "\n--- " + f.string() + ":\n" + t;
    }
    return text.empty() ? "\n(no log written)" : text;
}

void SlurmCluster::fail(const std::string& what, const std::string& log_name) const {
    throw std::runtime_error("Slurm fixture in " + dir_.string() + ": " + what +
                             log_tail(log_name));
}

pid_t SlurmCluster::start_daemon(const std::string& name, const std::vector<std::string>& argv) {
    dlsm::SpawnOptions o;
    o.argv = argv;
    o.search_path = false;
    o.env_add = env();
    o.out = dlsm::Stdio::file(log_dir() / (name + ".out"));
    o.err = dlsm::Stdio::as_stdout();
    o.group = dlsm::ProcessGroup::NewSession;
    o.work_dir = dir_;
    pid_t pid = -1;
    try {
        pid = dlsm::spawn(o).pid;
    } catch (const std::exception& e) {
        fail(std::string("cannot start ") + name + ": " + e.what(), name);
    }
    tell_watchdog("+" + std::to_string(pid));
    return pid;
}

void SlurmCluster::stop_daemon(pid_t& pid, std::chrono::milliseconds grace) noexcept {
    if (pid <= 0)
        return;
    stop_child(pid, grace);
    tell_watchdog("-" + std::to_string(pid)); // reaped: the pid may be reused from now on
    pid = -1;
}

// The watchdog's script: "+PID" / "-PID" lines add and remove a daemon, "quit" ends it quietly;
// end of input without "quit" means the fixture's process is gone.
constexpr const char* kWatchdogScript = R"(pids=
while read -r w; do
  case $w in
    quit) exit 0 ;;
    +*) pids="$pids ${w#+}" ;;
    -*) keep=; for p in $pids; do [ "$p" = "${w#-}" ] || keep="$keep $p"; done; pids=$keep ;;
  esac
done
timeout 10 scancel --user=root
i=0
while [ $i -lt 50 ] && out=$(timeout 3 squeue -h -t PD,R,CG,CF,S -o %i) && [ -n "$out" ]; do
  sleep 0.2; i=$((i + 1))
done
[ -z "$pids" ] || kill -KILL $pids
)";

void SlurmCluster::start_watchdog() {
    dlsm::SpawnOptions o;
    o.argv = {"/bin/sh", "-c", kWatchdogScript};
    o.search_path = false;
    o.env_add = env();
    o.in = dlsm::Stdio::pipe();
    o.out = dlsm::Stdio::file(log_dir() / "watchdog.out");
    o.err = dlsm::Stdio::as_stdout();
    o.group = dlsm::ProcessGroup::NewSession; // outlives a Ctrl-C to the test's group
    auto child = dlsm::spawn(o);
    watchdog_ = child.pid;
    watchdog_fd_ = child.in.release(); // close-on-exec: no other child holds it open
}

void SlurmCluster::tell_watchdog(const std::string& line) noexcept {
    if (watchdog_fd_ < 0)
        return;
    // A watchdog that died must not kill this process with SIGPIPE.
    sigset_t pipe_set, old;
    sigemptyset(&pipe_set);
    sigaddset(&pipe_set, SIGPIPE);
    pthread_sigmask(SIG_BLOCK, &pipe_set, &old);
    const std::string l = line + "\n";
    if (::write(watchdog_fd_, l.data(), l.size()) < 0 && errno == EPIPE) {
        const timespec zero{};
        sigtimedwait(&pipe_set, nullptr, &zero);
    }
    pthread_sigmask(SIG_SETMASK, &old, nullptr);
}

void SlurmCluster::check_alive(pid_t pid, const std::string& name) const {
    int status = 0;
    if (::waitpid(pid, &status, WNOHANG) == pid)
        fail(name + " exited at start (status " + std::to_string(dlsm::exit_status_of(status)) +
                 ")",
             name);
}

void SlurmCluster::start() {
    const std::string munged = find_program("munged");
    const std::string slurmctld = find_program("slurmctld");
    const std::string slurmd = find_program("slurmd");
    for (const char* client : {"sinfo", "sbatch", "squeue", "scontrol", "scancel", "srun"})
        find_program(client);

    // munged refuses a socket folder that not everyone may enter, and a key folder others may
    // write to: the whole tree is 0755, the key 0600.
    for (const char* sub :
         {"", "munge", "log", "state", "spool/n1", "spool/n2", "tmp/n1", "tmp/n2"})
        fs::create_directories(dir_ / sub);
    for (const char* sub : {"", "munge", "log", "state", "spool", "tmp"})
        fs::permissions(dir_ / sub, fs::perms(0755));
    for (const char* sub : {"tmp/n1", "tmp/n2"}) // TmpFS of a node: jobs write there
        fs::permissions(dir_ / sub, fs::perms(01777));

    std::string key(128, '\0');
    if (::getrandom(key.data(), key.size(), 0) != static_cast<ssize_t>(key.size()))
        throw std::runtime_error("Slurm fixture: getrandom failed");
    write_file(dir_ / "munge" / "munge.key", key, 0600);
    // Debian's plugstack.conf includes a folder other packages fill: an empty one of our own.
    write_file(dir_ / "plugstack.conf", "");

    const auto ports = free_tcp_ports(3);
    const std::string host = short_hostname();
    const std::string d = dir_.string();
    const std::string socket = d + "/munge/munge.socket";
    std::ostringstream c;
    c << "# Written by tests/support/slurm_cluster.cpp: a throw-away cluster on one host.\n"
      << "ClusterName=" << cluster_name() << "\n"
      << "SlurmctldHost=" << host << "(127.0.0.1)\n"
      << "SlurmctldPort=" << ports[0] << "\n"
      << "SlurmUser=root\nSlurmdUser=root\n"
      << "AuthType=auth/munge\nAuthInfo=socket=" << socket << "\n"
      << "CredType=cred/munge\n"
      << "ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\n"
      << "JobAcctGatherType=jobacct_gather/none\nSwitchType=switch/none\n"
      << "MpiDefault=none\n"
      << "SelectType=select/cons_tres\nSelectTypeParameters=CR_Core\n"
      << "AccountingStorageType=accounting_storage/none\n"
      << "JobCompType=jobcomp/filetxt\nJobCompLoc=" << d << "/log/jobcomp.txt\n"
      << "MinJobAge=3600\nKillWait=5\nReturnToService=2\nInactiveLimit=0\nMailProg=/bin/true\n"
      // Submit-time scheduling not delayed, the main loop every second: a job on free nodes
      // runs 0.1-1 s after sbatch.
      << "SchedulerParameters=sched_interval=1,batch_sched_delay=0,sched_min_interval=0\n"
      << "SlurmdParameters=config_overrides\n"
      << "SlurmdSpoolDir=" << d << "/spool/%n\n"
      << "TmpFS=" << d << "/tmp/%n\n"
      << "PlugStackConfig=" << d << "/plugstack.conf\n"
      << "StateSaveLocation=" << d << "/state\n"
      << "SlurmctldPidFile=" << d << "/state/slurmctld.pid\n"
      << "SlurmdPidFile=" << d << "/spool/slurmd-%n.pid\n"
      << "SlurmctldLogFile=" << d << "/log/slurmctld.log\n"
      << "SlurmdLogFile=" << d << "/log/slurmd-%n.log\n";
    for (int n = 1; n <= 2; ++n)
        c << "NodeName=n" << n << " NodeHostname=" << host
          << " NodeAddr=127.0.0.1 Port=" << ports[static_cast<std::size_t>(n)]
          << " CPUs=" << options_.cpus_per_node << " RealMemory=" << options_.real_memory_mb
          << " State=UNKNOWN\n";
    c << "PartitionName=" << partition() << " Nodes=n1,n2 Default=YES MaxTime=INFINITE State=UP\n"
      << "PartitionName=small Nodes=n1 MaxTime=INFINITE State=UP\n";
    for (const auto& line : options_.conf)
        c << line << "\n";
    write_file(conf_, c.str());

    start_watchdog();

    munged_ = start_daemon(
        "munged", {munged, "-F", "--socket=" + socket, "--key-file=" + d + "/munge/munge.key",
                   "--log-file=" + d + "/log/munged.log", "--pid-file=" + d + "/munge/munged.pid",
                   "--seed-file=" + d + "/munge/munged.seed"});
    const auto munge_end = Clock::now() + options_.start_timeout;
    while (!fs::exists(socket)) {
        check_alive(munged_, "munged");
        if (Clock::now() > munge_end)
            fail("munged did not create its socket in time", "munged");
        std::this_thread::sleep_for(10ms);
    }

    // -c: a fresh state (the folder may hold an earlier fixture's).
    ctld_ = start_daemon("slurmctld", {slurmctld, "-D", "-c", "-f", conf_.string()});
    slurmd1_ = start_daemon("slurmd-n1", {slurmd, "-D", "-N", "n1", "-f", conf_.string()});
    slurmd2_ = start_daemon("slurmd-n2", {slurmd, "-D", "-N", "n2", "-f", conf_.string()});

    // Both nodes idle in the default partition: `sinfo -N` prints one line per node.
    const auto end = Clock::now() + options_.start_timeout;
    std::string last;
    for (;;) {
        check_alive(munged_, "munged");
        check_alive(ctld_, "slurmctld");
        check_alive(slurmd1_, "slurmd-n1");
        check_alive(slurmd2_, "slurmd-n2");
        const auto r = run({"sinfo", "-h", "-N", "-p", partition(), "-o", "%N %t"}, 10s);
        last = r.output;
        if (r.status == 0 && last.find("n1 idle") != std::string::npos &&
            last.find("n2 idle") != std::string::npos)
            return;
        if (Clock::now() > end)
            fail("nodes not idle after " + std::to_string(options_.start_timeout.count()) +
                     " s; sinfo said: " + last,
                 "slurmctld");
        std::this_thread::sleep_for(50ms);
    }
}

SlurmCluster::Result SlurmCluster::run(const std::vector<std::string>& argv,
                                       std::chrono::seconds timeout) const {
    dlsm::SpawnOptions o;
    o.argv = argv;
    o.env_add = env();
    o.out = dlsm::Stdio::pipe();
    o.err = dlsm::Stdio::as_stdout();
    dlsm::CaptureOptions cap;
    cap.timeout = timeout;
    cap.max_bytes = 4 << 20;
    try {
        const auto c = dlsm::run_captured(o, cap);
        return {c.exit_status(), c.output, c.timed_out};
    } catch (const std::exception& e) {
        throw std::runtime_error(std::string("Slurm fixture: ") + e.what());
    }
}

void SlurmCluster::stop_controller() {
    stop_daemon(ctld_, 20s);
}

void SlurmCluster::start_controller() {
    if (ctld_ > 0)
        return;
    ctld_ = start_daemon("slurmctld", {find_program("slurmctld"), "-D", "-f", conf_.string()});
    const auto end = Clock::now() + options_.start_timeout;
    for (;;) {
        check_alive(ctld_, "slurmctld");
        const auto r = run({"scontrol", "ping"}, 10s);
        if (r.status == 0 && r.output.find("is UP") != std::string::npos)
            return;
        if (Clock::now() > end)
            fail("slurmctld does not answer after restart: " + r.output, "slurmctld");
        std::this_thread::sleep_for(50ms);
    }
}

void SlurmCluster::stop_all() noexcept {
    try {
        if (ctld_ > 0 && !reaped(ctld_)) {
            // Every job cancelled, then waited for: steps outlive a stopped slurmd.
            run({"scancel", "--user=root"}, 15s);
            const auto end = Clock::now() + 20s;
            while (Clock::now() < end) {
                const auto r =
                    run({"squeue", "-h", "-t", "PD,R,CG,CF,S,RQ,RS,SO,ST", "-o", "%i"}, 10s);
                if (r.status == 0 && r.output.empty())
                    break;
                std::this_thread::sleep_for(50ms);
            }
        }
    } catch (...) {
    }
    stop_daemon(slurmd1_, 10s);
    stop_daemon(slurmd2_, 10s);
    stop_daemon(ctld_, 10s);
    stop_daemon(munged_, 10s);
    tell_watchdog("quit");
    if (watchdog_fd_ >= 0)
        ::close(watchdog_fd_);
    watchdog_fd_ = -1;
    if (watchdog_ > 0)
        dlsm::wait_for(watchdog_); // it has read "quit", or end of input: exits at once
    watchdog_ = -1;
    // What Slurm left of jobs (slurmstepd is re-parented to init, tasks under it), not the
    // test's own children (a daemon under test whose state folder lies under dir_).
    try {
        for (int round = 0; round < 50; ++round) {
            std::vector<pid_t> strays;
            for (const pid_t p : processes_under(dir_))
                if (!is_descendant_of_self(p) && is_job_leftover(p))
                    strays.push_back(p);
            if (strays.empty())
                break;
            for (const pid_t p : strays)
                ::kill(p, SIGKILL);
            std::this_thread::sleep_for(20ms);
        }
    } catch (...) {
    }
}

std::vector<pid_t> SlurmCluster::processes_under(const fs::path& dir) {
    const std::string prefix = fs::absolute(dir).lexically_normal().string();
    const std::string conf_entry = "SLURM_CONF=" + prefix + "/slurm.conf";
    const pid_t self = ::getpid();
    std::vector<pid_t> out;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator("/proc", ec)) {
        const std::string name = e.path().filename().string();
        if (name.empty() || !std::all_of(name.begin(), name.end(), ::isdigit))
            continue;
        const pid_t pid = static_cast<pid_t>(std::stol(name));
        char state = 0;
        pid_t ppid = 0;
        if (pid == self || !proc_stat(pid, state, ppid) || state == 'Z' || state == 'X')
            continue;
        bool hit = false;
        std::error_code ec2;
        for (const char* link : {"exe", "cwd"}) {
            const auto target = fs::read_symlink(e.path() / link, ec2);
            hit = hit || (!ec2 && under(target, prefix));
        }
        if (!hit) {
            for (const auto& fd : fs::directory_iterator(e.path() / "fd", ec2)) {
                std::error_code ec3;
                const auto target = fs::read_symlink(fd.path(), ec3);
                if (!ec3 && under(target, prefix)) {
                    hit = true;
                    break;
                }
            }
        }
        if (!hit) {
            const auto env = environ_of(pid);
            hit = std::find(env.begin(), env.end(), conf_entry) != env.end();
        }
        if (hit)
            out.push_back(pid);
    }
    return out;
}

} // namespace dlsm::test
