// Job lifecycle of dlsmd: transitions, the queue, launching, following a running attempt
// (progress, logs, result files, the shepherd's files), validation of uploads, retention.
#include <fcntl.h>
#include <signal.h>
#include <sys/inotify.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <system_error>

#include <spdlog/spdlog.h>

#include "dlsm/base/error.hpp"
#include "dlsm/base/solver_exit.hpp"
#include "dlsm/protocol/protocol_names.hpp"
#include "dlsm/results/result_files.hpp"
#include "server_impl.hpp"

namespace dlsm::server {

namespace fs = std::filesystem;
using nlohmann::json;
using protocol::Code;
using protocol::ProtocolError;
using protocol::Type;

namespace {

constexpr int kMaxLogEvents = 500;                // log events per attempt (the files keep all)
constexpr std::size_t kMaxLogLine = 1000;         // bytes of one log event's line
constexpr std::int64_t kProgressEveryMs = 500;    // at most two progress events per second
constexpr std::size_t kReadStep = 1 << 20;        // bytes read from a growing file per look
constexpr std::size_t kMaxScriptBytes = 64 << 10; // a batch script shown by `status --json`
constexpr std::size_t kMaxTailBytes = 300;        // the stderr line a failure message quotes

// The new bytes of a growing file from `offset`, at most kReadStep.
std::string read_from(const fs::path& path, std::int64_t offset) {
    UniqueFd fd(::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NOFOLLOW));
    if (!fd)
        return {};
    std::string buf(kReadStep, '\0');
    const std::size_t n = pread_full(fd.get(), buf.data(), buf.size(), offset, path.string());
    buf.resize(n);
    return buf;
}

std::string exit_description(const ExitInfo& x) {
    std::string s;
    if (x.signal) {
        s = "mpirun was killed by signal " + std::to_string(*x.signal) + " (" +
            strsignal(*x.signal) + ")";
    } else if (x.exit_code) {
        switch (*x.exit_code) {
        case kSolveFailed:
            s = "the solver failed (exit 1): see `dlsm logs`";
            break;
        case kSolveBadInput:
            s = "the solver refused the model or its options (exit 2): see `dlsm logs`";
            break;
        case kSolveDiverged:
            s = "the run diverged (exit 4): the model is unstable";
            break;
        case kSolveInterrupted:
            s = "the solver was interrupted by a signal and wrote a checkpoint (exit 3): `dlsm "
                "restart` "
                "continues it";
            break;
        default:
            s = "mpirun exited with status " + std::to_string(*x.exit_code) + ": see `dlsm logs`";
        }
    } else if (!x.message.empty()) {
        return x.message;
    } else {
        s = "mpirun's end is unknown";
    }
    if (!x.message.empty())
        s += "; " + x.message;
    return s;
}

// The last non-empty line of a log file (its last 4 KiB read), printable, at most kMaxTailBytes.
std::string last_line(const fs::path& path) {
    std::error_code ec;
    const auto size = fs::file_size(path, ec);
    if (ec || size == 0)
        return {};
    std::string data = read_from(path, std::int64_t(size > 4096 ? size - 4096 : 0));
    while (!data.empty() && (data.back() == '\n' || data.back() == '\r' || data.back() == ' '))
        data.pop_back();
    std::string line =
        data.substr(data.rfind('\n') == std::string::npos ? 0 : data.rfind('\n') + 1);
    if (line.size() > kMaxTailBytes)
        line = line.substr(line.size() - kMaxTailBytes);
    for (char& c : line) {
        if ((unsigned char)c < 0x20 || c == 0x7f)
            c = '?';
    }
    return line;
}

// The message run.json of a failed run gives (why it failed: the step and the reason of a
// diverged run), at most kMaxLogLine bytes; "" when there is none or it cannot be read.
std::string run_failure(const fs::path& results) {
    try {
        if (!fs::exists(results / "run.json"))
            return {};
        const RunManifest m = read_run_manifest(results);
        if (m.status != RunStatus::Failed || !m.message)
            return {};
        return m.message->substr(0, kMaxLogLine);
    } catch (const std::exception&) {
        return {};
    }
}

} // namespace

std::int64_t Server::append_event(JobEntry& e, json event) {
    return e.journal->append(std::move(event));
}

void Server::transition(JobEntry& e, JobState to, const std::string& message) {
    Attempt& a = e.job.current();
    if (!protocol::can_transition(a.state, to)) {
        throw Error(ErrorCode::Internal, "job " + e.job.id + ": transition " +
                                             protocol::to_string(a.state) + " → " +
                                             protocol::to_string(to) + " is not in the table");
    }
    const std::string now = utc_now_millis();
    a.state = to;
    if (!message.empty())
        a.message = message;
    if (to == JobState::Queued && a.queued.empty())
        a.queued = now;
    if (to == JobState::Running && a.started.empty())
        a.started = now;
    if (protocol::is_terminal(to))
        a.ended = now;
    // Saved before anyone hears of it (fsynced, except the launch states: see JobStore::save).
    store_.save(e.job, to != JobState::Starting && to != JobState::Running);
    json ev{{"type", protocol::kEventState}, {"state", protocol::to_string(to)}, {"attempt", a.n}};
    if (!message.empty())
        ev["message"] = message;
    if (a.exit_code)
        ev["exit_code"] = *a.exit_code;
    if (a.signal)
        ev["signal"] = *a.signal;
    append_event(e, ev);
    spdlog::info("job {}: {} (attempt {}){}{}", e.job.id, protocol::to_string(to), a.n,
                 message.empty() ? "" : ": ", message);
}

// ---------------------------------------------------------------------------------------------
// The queue: first come, first served; a job that does not fit blocks the ones behind it (no
// overtaking, so a large job is never starved).

void Server::schedule() {
    int running = 0, cores = 0;
    std::vector<JobEntry*> queued;
    for (auto& [id, e] : jobs_) {
        if (protocol::holds_cores(e.job.state())) {
            ++running;
            cores += e.job.spec.cores();
        } else if (e.job.state() == JobState::Queued) {
            queued.push_back(&e);
        }
    }
    std::sort(queued.begin(), queued.end(), [](const JobEntry* a, const JobEntry* b) {
        return std::tie(a->job.current().queued, a->job.id) <
               std::tie(b->job.current().queued, b->job.id);
    });
    for (JobEntry* e : queued) {
        const int need = e->job.spec.cores();
        if (running >= cfg_.max_jobs || cores + need > cfg_.max_cores)
            break;
        launch(*e);
        ++running;
        cores += need;
    }
}

void Server::launch(JobEntry& e) {
    Attempt& a = e.job.current();
    const std::string& id = e.job.id;
    const fs::path results = store_.results_dir(id);
    if (a.state == JobState::Queued) {
        std::error_code ec;
        const auto size = fs::file_size(results / "progress.jsonl", ec);
        a.progress_start = a.restart && !ec ? std::int64_t(size) : 0;
        transition(e, JobState::Starting); // the intent is on disk before anything starts
    }
    e.progress_offset = a.progress_start;
    e.progress_partial.clear();
    e.log_offset[0] = e.log_offset[1] = 0;
    e.log_partial[0].clear();
    e.log_partial[1].clear();
    e.log_events = 0;
    e.pending_progress.reset();
    e.last_progress = json();
    try {
        const fs::path dir = store_.attempt_dir(id, a.n);
        make_private_dir(dir);
        make_private_dir(results / "frames");
        LaunchSpec spec;
        spec.job_id = id;
        spec.attempt = a.n;
        protocol::SolverCommand cmd{cfg_.mpirun.string(), cfg_.solver.string(), cfg_.mpirun_args};
        spec.spec = e.job.spec;
        spec.argv =
            protocol::solver_argv(cmd, e.job.spec, store_.input_dir(id), results, a.restart, true);
        // The solver and its options, without mpirun's part (a batch backend runs it with srun).
        spec.solver.assign(spec.argv.begin() + std::ptrdiff_t(6 + cfg_.mpirun_args.size()),
                           spec.argv.end());
        spec.env = {"OMP_NUM_THREADS=" + std::to_string(e.job.spec.threads)};
        spec.attempt_dir = dir;
        spec.work_dir = store_.job_dir(id);
        spec.stdout_path = store_.log_file(id, a.n, "stdout");
        spec.stderr_path = store_.log_file(id, a.n, "stderr");
        backend_->launch(spec);
    } catch (const std::exception& err) {
        end_attempt(e, JobState::Failed, std::string("cannot start the job: ") + err.what());
        return;
    }
    start_following(e);
    e.dirty = true;
}

// ---------------------------------------------------------------------------------------------
// Following an attempt

void Server::start_following(JobEntry& e) {
    if (e.following)
        return;
    const std::string& id = e.job.id;
    const int n = e.job.current().n;
    struct W {
        fs::path path;
        std::uint32_t mask;
    };
    const W watches[] = {
        {store_.results_dir(id), IN_MODIFY | IN_MOVED_TO | IN_CREATE},
        {store_.results_dir(id) / "frames", IN_MOVED_TO},
        {store_.logs_dir(id), IN_MODIFY | IN_CREATE},
        {store_.attempt_dir(id, n), IN_MOVED_TO | IN_CREATE},
    };
    for (const auto& w : watches) {
        const int wd = ::inotify_add_watch(inotify_.get(), w.path.c_str(), w.mask | IN_ONLYDIR);
        if (wd >= 0) {
            e.watches.push_back(wd);
            watch_job_[wd] = id;
        } else {
            spdlog::warn("job {}: cannot watch {}: {} (polling it)", id, w.path.string(),
                         std::strerror(errno));
        }
    }
    e.following = true;
}

void Server::stop_following(JobEntry& e) {
    for (int wd : e.watches) {
        ::inotify_rm_watch(inotify_.get(), wd);
        watch_job_.erase(wd);
    }
    e.watches.clear();
    e.following = false;
}

void Server::handle_inotify() {
    alignas(inotify_event) char buf[16384];
    while (true) {
        const ssize_t n = ::read(inotify_.get(), buf, sizeof buf);
        if (n <= 0)
            break;
        for (char* p = buf; p < buf + n;) {
            const auto* ev = reinterpret_cast<const inotify_event*>(p);
            p += sizeof(inotify_event) + ev->len;
            if (ev->mask & IN_Q_OVERFLOW) {
                for (auto& [id, e] : jobs_)
                    e.dirty = e.following;
                continue;
            }
            const auto it = watch_job_.find(ev->wd);
            if (it == watch_job_.end())
                continue;
            if (ev->mask & IN_IGNORED) {
                watch_job_.erase(it);
                continue;
            }
            const std::string name = ev->len ? ev->name : "";
            // history.csv and run.json change often and matter only at the end.
            if (name == "history.csv" || name == "run.json" || name.ends_with(".tmp"))
                continue;
            if (auto j = jobs_.find(it->second); j != jobs_.end())
                j->second.dirty = true;
        }
    }
}

void Server::read_progress(JobEntry& e, bool flush_all) {
    const fs::path path = store_.results_dir(e.job.id) / "progress.jsonl";
    const std::string data = read_from(path, e.progress_offset);
    std::size_t used = 0;
    while (true) {
        const std::size_t nl = data.find('\n', used);
        if (nl == std::string::npos)
            break;
        const std::string line = data.substr(used, nl - used);
        used = nl + 1;
        const auto j = json::parse(line, nullptr, false);
        if (!j.is_object() || !j.contains("step"))
            continue;
        json ev{{"type", protocol::kEventProgress},
                {"attempt", e.job.current().n},
                {"offset", e.progress_offset + std::int64_t(used)}};
        for (const char* k : {"step", "steps", "time", "fraction", "wall", "particle_steps_per_s",
                              "eta", "kinetic_energy", "broken_bonds"}) {
            if (j.contains(k) && j[k].is_number())
                ev[k] = j[k];
        }
        e.pending_progress = ev;
    }
    e.progress_offset += std::int64_t(used);
    const std::int64_t now = unix_ms();
    if (e.pending_progress && (flush_all || now - e.last_progress_ms >= kProgressEveryMs)) {
        append_event(e, *e.pending_progress);
        e.last_progress = *e.pending_progress;
        e.pending_progress.reset();
        e.last_progress_ms = now;
    }
}

void Server::read_logs(JobEntry& e, bool flush_all) {
    const int n = e.job.current().n;
    for (int s = 0; s < 2; ++s) {
        const char* stream = s == 0 ? "stdout" : "stderr";
        const std::string data = read_from(store_.log_file(e.job.id, n, stream), e.log_offset[s]);
        std::size_t used = 0;
        auto emit = [&](std::string line) {
            if (e.log_events < kMaxLogEvents) {
                if (line.size() > kMaxLogLine)
                    line = line.substr(0, kMaxLogLine) + "…";
                append_event(e, {{"type", protocol::kEventLog},
                                 {"attempt", n},
                                 {"stream", stream},
                                 {"line", line},
                                 {"offset", e.log_offset[s] + std::int64_t(used)}});
            } else if (e.log_events == kMaxLogEvents) {
                append_event(
                    e, {{"type", protocol::kEventLog},
                        {"attempt", n},
                        {"stream", stream},
                        {"line", "[more output only in the log file: dlsm logs " + e.job.id + "]"},
                        {"offset", e.log_offset[s] + std::int64_t(used)}});
            }
            ++e.log_events;
        };
        while (true) {
            const std::size_t nl = data.find('\n', used);
            if (nl == std::string::npos)
                break;
            std::string line = e.log_partial[s] + data.substr(used, nl - used);
            e.log_partial[s].clear();
            used = nl + 1;
            emit(std::move(line));
        }
        // An unterminated tail: kept back until its newline (or the end of the attempt).
        e.log_partial[s] += data.substr(used);
        used = data.size();
        if (flush_all && !e.log_partial[s].empty()) {
            emit(e.log_partial[s]);
            e.log_partial[s].clear();
        }
        e.log_offset[s] += std::int64_t(used);
    }
}

void Server::scan_results(JobEntry& e, bool attempt_over) {
    for (const auto& f : e.results.scan(store_.results_dir(e.job.id), attempt_over)) {
        json ev = to_event(f);
        ev["attempt"] = e.job.current().n;
        append_event(e, ev);
    }
}

void Server::check_attempt(JobEntry& e) {
    if (!e.following)
        return;
    Attempt& a = e.job.current();
    read_logs(e, false);
    read_progress(e, false);
    scan_results(e, false);
    const Observation ob = backend_->observe(store_.attempt_dir(e.job.id, a.n));
    const auto record = [&] {
        if (ob.info.pid && (a.shepherd_pid != ob.info.pid || a.mpirun_pid != ob.info.mpirun_pid)) {
            a.shepherd_pid = ob.info.pid;
            a.shepherd_start = ob.info.start_ticks;
            a.sid = ob.info.sid;
            a.mpirun_pid = ob.info.mpirun_pid;
            return true;
        }
        return false;
    };
    note_batch(e, ob);
    const std::int64_t now = unix_ms();
    switch (ob.kind) {
    case Observation::Kind::NotStarted:
        end_attempt(
            e, e.job.state() == JobState::Cancelling ? JobState::Cancelled : JobState::Failed,
            ob.message.empty() ? "the shepherd did not start (see the job's logs)" : ob.message);
        return;
    case Observation::Kind::Starting:
    case Observation::Kind::Running: {
        const bool changed = record();
        if (ob.kind == Observation::Kind::Running && a.state == JobState::Starting) {
            transition(e, JobState::Running); // saves the recorded pids too
        } else if (changed) {
            store_.save(e.job);
        }
        if (a.state == JobState::Cancelling) {
            if (e.kill_after_ms && now >= e.kill_after_ms) {
                const int n = backend_->kill_all(store_.attempt_dir(e.job.id, a.n));
                if (n > 0)
                    spdlog::warn("job {}: grace period over: SIGKILL to {} processes", e.job.id, n);
            } else {
                // Again on every look: ranks that started after the first signal get it too.
                backend_->terminate(store_.attempt_dir(e.job.id, a.n));
            }
        }
        return;
    }
    case Observation::Kind::Exited: {
        record();
        a.exit_code = ob.exit.exit_code;
        a.signal = ob.exit.signal;
        const bool cancelling = a.state == JobState::Cancelling;
        const bool ok =
            ob.exit.exit_code && *ob.exit.exit_code == kSolveCompleted && ob.exit.message.empty();
        const bool at_limit =
            ob.stopped_at_limit || (ob.exit.exit_code && *ob.exit.exit_code == kSolveInterrupted);
        if (ok) {
            end_attempt(e, JobState::Completed, "");
        } else if (!cancelling && at_limit && continue_after_limit(e, ob)) {
            return;
        } else if (cancelling) {
            end_attempt(e, JobState::Cancelled, "cancelled by " + e.job.owner);
        } else {
            std::string why = exit_description(ob.exit);
            if (const std::string tail = last_line(store_.log_file(e.job.id, a.n, "stderr"));
                !tail.empty())
                why += "; stderr ends: " + tail;
            // (a diverged run wrote run.json just before it exited: its message is this run's)
            if (ob.exit.exit_code && *ob.exit.exit_code == kSolveDiverged) {
                if (const std::string m = run_failure(store_.results_dir(e.job.id)); !m.empty())
                    why += ": " + m;
            }
            end_attempt(e, JobState::Failed, why);
        }
        return;
    }
    case Observation::Kind::Lost: {
        record();
        // Whatever is left of the session must not run on unobserved.
        backend_->kill_all(store_.attempt_dir(e.job.id, a.n));
        end_attempt(e, a.state == JobState::Cancelling ? JobState::Cancelled : JobState::Failed,
                    ob.message);
        return;
    }
    }
}

// The scheduler's view of the attempt (id, state, reason, nodes): saved and told (a note event
// that `dlsm watch` prints) when it changes.
void Server::note_batch(JobEntry& e, const Observation& ob) {
    Attempt& a = e.job.current();
    const auto& b = ob.batch;
    if (b.id.empty() || (a.batch_id == b.id && a.batch_state == b.state &&
                         a.batch_reason == b.reason && a.batch_nodes == b.nodes))
        return;
    const bool told = a.batch_id != b.id || a.batch_state != b.state || a.batch_reason != b.reason;
    a.batch_id = b.id;
    a.batch_state = b.state;
    a.batch_reason = b.reason;
    if (!b.nodes.empty())
        a.batch_nodes = b.nodes;
    store_.save(e.job, false);
    if (!told)
        return;
    std::string text = "Slurm job " + b.id + (b.state.empty() ? " submitted" : ": " + b.state);
    if (!b.reason.empty())
        text += " (" + b.reason + ")";
    if (!a.batch_nodes.empty() && b.state == "RUNNING")
        text += " on " + a.batch_nodes;
    append_event(
        e, {{"type", protocol::kEventNote},
            {"attempt", a.n},
            {"message", text},
            {"batch",
             {{"id", b.id}, {"state", b.state}, {"reason", b.reason}, {"nodes", a.batch_nodes}}}});
}

// An attempt stopped at its wall time (the ranks checkpointed on Slurm's warning signal, or
// Slurm ended it as TIMEOUT/PREEMPTED): with continuations left (spec.scheduler.continues) and
// a checkpoint, the job goes on as a new attempt from it. False: nothing was done.
bool Server::continue_after_limit(JobEntry& e, const Observation& ob) {
    int used = 0;
    for (const auto& x : e.job.attempts)
        used += x.continuation ? 1 : 0;
    const int allowed = e.job.spec.scheduler.continues;
    if (used >= allowed)
        return false;
    const fs::path results = store_.results_dir(e.job.id);
    if (!fs::exists(results / "checkpoint" / "latest.json") || !fs::exists(results / "run.json"))
        return false;
    std::string why = ob.exit.exit_code && *ob.exit.exit_code == kSolveInterrupted
                          ? "stopped at its wall time with a checkpoint"
                          : ob.exit.message;
    end_attempt(e, JobState::Failed,
                why + "; continuing (" + std::to_string(used + 1) + " of " +
                    std::to_string(allowed) + ")");
    add_attempt(e, true);
    return true;
}

const Attempt& Server::add_attempt(JobEntry& e, bool continuation) {
    const std::string& id = e.job.id;
    Attempt next;
    next.n = e.job.current().n + 1;
    next.state = JobState::Queued;
    next.queued = utc_now_millis();
    next.continuation = continuation;
    const fs::path results = store_.results_dir(id);
    const auto index = read_file_if_exists(results / "checkpoint" / "latest.json");
    const auto ckpt = index ? json::parse(*index, nullptr, false) : json();
    if (ckpt.is_object() && ckpt.contains("step") && ckpt["step"].is_number_integer() &&
        fs::exists(results / "run.json")) {
        next.restart = true;
        next.from_step = ckpt["step"].get<std::int64_t>();
    } else {
        // No checkpoint: the new attempt starts over; the old results would be mixed in.
        std::error_code ec;
        for (const char* name : {"run.json", "history.csv", "progress.jsonl", "checkpoint"}) {
            fs::remove_all(results / name, ec);
        }
        for (const auto& f : fs::directory_iterator(results / "frames", ec))
            fs::remove(f.path(), ec);
        e.results.clear();
    }
    e.job.attempts.push_back(next);
    store_.save(e.job);
    const std::string from = next.restart
                                 ? "from the checkpoint at step " + std::to_string(*next.from_step)
                                 : std::string("from step 0 (no checkpoint)");
    append_event(e, {{"type", protocol::kEventState},
                     {"state", "queued"},
                     {"attempt", next.n},
                     {"message", (continuation ? "continuation " : "restart ") + from}});
    spdlog::info("job {}: {} as attempt {}", id, continuation ? "continued" : "restart", next.n);
    return e.job.current();
}

void Server::end_attempt(JobEntry& e, JobState to, const std::string& message) {
    // A solver that ended without recording it (killed, its node lost, out of memory, the
    // wall-time limit) left run.json "running": the results folder says what the job says.
    if (to == JobState::Failed || to == JobState::Cancelled) {
        try {
            (void)record_run_end(
                store_.results_dir(e.job.id),
                to == JobState::Cancelled ? RunStatus::Interrupted : RunStatus::Failed, message);
        } catch (const std::exception& err) {
            spdlog::warn("job {}: cannot record the run's end in run.json: {}", e.job.id,
                         err.what());
        }
    }
    read_logs(e, true);
    read_progress(e, true);
    scan_results(e, true);
    stop_following(e);
    e.kill_after_ms = 0;
    transition(e, to, message);
}

// ---------------------------------------------------------------------------------------------
// Uploads

void Server::pump_upload(JobEntry& e) {
    if (!e.upload || e.upload->peer.empty() || e.validating)
        return;
    const auto requests = e.upload->next_requests();
    for (auto h : requests) {
        h["job"] = e.job.id;
        send(e.upload->peer, protocol::Message(Type::UploadGet, h));
    }
    if (!requests.empty())
        e.upload->last_request_ms = unix_ms();
}

void Server::start_validation(JobEntry& e) {
    if (e.validating)
        return;
    e.validating = true;
    std::uintmax_t bytes = 0;
    for (const auto& f : e.job.files)
        bytes += std::uintmax_t(f.size); // each in [0, 2^50], checked at submit
    validator_->submit(e.job.id, store_.input_dir(e.job.id), bytes);
}

void Server::validation_done(JobEntry& e, bool valid, const std::string& message) {
    e.validating = false;
    if (e.job.state() != JobState::Uploading)
        return;
    const std::string peer = e.upload ? e.upload->peer : std::string();
    if (valid) {
        transition(e, JobState::Queued);
        e.upload.reset();
        if (!peer.empty())
            send(peer,
                 protocol::Message(Type::UploadDone, {{"job", e.job.id}, {"state", "queued"}}));
        return;
    }
    e.upload.reset();
    std::error_code ec;
    fs::remove_all(store_.input_dir(e.job.id), ec);
    make_private_dir(store_.input_dir(e.job.id));
    transition(e, JobState::Rejected, "invalid model: " + message);
    if (!peer.empty()) {
        send_error(peer, ProtocolError(Code::InvalidModel, "invalid model: " + message),
                   std::nullopt, {{"job", e.job.id}});
    }
}

// ---------------------------------------------------------------------------------------------
// Housekeeping: retention, abandoned and stalled uploads, old idempotency records.

void Server::housekeeping() {
    const std::int64_t now = unix_ms();
    std::vector<std::string> expired;
    for (auto& [id, e] : jobs_) {
        if (e.job.state() == JobState::Uploading && e.upload) {
            if (e.upload->in_flight() > 0 && now - e.upload->last_request_ms > 30000)
                e.upload->reset_in_flight();
            if (!e.validating && now - e.upload->last_activity_ms > cfg_.upload_timeout_s * 1000) {
                e.upload.reset();
                std::error_code ec;
                fs::remove_all(store_.input_dir(id), ec);
                make_private_dir(store_.input_dir(id));
                transition(e, JobState::Rejected,
                           "upload abandoned: no data for " +
                               std::to_string(cfg_.upload_timeout_s) + " s");
            }
        }
        const std::string finished = e.job.finished();
        if (!finished.empty()) {
            // ISO-8601 UTC strings of one format order like the times they name.
            if (utc_iso_millis(now - cfg_.retention_s * 1000) > finished)
                expired.push_back(id);
        }
    }
    for (const auto& id : expired) {
        spdlog::info("job {}: retention time over: deleting its files", id);
        remove_job(id);
    }
    store_.purge_keys(std::max<std::int64_t>(cfg_.retention_s, 24 * 3600) * 1000);
    ledger_.forget_idle(now, 10 * 60 * 1000);
}

void Server::remove_job(const std::string& id) {
    auto it = jobs_.find(id);
    if (it == jobs_.end())
        return;
    JobEntry& e = it->second;
    stop_following(e);
    validator_->forget(id);
    for (auto p = parked_.begin(); p != parked_.end();) {
        if (p->job == id) {
            send_error(p->routing, ProtocolError(Code::UnknownJob, "job " + id + " was closed"),
                       p->req);
            p = parked_.erase(p);
        } else {
            ++p;
        }
    }
    for (auto k = submit_keys_.begin(); k != submit_keys_.end();) {
        k = k->second == id ? submit_keys_.erase(k) : std::next(k);
    }
    e.journal.reset();
    store_.remove(id);
    jobs_.erase(it);
}

// ---------------------------------------------------------------------------------------------
// Long-polled `events` requests

void Server::serve_parked(bool expire_only) {
    const std::int64_t now = unix_ms();
    for (auto p = parked_.begin(); p != parked_.end();) {
        auto j = jobs_.find(p->job);
        if (j == jobs_.end()) {
            send_error(p->routing, ProtocolError(Code::UnknownJob, "job " + p->job + " was closed"),
                       p->req);
            p = parked_.erase(p);
            continue;
        }
        // A parked request that fails is answered with the error and dropped on its own: it
        // must never stay parked and fail again on every turn, stalling the others behind it.
        bool done = false;
        try {
            const bool ready = !expire_only && j->second.journal->last() > p->after;
            if (ready || now >= p->deadline_ms) {
                done = true;
                reply_events(*p, j->second);
            }
        } catch (const std::exception& ex) {
            done = true;
            spdlog::error("job {}: events request {} failed: {}", p->job, p->req, ex.what());
            send_error(p->routing, ProtocolError(Code::Internal, "reading the events failed"),
                       p->req);
        }
        p = done ? parked_.erase(p) : std::next(p);
    }
}

void Server::reply_events(const Parked& p, JobEntry& e) {
    json events = json::array();
    std::size_t bytes = 0;
    bool more = false;
    for (auto& ev : e.journal->read(p.after, p.max)) {
        bytes += ev.dump().size() + 1;
        if (bytes > 48 * 1024 && !events.empty()) {
            more = true;
            break;
        }
        events.push_back(std::move(ev));
    }
    const std::int64_t last = e.journal->last();
    if (!more && !events.empty())
        more = events.back()["seq"].get<std::int64_t>() < last;
    send(p.routing,
         protocol::Message(Type::EventList, {{"req", p.req},
                                             {"job", e.job.id},
                                             {"events", events},
                                             {"last", last},
                                             {"more", more},
                                             {"state", protocol::to_string(e.job.state())},
                                             {"attempt", e.job.current().n},
                                             {"epoch", epoch_}}));
}

// ---------------------------------------------------------------------------------------------

json Server::summary(const JobEntry& e, bool detailed) const {
    const Job& job = e.job;
    const Attempt& a = job.current();
    json j{{"id", job.id},
           {"name", job.name},
           {"owner", job.owner},
           {"state", protocol::to_string(a.state)},
           {"attempt", a.n},
           {"created", job.created},
           {"updated", job.updated},
           {"finished", job.finished()},
           {"spec", protocol::to_json(job.spec)},
           {"cores", job.spec.cores()},
           {"message", a.message},
           {"events", e.journal ? e.journal->last() : 0},
           {"backend", backend_->name()},
           {"results",
            {{"files", e.results.complete_files()}, {"bytes", e.results.complete_bytes()}}}};
    json progress = e.pending_progress ? *e.pending_progress : e.last_progress;
    j["progress"] = progress.is_object() ? progress : json();
    if (e.upload)
        j["upload"] = {{"received", e.upload->received()}, {"total", e.upload->total()}};
    if (!detailed)
        return j;
    j["input_bytes"] = job.input_bytes();
    json attempts = json::array();
    for (const auto& x : job.attempts) {
        json t{{"n", x.n},
               {"state", protocol::to_string(x.state)},
               {"restart", x.restart},
               {"queued", x.queued},
               {"started", x.started},
               {"ended", x.ended},
               {"message", x.message},
               {"shepherd_pid", x.shepherd_pid},
               {"sid", x.sid},
               {"mpirun_pid", x.mpirun_pid}};
        t["from_step"] = x.from_step ? json(*x.from_step) : json();
        if (!x.batch_id.empty()) {
            t["batch"] = {{"id", x.batch_id},
                          {"state", x.batch_state},
                          {"reason", x.batch_reason},
                          {"nodes", x.batch_nodes}};
        }
        // A batch attempt's exact script and sbatch command (kept in its folder).
        const fs::path dir = store_.attempt_dir(job.id, x.n);
        if (const auto script = read_file_if_exists(dir / "job.sbatch");
            script && script->size() <= kMaxScriptBytes) {
            json& b = t["batch"];
            if (!b.is_object())
                b = json::object();
            b["script"] = *script;
            const auto argv =
                json::parse(read_file_if_exists(dir / "sbatch.json").value_or(""), nullptr, false);
            if (argv.is_object() && argv.contains("argv"))
                b["sbatch"] = argv["argv"];
        }
        t["continuation"] = x.continuation;
        t["exit_code"] = x.exit_code ? json(*x.exit_code) : json();
        t["signal"] = x.signal ? json(*x.signal) : json();
        attempts.push_back(t);
    }
    j["attempts"] = attempts;
    return j;
}

std::int64_t Server::used_quota(const std::string& user) const {
    std::int64_t n = 0;
    for (const auto& [id, e] : jobs_) {
        if (e.job.owner == user && e.job.state() != JobState::Rejected)
            n += e.job.input_bytes();
    }
    return n;
}

void Server::check_job_limits(const std::string& user, bool new_job) const {
    int total = 0, waiting = 0;
    for (const auto& [id, e] : jobs_) {
        if (e.job.owner != user)
            continue;
        ++total;
        if (e.job.state() == JobState::Uploading || e.job.state() == JobState::Queued)
            ++waiting;
    }
    if (new_job && total >= cfg_.max_user_jobs) {
        throw ProtocolError(Code::QuotaExceeded,
                            user + " has " + std::to_string(total) +
                                " jobs; the daemon keeps at most " +
                                std::to_string(cfg_.max_user_jobs) +
                                " per user (--max-user-jobs): close finished jobs "
                                "(`dlsm close JOB`) first");
    }
    if (waiting >= cfg_.max_user_queued) {
        throw ProtocolError(Code::QuotaExceeded,
                            user + " has " + std::to_string(waiting) +
                                " jobs waiting (uploading or queued); at most " +
                                std::to_string(cfg_.max_user_queued) +
                                " may wait per user (--max-user-queued): let them start "
                                "or cancel some first");
    }
}

std::int64_t Server::reserved_upload_bytes() const {
    std::int64_t n = 0;
    for (const auto& [id, e] : jobs_) {
        if (e.upload)
            n += e.upload->total() - e.upload->received();
    }
    return n;
}

} // namespace dlsm::server
