// SlurmBackend: each attempt is a Slurm batch job (slurm_backend.hpp has the files and rules).
#include "slurm_backend.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <map>
#include <optional>
#include <unordered_map>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "dlsm/base/atomic_file.hpp"
#include "dlsm/base/error.hpp"
#include "dlsm/base/paths.hpp"
#include "dlsm/base/process.hpp"
#include "dlsm/base/time.hpp"
#include "dlsm/base/untrusted_text.hpp"
#include "dlsm/protocol/protocol.hpp"
#include "job_store.hpp"
#include "posix_util.hpp"

namespace dlsm::server {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// Options dlsmd sets itself (or that would change what the job is): never from a user, never
// in an administrator's allow-list.
const std::set<std::string>& reserved_options() {
    static const std::set<std::string> r{
        "account",   "array",       "batch",       "chdir",        "comment",    "cpus-per-task",
        "error",     "export",      "export-file", "get-user-env", "hold",       "input",
        "job-name",  "mem-per-cpu", "nodes",       "ntasks",       "open-mode",  "output",
        "parsable",  "partition",   "qos",         "requeue",      "no-requeue", "signal",
        "test-only", "time",        "uid",         "gid",          "wait",       "wrap",
        "chdir"};
    return r;
}

std::string slurm_path_pattern(const fs::path& p) {
    // sbatch expands %-patterns in --output/--error: a literal % is %%.
    std::string out;
    for (char c : p.string()) {
        out += c;
        if (c == '%')
            out += '%';
    }
    return out;
}

// A short, printable excerpt of a command's output for a message (at most `max` bytes).
std::string excerpt(const std::string& text, std::size_t max = 600) {
    std::string t = text;
    while (!t.empty() && (t.back() == '\n' || t.back() == ' '))
        t.pop_back();
    if (t.size() > max)
        t = "…" + t.substr(t.size() - max);
    std::string out;
    for (unsigned char c : t)
        out += (c == '\n' || c == '\t') ? ' ' : (c < 0x20 || c == 0x7f) ? '?' : char(c);
    return out;
}

// At most `max` bytes of a file ("" when it cannot be opened). The buffer follows the file's
// size, not `max`: a buffer of `max` bytes filled per call cost the poll's 64 MiB bound ~150 ms
// of CPU per squeue answer, whatever its length (bench/slurm).
std::string read_small(const fs::path& path, std::size_t max = 1 << 16) {
    UniqueFd fd(::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NOFOLLOW));
    if (!fd)
        return {};
    struct stat st {};
    std::size_t want = 4096;
    if (::fstat(fd.get(), &st) == 0 && st.st_size > 0)
        want = std::size_t(st.st_size) + 1; // + 1: the end is seen by the first read
    std::string buf;
    std::size_t used = 0;
    while (used < max) {
        buf.resize(std::min(max, std::max(want, used + 4096)));
        const ssize_t n = ::read(fd.get(), buf.data() + used, buf.size() - used);
        if (n <= 0)
            break;
        used += std::size_t(n);
    }
    buf.resize(used);
    return buf;
}

json read_json(const fs::path& path) {
    const auto text = read_small(path);
    if (text.empty())
        return json();
    auto j = json::parse(text, nullptr, false);
    return j.is_object() ? j : json();
}

// A field of an attempt file (written by dlsmd or by the batch script from its environment):
// the value if it has the expected type, else the default; never throws.
std::string text_field(const json& j, const char* key, std::size_t max) {
    const auto it = j.find(key);
    return it != j.end() && it->is_string() ? it->get<std::string>().substr(0, max) : std::string();
}
std::int64_t int_field(const json& j, const char* key) {
    const auto it = j.find(key);
    return it != j.end() && it->is_number_integer() ? it->get<std::int64_t>() : 0;
}

bool is_slurm_id(std::string_view s) {
    return !s.empty() && s.size() <= 20 &&
           std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; });
}

// sbatch --parsable prints "ID" or "ID;CLUSTER".
std::string parse_sbatch_reply(const std::string& out) {
    std::string line = out.substr(0, out.find('\n'));
    line = line.substr(0, line.find(';'));
    while (!line.empty() && (line.back() == '\r' || line.back() == ' '))
        line.pop_back();
    return is_slurm_id(line) ? line : std::string();
}

} // namespace

void check_allowed_options(const std::set<std::string>& allowed) {
    for (const auto& name : allowed) {
        const bool form = !name.empty() && name.size() <= 32 && name[0] >= 'a' && name[0] <= 'z' &&
                          std::all_of(name.begin(), name.end(), [](char c) {
                              return (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '-';
                          });
        if (!form) {
            throw Error(ErrorCode::InvalidConfig,
                        "--sbatch-allow " + text::quoted(name, 64, text::Escape::NonPrintable) +
                            ": an sbatch long option's name without \"--\" (a-z 0-9 -)");
        }
        for (const auto& r : reserved_options()) {
            // sbatch takes any unambiguous abbreviation (--out for --output): a prefix of a
            // reserved name is that name.
            if (r.compare(0, name.size(), name) == 0) {
                throw Error(ErrorCode::InvalidConfig,
                            "--sbatch-allow " + name + ": " +
                                (r == name ? "dlsmd sets this option itself (or it has its own "
                                             "`dlsm submit` option)"
                                           : "sbatch would read it as --" + r +
                                                 ", which dlsmd sets itself") +
                                "; it cannot be allowed as a free sbatch option");
            }
        }
    }
}

std::string slurm_job_name(const std::string& job_id, int attempt) {
    return "dlsm-" + job_id + "-" + std::to_string(attempt);
}

std::string shell_quote(std::string_view text) {
    std::string out = "'";
    for (char c : text) {
        if (c == '\'')
            out += "'\\''";
        else
            out += c;
    }
    return out + "'";
}

std::vector<std::string> sbatch_argv(const SlurmConfig& c, const LaunchSpec& spec,
                                     const fs::path& script) {
    const auto& s = spec.spec.scheduler;
    std::vector<std::string> a{c.sbatch,
                               "--parsable",
                               "--job-name=" + slurm_job_name(spec.job_id, spec.attempt),
                               "--comment=dlsm job " + spec.job_id + " attempt " +
                                   std::to_string(spec.attempt),
                               "--chdir=" + spec.work_dir.string(),
                               "--output=" + slurm_path_pattern(spec.stdout_path),
                               "--error=" + slurm_path_pattern(spec.stderr_path),
                               "--open-mode=append",
                               "--no-requeue",
                               "--export=ALL",
                               "--ntasks=" + std::to_string(spec.spec.ranks),
                               "--cpus-per-task=" + std::to_string(spec.spec.threads)};
    if (s.nodes > 0)
        a.push_back("--nodes=" + std::to_string(s.nodes));
    if (!s.time.empty())
        a.push_back("--time=" + s.time);
    if (!s.partition.empty())
        a.push_back("--partition=" + s.partition);
    if (!s.account.empty())
        a.push_back("--account=" + s.account);
    if (!s.qos.empty())
        a.push_back("--qos=" + s.qos);
    if (!s.mem_per_cpu.empty())
        a.push_back("--mem-per-cpu=" + s.mem_per_cpu);
    // The ranks get SIGTERM this long before the wall time: they write a checkpoint and exit 3
    // (a limit shorter than twice the warning is warned at its half).
    int warn = std::max(1, c.warn_s);
    if (s.time_s > 0)
        warn = int(std::min<std::int64_t>(warn, std::max<std::int64_t>(1, s.time_s / 2)));
    a.push_back("--signal=TERM@" + std::to_string(std::min(warn, 65535)));
    for (const auto& [name, value] : s.options)
        a.push_back(value.empty() ? "--" + name : "--" + name + "=" + value);
    a.push_back(script.string());
    return a;
}

std::string batch_script(const SlurmConfig& c, const LaunchSpec& spec) {
    std::string cmd = shell_quote(c.srun) + " --mpi=pmix --kill-on-bad-exit=1";
    for (const auto& x : c.srun_args)
        cmd += " " + shell_quote(x);
    for (const auto& x : spec.solver)
        cmd += " " + shell_quote(x);
    const std::string dir = shell_quote(spec.attempt_dir.string());
    std::string s;
    s += "#!/bin/bash\n";
    s += "# dlsm job " + spec.job_id + ", attempt " + std::to_string(spec.attempt) +
         ": written by dlsmd and submitted with the sbatch command in sbatch.json.\n";
    s += "# Runs the solver's ranks with srun (PMIx), records srun's exit status in exit.json\n";
    s += "# (a temporary file, fsynced, renamed) and exits with it.\n";
    s += "set -u\n";
    s += "attempt=" + dir + "\n";
    s += "now() { date -u +%Y-%m-%dT%H:%M:%S.%3NZ; }\n";
    s += "put() { printf '%s\\n' \"$2\" > \"$attempt/$1.tmp\" && sync \"$attempt/$1.tmp\" && "
         "mv -f \"$attempt/$1.tmp\" \"$attempt/$1\"; }\n";
    s += "put started.json \"{\\\"slurm_job_id\\\":\\\"${SLURM_JOB_ID:-}\\\",\\\"nodes\\\":\\\"${"
         "SLURM_JOB_NODELIST:-}\\\",\\\"started\\\":\\\"$(now)\\\"}\"\n";
    s += "export OMP_NUM_THREADS=" + std::to_string(spec.spec.threads) + "\n";
    for (const auto& e : spec.env) {
        const auto eq = e.find('=');
        if (eq == std::string::npos || e.compare(0, eq, "OMP_NUM_THREADS") == 0)
            continue;
        s += "export " + e.substr(0, eq) + "=" + shell_quote(e.substr(eq + 1)) + "\n";
    }
    s += cmd + "\n";
    s += "rc=$?\n";
    s += "put exit.json \"{\\\"exit_code\\\":$rc,\\\"finished\\\":\\\"$(now)\\\",\\\"slurm_job_"
         "id\\\":\\\"${SLURM_JOB_ID:-}\\\"}\"\n";
    s += "exit $rc\n";
    return s;
}

std::vector<QueueRow> parse_squeue(std::string_view out) {
    std::vector<QueueRow> rows;
    std::size_t pos = 0;
    while (pos < out.size()) {
        std::size_t nl = out.find('\n', pos);
        if (nl == std::string_view::npos)
            nl = out.size();
        std::string_view line = out.substr(pos, nl - pos);
        pos = nl + 1;
        QueueRow r;
        std::string* fields[] = {&r.id, &r.state, &r.reason, &r.nodes};
        bool ok = true;
        for (std::string* f : fields) {
            const std::size_t bar = line.find('|');
            if (bar == std::string_view::npos) {
                ok = false;
                break;
            }
            *f = std::string(line.substr(0, bar));
            line.remove_prefix(bar + 1);
        }
        if (!ok || !is_slurm_id(r.id) || r.state.empty())
            continue;
        r.name = std::string(line);
        if (r.reason == "None" || r.reason == "(null)")
            r.reason.clear();
        if (r.nodes == "(null)")
            r.nodes.clear();
        // Bounded as job.json's reader bounds them (a long node list would make the job
        // record unreadable after a restart).
        r.state.resize(std::min(r.state.size(), kMaxBatchState));
        r.reason.resize(std::min(r.reason.size(), kMaxBatchReason));
        r.nodes.resize(std::min(r.nodes.size(), kMaxBatchNodes));
        rows.push_back(std::move(r));
    }
    return rows;
}

BatchPhase batch_phase(std::string_view s) {
    static const std::set<std::string_view> waiting{"PENDING",      "REQUEUED",      "REQUEUE_FED",
                                                    "REQUEUE_HOLD", "RESV_DEL_HOLD", "SUSPENDED",
                                                    "STOPPED",      "RESIZING"};
    static const std::set<std::string_view> running{"CONFIGURING", "RUNNING",   "COMPLETING",
                                                    "STAGE_OUT",   "SIGNALING", "POWER_UP_NODE",
                                                    "UPDATE_DB"};
    if (waiting.count(s))
        return BatchPhase::Waiting;
    if (running.count(s))
        return BatchPhase::Running;
    return BatchPhase::Ended;
}

namespace {

class SlurmBackend final : public Backend {
public:
    explicit SlurmBackend(const SlurmConfig& c) : c_(c) {
        for (const std::string* p : {&c_.sbatch, &c_.squeue, &c_.scancel}) {
            if (!find_in_path(*p) || !is_executable_file(*find_in_path(*p))) {
                throw Error(ErrorCode::Io,
                            "the slurm backend needs " + *p +
                                " (not found in PATH): run dlsmd on a Slurm login node, or "
                                "give its path");
            }
        }
        check_allowed_options(c_.allowed_options);
        make_private_dir(c_.work_dir);
        describe_ = query_cluster();
    }

    const char* name() const override { return "slurm"; }

    void check_spec(const protocol::JobSpec& spec) const override {
        for (const auto& [name, value] : spec.scheduler.options) {
            if (c_.allowed_options.count(name))
                continue;
            std::string allowed;
            for (const auto& a : c_.allowed_options)
                allowed += (allowed.empty() ? "" : ", ") + a;
            throw protocol::ProtocolError(
                protocol::Code::InvalidField,
                "spec.sbatch." + name + ": this daemon does not allow sbatch option --" + name +
                    (allowed.empty() ? std::string(" (it allows none: its administrator lists "
                                                   "them with dlsmd --sbatch-allow)")
                                     : " (it allows: " + allowed + ")"),
                "spec.sbatch");
        }
        if (spec.scheduler.nodes > spec.ranks) {
            throw protocol::ProtocolError(protocol::Code::InvalidField,
                                          "spec.nodes: " + std::to_string(spec.scheduler.nodes) +
                                              " nodes for " + std::to_string(spec.ranks) +
                                              " ranks: give at least one rank per node",
                                          "spec.nodes");
        }
    }

    void launch(const LaunchSpec& spec) override {
        const fs::path dir = spec.attempt_dir;
        if (fs::exists(dir / "slurm.json") || fs::exists(dir / "exit.json"))
            throw Error(ErrorCode::Internal, dir.string() + ": this attempt was already submitted");
        const fs::path script = dir / "job.sbatch";
        const auto argv = sbatch_argv(c_, spec, script);
        // Only submit.json must survive a power cut (it is the reconciliation key); the script
        // and the argv are written again by any new launch, so they skip the fsyncs.
        AtomicWrite quick;
        quick.durable = false;
        quick.mode = 0700;
        write_file_atomic(script, batch_script(c_, spec), quick);
        quick.mode = 0600;
        write_file_atomic(dir / "sbatch.json", json{{"argv", argv}}.dump(2) + "\n", quick);
        const std::int64_t now = unix_ms();
        const std::string name = slurm_job_name(spec.job_id, spec.attempt);
        // The intent is durable before sbatch can reach the controller: a daemon that dies
        // now reconciles by the job name instead of submitting twice.
        write_file_atomic(
            dir / "submit.json",
            json{{"job_name", name}, {"intent", utc_iso_millis(now)}, {"intent_ms", now}}.dump() +
                "\n");
        std::error_code ec;
        fs::remove(dir / "submit_failed.json", ec);
        Tracked& t = tracked_[dir.string()];
        t = Tracked{};
        t.loaded = true;
        t.has_intent = true;
        t.name = name;
        t.intent_ms = now;
        t.seen_ms = now;
        const pid_t pid = start_sbatch(dir, argv, t, now); // throws: nothing was submitted
        spdlog::info("job {}: attempt {}: sbatch started (pid {})", spec.job_id, spec.attempt, pid);
    }

    Observation observe(const fs::path& dir) override {
        const std::int64_t now = unix_ms();
        Tracked& t = track(dir, now);
        Observation ob;
        ob.batch = t.batch;
        ob.handle = t.id.empty() ? "Slurm job (submitting)" : "Slurm job " + t.id;
        if (auto e = read_exit_info(dir)) {
            ob.kind = Observation::Kind::Exited;
            ob.exit = *e;
            // The batch script exits with srun's status: Slurm's final word follows from it.
            if (!ob.batch.id.empty() && e->exit_code) {
                ob.batch.state = *e->exit_code == 0 ? "COMPLETED" : "FAILED";
                ob.batch.reason = *e->exit_code == 0 ? "" : "NonZeroExitCode";
            }
            t.ended = true;
            return ob;
        }
        if (t.id.empty()) {
            if (!t.has_intent) {
                ob.kind = Observation::Kind::NotStarted;
                return ob;
            }
            if (!t.submit_error.empty()) {
                ob.kind = Observation::Kind::Exited;
                ob.exit.message = t.submit_error;
                t.ended = true;
                return ob;
            }
            if (t.submitting || t.retry_at_ms || orphan_sbatch_alive(dir)) {
                ob.kind = Observation::Kind::Starting;
                ob.message = "submitting to Slurm";
                return ob;
            }
            // No sbatch runs for it: its reply was lost (a daemon killed, a timeout). Slurm
            // has the job under its name, or never got it.
            if (adopt(dir, t, parse_sbatch_reply(read_small(dir / "sbatch.out")), now)) {
                // fall through with the id
            } else if (poll_.ok && poll_.started_ms > t.intent_ms) {
                if (auto it = poll_.by_name.find(t.name); it != poll_.by_name.end()) {
                    adopt(dir, t, it->second.id, now);
                    spdlog::info("{}: reconciled: Slurm has {} as job {}", dir.string(), t.name,
                                 t.id);
                } else {
                    ob.kind = Observation::Kind::NotStarted; // safe to submit (again)
                    ob.message = "sbatch gave no answer and Slurm has no job named " + t.name +
                                 ": the attempt was never submitted (`dlsm restart` submits it)";
                    t.has_intent = false;
                    return ob;
                }
            } else {
                want_poll(now);
                ob.kind = Observation::Kind::Starting;
                ob.message = "submitting to Slurm (asking squeue whether it arrived)";
                return ob;
            }
            ob.handle = "Slurm job " + t.id;
        }
        // The id is known.
        const bool fresh = poll_.ok && poll_.started_ms > t.submitted_ms;
        const auto row = fresh ? poll_.by_id.find(t.id) : poll_.by_id.end();
        if (fresh && row != poll_.by_id.end()) {
            t.batch = {t.id, row->second.state, row->second.reason, row->second.nodes};
            ob.batch = t.batch;
            switch (batch_phase(row->second.state)) {
            case BatchPhase::Waiting:
                t.kind = Observation::Kind::Starting;
                t.ended_seen_ms = 0;
                break;
            case BatchPhase::Running:
                t.kind = Observation::Kind::Running;
                t.ended_seen_ms = 0;
                break;
            case BatchPhase::Ended:
                if (t.ended_seen_ms == 0)
                    t.ended_seen_ms = now;
                if (now - t.ended_seen_ms >= std::int64_t(c_.exit_record_grace_s * 1000)) {
                    ob.kind = Observation::Kind::Exited;
                    ob.exit.message =
                        "Slurm ended job " + t.id + " as " + row->second.state +
                        (row->second.reason.empty() ? std::string()
                                                    : " (" + row->second.reason + ")") +
                        " before the solver's exit was recorded";
                    ob.stopped_at_limit =
                        row->second.state == "TIMEOUT" || row->second.state == "PREEMPTED";
                    t.ended = true;
                    return ob;
                }
                want_poll(now);
                break; // the exit record may still be on its way
            }
        } else if (fresh) {
            ob.kind = Observation::Kind::Lost;
            ob.message = "Slurm no longer knows job " + t.id +
                         " and its batch script recorded no exit (see `dlsm logs`)";
            t.ended = true;
            return ob;
        }
        ob.kind = t.kind;
        if (ob.kind == Observation::Kind::Starting && !t.batch.state.empty()) {
            ob.message = "Slurm job " + t.id + " " + t.batch.state +
                         (t.batch.reason.empty() ? "" : " (" + t.batch.reason + ")");
        }
        return ob;
    }

    void terminate(const fs::path& dir) override {
        const std::int64_t now = unix_ms();
        Tracked& t = track(dir, now);
        if (t.ended)
            return;
        if (t.id.empty()) {
            t.cancel_wanted = true; // scancel as soon as the id is known
            return;
        }
        if (now - t.last_signal_ms < std::int64_t(c_.cancel_repeat_s * 1000))
            return;
        t.last_signal_ms = now;
        // A job that waits has no ranks to checkpoint: it is simply taken out of the queue.
        if (t.kind != Observation::Kind::Running)
            scancel(dir, {"--quiet", t.id});
        else // the steps (srun's ranks) only; --state: a pending job would hang scancel ~95 s
            scancel(dir, {"--quiet", "--state=RUNNING", "--signal=TERM", t.id});
        want_poll(now);
    }

    int kill_all(const fs::path& dir) override {
        const std::int64_t now = unix_ms();
        Tracked& t = track(dir, now);
        if (t.ended)
            return 0;
        if (t.id.empty()) {
            t.cancel_wanted = true;
            return 0;
        }
        if (now - t.last_kill_ms < std::int64_t(c_.cancel_repeat_s * 1000))
            return 0;
        t.last_kill_ms = now;
        scancel(dir, {"--quiet", t.id});
        want_poll(now);
        return 1;
    }

    std::vector<pid_t> processes(const fs::path&) override { return {}; }

    bool reaped(pid_t pid, int status) override {
        for (auto& cmd : commands_) {
            if (cmd.pid == pid) {
                cmd.status = status;
                return true;
            }
        }
        return false;
    }

    bool tick(std::int64_t now) override {
        bool changed = false;
        for (auto it = commands_.begin(); it != commands_.end();) {
            if (!it->status) {
                if (now >= it->deadline_ms && !it->killed) {
                    ::kill(-it->pid, SIGKILL);
                    ::kill(it->pid, SIGKILL);
                    it->killed = true;
                    spdlog::warn("{} (pid {}) took over {} s: killed", kind_name(it->kind), it->pid,
                                 c_.command_timeout_s);
                }
                ++it;
                continue;
            }
            finished(*it, now);
            changed = true;
            it = commands_.erase(it);
        }
        for (auto& [dir, t] : tracked_) {
            if (t.retry_at_ms && now >= t.retry_at_ms && !t.cancel_wanted) {
                t.retry_at_ms = 0;
                resubmit(dir, t, now);
                changed = true;
            }
        }
        // Forget attempts the daemon no longer looks at (ended ones, or removed jobs).
        for (auto it = tracked_.begin(); it != tracked_.end();) {
            it = now - it->second.seen_ms > 120000 ? tracked_.erase(it) : std::next(it);
        }
        const bool active = std::any_of(tracked_.begin(), tracked_.end(),
                                        [](const auto& kv) { return !kv.second.ended; });
        if (active && !polling_ && now >= next_poll_ms_)
            start_poll(now);
        return changed;
    }

    std::int64_t next_tick_ms() const override {
        std::int64_t next = next_poll_ms_;
        for (const auto& cmd : commands_)
            next = std::min(next, cmd.deadline_ms);
        return next;
    }

    json describe() const override { return describe_; }

private:
    struct Command {
        pid_t pid;
        enum Kind { Submit, Poll, Cancel } kind;
        fs::path dir; // the attempt's (Submit, Cancel)
        std::int64_t started_ms, deadline_ms;
        std::optional<int> status; // set by reaped()
        bool killed;
    };
    static const char* kind_name(Command::Kind k) {
        return k == Command::Submit ? "sbatch" : k == Command::Poll ? "squeue" : "scancel";
    }

    // What the backend knows of one attempt (rebuilt from its folder after a restart).
    struct Tracked {
        std::string name, id;
        bool has_intent = false;
        std::int64_t intent_ms = 0, submitted_ms = 0;
        bool submitting = false; // our sbatch child runs
        std::string submit_error;
        Observation::Kind kind = Observation::Kind::Starting; // from the last poll
        Observation::Batch batch;
        std::int64_t ended_seen_ms = 0;
        std::int64_t last_signal_ms = 0, last_kill_ms = 0;
        bool cancel_wanted = false;
        bool ended = false;
        int retries = 0;              // sbatch runs after a transient failure
        std::int64_t retry_at_ms = 0; // the next one (0: none due)
        std::int64_t seen_ms = 0;
        bool loaded = false;
    };

    struct Poll {
        bool ok = false;
        std::int64_t started_ms = 0;
        std::unordered_map<std::string, QueueRow> by_id, by_name;
    };

    std::int64_t timeout_ms() const { return std::int64_t(c_.command_timeout_s * 1000); }

    Tracked& track(const fs::path& dir, std::int64_t now) {
        Tracked& t = tracked_[dir.string()];
        t.seen_ms = now;
        if (t.loaded)
            return t;
        t.loaded = true;
        const json intent = read_json(dir / "submit.json");
        if (intent.is_object()) {
            t.has_intent = true;
            t.name = text_field(intent, "job_name", 128);
            t.intent_ms = int_field(intent, "intent_ms");
        }
        const json s = read_json(dir / "slurm.json");
        if (s.is_object() && is_slurm_id(text_field(s, "job_id", kMaxBatchId))) {
            t.id = text_field(s, "job_id", kMaxBatchId);
            t.submitted_ms = int_field(s, "submitted_ms");
            t.batch.id = t.id;
        }
        const json failed = read_json(dir / "submit_failed.json");
        if (failed.is_object()) {
            t.submit_error = text_field(failed, "message", 2000);
            if (t.submit_error.empty())
                t.submit_error = "sbatch refused the job";
        }
        const json started = read_json(dir / "started.json");
        if (started.is_object()) {
            t.kind = Observation::Kind::Running;
            t.batch.nodes = text_field(started, "nodes", kMaxBatchNodes);
        }
        return t;
    }

    static constexpr int kMaxSubmitRetries = 30;
    static constexpr std::int64_t kSubmitRetryMs = 10000;

    // sbatch's words when the controller did not answer (nothing was submitted then).
    static bool transient_failure(const std::string& err) {
        for (const char* s :
             {"Unable to contact slurm controller", "Socket timed out", "temporarily unable",
              "Slurm backup controller in standby", "Communication connection failure"}) {
            if (err.find(s) != std::string::npos)
                return true;
        }
        return false;
    }

    // sbatch again with the argv of sbatch.json (after a transient failure).
    void resubmit(const std::string& dir_text, Tracked& t, std::int64_t now) {
        const fs::path dir(dir_text);
        const json saved = read_json(dir / "sbatch.json");
        if (!saved.is_object() || !saved.contains("argv") || !saved["argv"].is_array()) {
            t.submit_error = "sbatch.json is missing or damaged: cannot submit again";
            return;
        }
        try {
            start_sbatch(dir, saved["argv"].get<std::vector<std::string>>(), t, now);
        } catch (const std::exception& e) {
            t.submit_error = std::string("cannot run sbatch again: ") + e.what();
        }
    }

    // Starts sbatch (its output to sbatch.out/err, its pid and start time to sbatch.pid, so
    // that a restarted daemon can tell whether it still runs). Throws SpawnError.
    pid_t start_sbatch(const fs::path& dir, const std::vector<std::string>& argv, Tracked& t,
                       std::int64_t now) {
        std::error_code ec;
        for (const char* f : {"sbatch.out", "sbatch.err", "sbatch.pid"})
            fs::remove(dir / f, ec);
        SpawnOptions o;
        o.argv = argv;
        o.out = Stdio::file(dir / "sbatch.out");
        o.err = Stdio::file(dir / "sbatch.err");
        o.work_dir = dir.parent_path().parent_path(); // the job's folder (sbatch --chdir too)
        o.group = ProcessGroup::NewGroup;
        const Child child = spawn(o);
        if (auto st = read_proc_stat(child.pid)) {
            AtomicWrite quick; // moot after a power cut: the process dies with it
            quick.durable = false;
            quick.mode = 0600;
            write_file_atomic(dir / "sbatch.pid",
                              json{{"pid", child.pid}, {"start_ticks", st->start_ticks}}.dump(),
                              quick);
        }
        t.submitting = true;
        commands_.push_back(
            {child.pid, Command::Submit, dir, now, now + timeout_ms(), std::nullopt, false});
        return child.pid;
    }

    bool orphan_sbatch_alive(const fs::path& dir) const {
        const json p = read_json(dir / "sbatch.pid");
        return p.is_object() && int_field(p, "pid") > 0 && int_field(p, "pid") <= INT32_MAX &&
               process_matches(pid_t(int_field(p, "pid")), std::uint64_t(std::max<std::int64_t>(
                                                               0, int_field(p, "start_ticks"))));
    }

    bool adopt(const fs::path& dir, Tracked& t, const std::string& id, std::int64_t now) {
        if (!is_slurm_id(id))
            return false;
        write_file_atomic(dir / "slurm.json", json{{"job_id", id},
                                                   {"job_name", t.name},
                                                   {"submitted", utc_iso_millis(now)},
                                                   {"submitted_ms", now}}
                                                      .dump() +
                                                  "\n");
        t.id = id;
        t.batch.id = id;
        t.submitted_ms = now;
        if (t.cancel_wanted)
            scancel(dir, {"--quiet", id});
        want_poll(now);
        return true;
    }

    void want_poll(std::int64_t now) {
        fast_left_ = std::max(fast_left_, c_.fast_polls);
        next_poll_ms_ = std::min(next_poll_ms_, now + std::int64_t(c_.fast_poll_s * 1000));
    }

    void scancel(const fs::path& dir, std::vector<std::string> args) {
        SpawnOptions o;
        o.argv = {c_.scancel};
        o.argv.insert(o.argv.end(), args.begin(), args.end());
        o.err = Stdio::file(dir / "scancel.err");
        o.group = ProcessGroup::NewGroup;
        try {
            const Child child = spawn(o);
            const std::int64_t now = unix_ms();
            commands_.push_back(
                {child.pid, Command::Cancel, dir, now, now + timeout_ms(), std::nullopt, false});
        } catch (const std::exception& e) {
            spdlog::error("{}: {}", dir.string(), e.what());
        }
    }

    void start_poll(std::int64_t now) {
        const fs::path out = c_.work_dir / "squeue.out";
        std::error_code ec;
        fs::remove(out, ec);
        fs::remove(c_.work_dir / "squeue.err", ec);
        SpawnOptions o;
        o.argv = {c_.squeue, "--noheader", "--me", "--states=all",
                  std::string("--format=") + kSqueueFormat};
        o.out = Stdio::file(out);
        o.err = Stdio::file(c_.work_dir / "squeue.err");
        o.group = ProcessGroup::NewGroup;
        const bool fast = fast_left_ > 0;
        if (fast)
            --fast_left_;
        next_poll_ms_ = now + std::int64_t((fast ? c_.fast_poll_s : c_.poll_s) * 1000);
        try {
            const Child child = spawn(o);
            commands_.push_back(
                {child.pid, Command::Poll, {}, now, now + timeout_ms(), std::nullopt, false});
            polling_ = true;
            ++polls_;
        } catch (const std::exception& e) {
            spdlog::error("squeue: {}", e.what());
        }
    }

    void finished(const Command& cmd, std::int64_t now) {
        const int status = exit_status_of(*cmd.status);
        switch (cmd.kind) {
        case Command::Poll: {
            polling_ = false;
            if (status != 0 || cmd.killed) {
                // Keep the last answer's view; ask again at the normal interval.
                const std::string err = read_small(c_.work_dir / "squeue.err");
                spdlog::warn("squeue failed (status {}{}): {}", status,
                             cmd.killed ? ", timed out" : "", excerpt(err));
                poll_.ok = false;
                return;
            }
            Poll p;
            p.ok = true;
            p.started_ms = cmd.started_ms;
            for (auto& r : parse_squeue(read_small(c_.work_dir / "squeue.out", 64u << 20))) {
                if (!r.name.starts_with("dlsm-"))
                    continue;
                p.by_name[r.name] = r;
                p.by_id[r.id] = std::move(r);
            }
            // A change of any tracked attempt's state: look again soon.
            for (const auto& [dir, t] : tracked_) {
                if (t.id.empty() || t.ended)
                    continue;
                const auto it = p.by_id.find(t.id);
                if (it == p.by_id.end() || it->second.state != t.batch.state ||
                    it->second.reason != t.batch.reason) {
                    fast_left_ = std::max(fast_left_, c_.fast_polls);
                    next_poll_ms_ =
                        std::min(next_poll_ms_, now + std::int64_t(c_.fast_poll_s * 1000));
                }
            }
            poll_ = std::move(p);
            return;
        }
        case Command::Submit: {
            auto it = tracked_.find(cmd.dir.string());
            if (it == tracked_.end())
                return;
            Tracked& t = it->second;
            t.submitting = false;
            const std::string reply = read_small(cmd.dir / "sbatch.out");
            if (status == 0 && adopt(cmd.dir, t, parse_sbatch_reply(reply), now)) {
                spdlog::info("{}: submitted as Slurm job {}", cmd.dir.string(), t.id);
                return;
            }
            if (cmd.killed) {
                // Whether Slurm got it is unknown: the next poll (by the job name) tells.
                want_poll(now);
                return;
            }
            const std::string err = excerpt(read_small(cmd.dir / "sbatch.err"));
            if (transient_failure(err) && t.retries < kMaxSubmitRetries) {
                // The controller did not answer (down, restarting): nothing was submitted.
                ++t.retries;
                t.retry_at_ms = now + kSubmitRetryMs;
                spdlog::warn("{}: sbatch could not reach Slurm ({}); trying again in {} s "
                             "({} of {})",
                             cmd.dir.string(), err, kSubmitRetryMs / 1000, t.retries,
                             kMaxSubmitRetries);
                return;
            }
            t.submit_error = "sbatch refused the job (status " + std::to_string(status) + ")" +
                             (err.empty() ? "" : ": " + err);
            write_file_atomic(cmd.dir / "submit_failed.json",
                              json{{"message", t.submit_error}}.dump() + "\n");
            return;
        }
        case Command::Cancel:
            if (status != 0) {
                spdlog::warn("{}: scancel failed (status {}): {}", cmd.dir.string(), status,
                             excerpt(read_small(cmd.dir / "scancel.err")));
            }
            return;
        }
    }

    // The cluster's name and partitions (sinfo), asked once at start (bounded by a timeout).
    json query_cluster() const {
        json d{{"backend", "slurm"}};
        json sched{{"cluster", ""}, {"partitions", json::array()}};
        CaptureOptions cap;
        cap.max_bytes = 1 << 20;
        cap.timeout = std::chrono::milliseconds(10000);
        try {
            SpawnOptions o;
            o.argv = {c_.scontrol, "show", "config"};
            o.out = Stdio::pipe();
            const Captured r = run_captured(o, cap);
            std::size_t at = r.output.find("ClusterName");
            if (r.exit_status() == 0 && at != std::string::npos) {
                const std::size_t eq = r.output.find('=', at);
                const std::size_t nl = r.output.find('\n', at);
                if (eq != std::string::npos && eq < nl) {
                    std::string v = r.output.substr(eq + 1, nl - eq - 1);
                    v.erase(0, v.find_first_not_of(' '));
                    sched["cluster"] = excerpt(v, 64);
                }
            }
            SpawnOptions q;
            q.argv = {c_.sinfo, "--noheader", "--format=%P|%a|%D"};
            q.out = Stdio::pipe();
            const Captured s = run_captured(q, cap);
            if (s.exit_status() != 0) {
                spdlog::warn("sinfo failed (status {}): the partitions are not known",
                             s.exit_status());
            }
            std::size_t pos = 0;
            while (s.exit_status() == 0 && pos < s.output.size()) {
                std::size_t nl = s.output.find('\n', pos);
                if (nl == std::string::npos)
                    nl = s.output.size();
                const std::string line = s.output.substr(pos, nl - pos);
                pos = nl + 1;
                const auto b1 = line.find('|'), b2 = line.rfind('|');
                if (b1 == std::string::npos || b2 == b1)
                    continue;
                std::string part = line.substr(0, b1);
                const bool is_default = part.ends_with("*");
                if (is_default)
                    part.pop_back();
                sched["partitions"].push_back(
                    {{"name", excerpt(part, 64)},
                     {"default", is_default},
                     {"state", excerpt(line.substr(b1 + 1, b2 - b1 - 1), 16)},
                     {"nodes", std::atoi(line.c_str() + b2 + 1)}});
            }
        } catch (const std::exception& e) {
            spdlog::warn("asking Slurm for the cluster's name and partitions: {}", e.what());
        }
        d["scheduler"] = sched;
        return d;
    }

    SlurmConfig c_;
    json describe_;
    std::map<std::string, Tracked> tracked_; // by attempt folder
    std::vector<Command> commands_;
    Poll poll_;
    bool polling_ = false;
    std::int64_t next_poll_ms_ = 0;
    int fast_left_ = 0;
    std::int64_t polls_ = 0;
};

} // namespace

std::unique_ptr<Backend> make_slurm_backend(const SlurmConfig& config) {
    return std::make_unique<SlurmBackend>(config);
}

} // namespace dlsm::server
