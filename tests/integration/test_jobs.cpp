// Loopback integration tests of the whole loop: a real dlsmd on tcp://127.0.0.1:* (port read
// back), the real `dlsm` client, real mpirun and the real dlsm-solve on small bars from the box
// builder. Each test waits on what the programs say (their output lines, job states) with
// deadlines; none sleeps to synchronise.
#include <signal.h>
#include <sys/stat.h>

#include <catch2/catch.hpp>

#include "dlsm/protocol/curve_keys.hpp"
#include "dlsm/results/result_files.hpp"
#include "support.hpp"

using namespace dlsm::itest;

namespace {

constexpr auto kLong = seconds(180);

std::int64_t iso_ms(const std::string& iso) {
    std::tm tm{};
    int ms = 0;
    std::sscanf(iso.c_str(), "%d-%d-%dT%d:%d:%d.%dZ", &tm.tm_year, &tm.tm_mon, &tm.tm_mday,
                &tm.tm_hour, &tm.tm_min, &tm.tm_sec, &ms);
    tm.tm_year -= 1900;
    tm.tm_mon -= 1;
    return std::int64_t(timegm(&tm)) * 1000 + ms;
}

std::vector<json> events_of(const std::string& out) {
    return json_lines(out);
}

// What `dlsm merge --json` and `dlsm merge` say of a results folder whose run was killed: it
// failed (and why), some frames merged, at most one partly written, the rest never written.
void check_merge_of_killed_run(const fs::path& results, const fs::path& scratch) {
    const auto m = run_client({"merge", results.string(), "--no-plots", "--json"}, scratch);
    INFO(m.err);
    REQUIRE(m.status == 0);
    const json r = json::parse(m.out);
    CHECK(r["run_status"] == "failed");
    CHECK(!r["run_message"].get<std::string>().empty());
    CHECK(!r["merged_frames"].empty());
    REQUIRE(!r["missing_frames"].empty());
    // The rank killed while the other wrote (or the killed one was writing) one frame, at most:
    // the survivor waits at the next halo exchange.
    int partial = 0;
    for (const auto& f : r["missing_frames"])
        partial += f["partial"] == true;
    CHECK(partial <= 1);
    CHECK(r["missing_frames"].back()["partial"] == false);
    const auto text = run_client({"merge", results.string(), "--no-plots"}, scratch);
    INFO(text.out);
    CHECK(text.out.find("(run failed)") != std::string::npos);
    CHECK(text.out.find("never written (the run ended before)") != std::string::npos);
}

} // namespace

TEST_CASE("submit, watch, fetch --follow and merge give the same bits as a local dlsm run",
          "[flow]") {
    TempDir tmp("flow");
    // A bar pulled fast enough to break within the run: a fracture model.
    make_bar(tmp.path / "model", 1500, 6, 12.0);
    Daemon d(tmp.path / "state");
    const std::string job = submit(d, tmp.path / "model", tmp.path);
    Proc fetch({kClient, "fetch", job, "--follow", "--json", "-o", (tmp.path / "fetched").string(),
                "--server", d.endpoint()},
               tmp.path / "fetch.err", mpi_env());
    auto w = watch({"--server", d.endpoint()}, job, tmp.path);
    const auto wrc = w->wait_exit(kLong);
    INFO(w->err());
    REQUIRE(wrc == 0); // watch exits with the job's outcome
    CHECK(w->out().find("\"state\":\"completed\"") != std::string::npos);
    const auto frc = fetch.wait_exit(kLong);
    INFO(fetch.err());
    REQUIRE(frc == 0);
    const auto done = events_of(fetch.out()).back();
    REQUIRE(done.value("event", std::string()) == "done");
    REQUIRE(done.value("merged_frames", 0) == 7);

    // The same job on this machine, no daemon.
    const auto local = run_client(
        {"run", (tmp.path / "model").string(), "--ranks", "2", "-o", (tmp.path / "local").string()},
        tmp.path);
    INFO(local.err);
    REQUIRE(local.status == 0);

    require_same_results(tmp.path / "fetched", tmp.path / "local");
    // It is a fracture run: bonds broke.
    const auto st = status(d, job, tmp.path);
    CHECK(st["progress"].value("broken_bonds", 0) > 0);
}

TEST_CASE("result files are fetched while the job still runs", "[fetch-running]") {
    TempDir tmp("live");
    make_bar(tmp.path / "model", 40000, 10, 1.0);
    Daemon d(tmp.path / "state");
    const std::string job = submit(d, tmp.path / "model", tmp.path);
    Proc fetch({kClient, "fetch", job, "--follow", "--json", "--no-merge", "-o",
                (tmp.path / "out").string(), "--server", d.endpoint()},
               tmp.path / "fetch.err", mpi_env());
    // The first file fetched while the daemon's manifest said "running".
    const auto first = fetch.line_where(
        [](const std::string& l) {
            const auto j = json::parse(l, nullptr, false);
            return j.is_object() && j.value("event", std::string()) == "fetched" &&
                   j.value("job_state", std::string()) == "running";
        },
        kLong);
    INFO(fetch.err());
    REQUIRE(first);
    const std::int64_t fetched_at = json::parse(*first)["time_ms"];
    REQUIRE(fetch.wait_exit(kLong) == 0);
    const auto st = status(d, job, tmp.path);
    REQUIRE(st["state"] == "completed");
    // The file was complete on this machine before the job ended.
    CHECK(fetched_at < iso_ms(st["finished"].get<std::string>()));
    const std::string path = json::parse(*first)["path"];
    CHECK(dlsm::sha256_file(tmp.path / "out" / path) ==
          json::parse(*first)["sha256"].get<std::string>());
}

TEST_CASE("kill -9 of the daemon while a job runs: the job completes once, results intact, watch "
          "continues",
          "[daemon-restart]") {
    TempDir tmp("kill9");
    make_bar(tmp.path / "model", 20000, 8, 1.0);
    const fs::path state = tmp.path / "state";
    auto d1 = std::make_unique<Daemon>(state);
    const std::string job = submit(*d1, tmp.path / "model", tmp.path);
    // watch finds the daemon through STATE_DIR/endpoint (the port changes with the restart).
    auto w = watch({}, job, tmp.path, {"DLSM_STATE_DIR=" + state.string(), "DLSM_NO_AUTOSTART=1"});
    const auto progress =
        w->line_where([](const std::string& l) { return is_event(l, "progress"); }, kLong);
    REQUIRE(progress);
    const std::int64_t seen_before = json::parse(*progress)["seq"];
    const json before = status(*d1, job, tmp.path);
    const pid_t shepherd = before["attempts"][0]["shepherd_pid"];
    const pid_t sid = before["attempts"][0]["sid"];
    REQUIRE(shepherd > 0);

    d1->kill9();
    // The job runs on without its daemon (under its shepherd, in its own session).
    const auto members = session_members(sid);
    INFO("the job ended before the daemon was restarted: make the model run longer");
    REQUIRE(members.size() >= 3);

    Daemon d2(state);
    REQUIRE(d2.endpoint() != d1->endpoint());
    const auto wrc = w->wait_exit(kLong);
    INFO(w->err());
    REQUIRE(wrc == 0);
    CHECK(w->err().find("reconnected") != std::string::npos);

    const auto evs = events_of(w->out());
    int running = 0, completed = 0;
    bool adopted = false, progress_after = false;
    for (const auto& e : evs) {
        if (e.value("type", std::string()) == "state" &&
            e.value("state", std::string()) == "running")
            ++running;
        if (e.value("type", std::string()) == "state" &&
            e.value("state", std::string()) == "completed")
            ++completed;
        if (e.value("type", std::string()) == "note" &&
            e.value("message", std::string()).find("re-adopted") != std::string::npos)
            adopted = true;
        if (e.value("type", std::string()) == "progress" && e.value("seq", 0) > seen_before)
            progress_after = true;
    }
    CHECK(running == 1); // launched once
    CHECK(completed == 1);
    CHECK(adopted);        // the new daemon took the running attempt over
    CHECK(progress_after); // watch went on after the restart
    // No event number twice, none skipped.
    for (std::size_t i = 1; i < evs.size(); ++i)
        CHECK(evs[i].value("seq", 0) == evs[i - 1].value("seq", 0) + 1);

    const json after = status(d2, job, tmp.path);
    CHECK(after["state"] == "completed");
    CHECK(after["attempts"].size() == 1);
    CHECK(after["attempts"][0]["shepherd_pid"] == shepherd);
    // Results intact: every file fetched and verified, every frame merged.
    const auto f = run_client({"fetch", job, "--follow", "--json", "-o",
                               (tmp.path / "out").string(), "--server", d2.endpoint()},
                              tmp.path);
    INFO(f.err);
    REQUIRE(f.status == 0);
    const auto done = events_of(f.out).back();
    CHECK(done.value("merged_frames", 0) == 9);
}

TEST_CASE("a fetch killed in the middle of a file resumes and the file's hash matches",
          "[fetch-resume]") {
    TempDir tmp("resume");
    make_bar(tmp.path / "model", 600, 2, 1.0);
    Daemon d(tmp.path / "state");
    const std::string job = submit(d, tmp.path / "model", tmp.path);
    REQUIRE(watch({"--server", d.endpoint()}, job, tmp.path)->wait_exit(kLong) == 0);
    const fs::path out = tmp.path / "out";
    // 4 KiB chunks, one in flight, 8 KiB/s: a 33 kB frame file takes seconds.
    Proc slow({kClient, "fetch", job, "-o", out.string(), "--json", "--chunk-size", "4096",
               "--window", "1", "--limit-rate", "8192", "--server", d.endpoint()},
              tmp.path / "slow.err", mpi_env());
    fs::path part;
    std::int64_t part_size = 0;
    const bool mid_file = wait_until(
        [&] {
            std::error_code ec;
            for (const auto& e : fs::recursive_directory_iterator(out, ec)) {
                if (e.path().extension() == ".part" && e.file_size(ec) > 0) {
                    part = e.path();
                    part_size = std::int64_t(e.file_size(ec));
                    return true;
                }
            }
            return false;
        },
        kLong);
    REQUIRE(mid_file);
    slow.signal(SIGKILL);
    slow.wait_exit(seconds(10));
    part_size = std::int64_t(fs::file_size(part));
    const std::string rel = fs::relative(part, out).string();
    const std::string name = rel.substr(0, rel.size() - 5);
    const auto full_size =
        std::int64_t(fs::file_size(tmp.path / "state" / "jobs" / job / "results" / name));
    REQUIRE(part_size > 0);
    REQUIRE(part_size < full_size); // killed mid-file
    REQUIRE(!fs::exists(out / name));

    const auto again = run_client(
        {"fetch", job, "-o", out.string(), "--json", "--server", d.endpoint()}, tmp.path);
    INFO(again.err);
    REQUIRE(again.status == 0);
    bool found = false;
    for (const auto& e : events_of(again.out)) {
        if (e.value("path", std::string()) != name)
            continue;
        found = true;
        CHECK(e["resumed_from"].get<std::int64_t>() == part_size); // continued, not restarted
        CHECK(e["sha256"].get<std::string>() == dlsm::sha256_file(out / name));
        CHECK(e["sha256"].get<std::string>() ==
              dlsm::sha256_file(tmp.path / "state" / "jobs" / job / "results" / name));
    }
    CHECK(found);
    CHECK(!fs::exists(part));
}

TEST_CASE("cancel stops mpirun and every rank, and the state says cancelled", "[cancel]") {
    TempDir tmp("cancel");
    make_bar(tmp.path / "model", 400000, 4, 1.0);
    Daemon d(tmp.path / "state");
    const std::string job = submit(d, tmp.path / "model", tmp.path);
    auto w = watch({"--server", d.endpoint()}, job, tmp.path);
    REQUIRE(w->line_where([](const std::string& l) { return is_event(l, "progress"); }, kLong));
    const json st = status(d, job, tmp.path);
    const pid_t sid = st["attempts"][0]["sid"];
    REQUIRE(sid > 0);
    const auto members = session_members(sid);
    int ranks = 0, mpirun = 0;
    for (pid_t p : members) {
        ranks += comm_of(p) == "dlsm-solve";
        mpirun += comm_of(p).rfind("mpirun", 0) == 0 || comm_of(p).rfind("mpiexec", 0) == 0 ||
                  comm_of(p).rfind("orterun", 0) == 0;
    }
    REQUIRE(ranks == 2); // the check below would be empty otherwise
    REQUIRE(mpirun == 1);

    const auto c = run_client({"cancel", job, "--server", d.endpoint()}, tmp.path);
    INFO(c.err);
    REQUIRE(c.status == 0);
    REQUIRE(w->wait_exit(kLong) == 3); // watch: cancelled
    const json after = status(d, job, tmp.path);
    CHECK(after["state"] == "cancelled");
    CHECK(after["attempts"][0]["state"] == "cancelled");
    // Nothing of the job is left: no process in its session, none of the ones seen alive.
    CHECK(session_members(sid).empty());
    for (pid_t p : members)
        CHECK((::kill(p, 0) != 0 && errno == ESRCH));
    // The solver checkpointed on the way out: the job can be restarted from there.
    CHECK(fs::exists(tmp.path / "state" / "jobs" / job / "results" / "checkpoint" / "latest.json"));
}

TEST_CASE("with a limit of one job at a time a second job waits, then runs", "[queue]") {
    TempDir tmp("queue");
    make_bar(tmp.path / "long", 30000, 2, 1.0);
    make_bar(tmp.path / "short", 300, 1, 1.0);
    Daemon d(tmp.path / "state", {"--max-jobs", "1"});
    const std::string a = submit(d, tmp.path / "long", tmp.path);
    const std::string b = submit(d, tmp.path / "short", tmp.path);
    auto wa = watch({"--server", d.endpoint()}, a, tmp.path);
    REQUIRE(wa->line_where([](const std::string& l) { return is_event(l, "progress"); }, kLong));
    CHECK(status(d, b, tmp.path)["state"] == "queued"); // waits while A runs
    auto wb = watch({"--server", d.endpoint()}, b, tmp.path);
    REQUIRE(wb->wait_exit(kLong) == 0); // then runs to completion
    REQUIRE(wa->wait_exit(kLong) == 0);
    std::string a_done, b_start;
    for (const auto& e : events_of(wa->out())) {
        if (e.value("type", std::string()) == "state" &&
            e.value("state", std::string()) == "completed")
            a_done = e["time"];
    }
    for (const auto& e : events_of(wb->out())) {
        if (e.value("type", std::string()) == "state" &&
            e.value("state", std::string()) == "starting")
            b_start = e["time"];
    }
    REQUIRE(!a_done.empty());
    REQUIRE(!b_start.empty());
    CHECK(a_done <= b_start); // B started only after A had ended
}

TEST_CASE("a wrong --server-key is refused naming the key and is not pinned; the right key then "
          "connects and is pinned",
          "[wrong-server-key]") {
    TempDir tmp("wrongkey");
    const fs::path config = tmp.path / "config";
    const std::vector<std::string> env{"DLSM_CONFIG_DIR=" + config.string()};
    const auto init = run_client({"keys", "init"}, tmp.path, env);
    INFO(init.err);
    REQUIRE(init.status == 0);
    const std::string client_key = init.out.substr(0, init.out.find('\n'));

    const fs::path state = tmp.path / "state";
    Daemon d(state, {}, true); // CURVE
    {
        Proc a({kDaemon, "authorize", "--state-dir", state.string(), "--", "root", client_key},
               tmp.path / "authorize.err");
        REQUIRE(a.wait_exit(seconds(30)) == 0);
    }
    std::string daemon_key;
    {
        std::ifstream in(state / "server.key");
        for (std::string line; std::getline(in, line);) {
            if (line.rfind("public ", 0) == 0)
                daemon_key = line.substr(7);
        }
    }
    REQUIRE(dlsm::is_z85_key(daemon_key));
    const std::string wrong_key = dlsm::make_curve_key_pair().public_key;
    const fs::path known = config / "known_daemons";
    REQUIRE_FALSE(fs::exists(known));

    // Wrong key: refused, quickly, saying the key may be wrong; nothing pinned.
    const auto t0 = Clock::now();
    const auto w =
        run_client({"list", "--server", d.endpoint(), "--server-key", wrong_key}, tmp.path, env);
    const auto took = std::chrono::duration_cast<milliseconds>(Clock::now() - t0);
    INFO(w.err);
    CHECK(w.status != 0);
    CHECK(w.err.find("wrong server key?") != std::string::npos);
    CHECK(w.err.find(wrong_key) != std::string::npos);
    CHECK(w.err.find(d.endpoint()) != std::string::npos);
    CHECK(took < seconds(5)); // the first ping's timeout (Connection::kFirstPingMs)
    CHECK_FALSE(fs::exists(known));

    // Right key: served (not "CHANGED"), and now pinned.
    const auto r =
        run_client({"list", "--server", d.endpoint(), "--server-key", daemon_key}, tmp.path, env);
    INFO(r.err);
    CHECK(r.status == 0);
    CHECK(r.err.find("CHANGED") == std::string::npos);
    std::ifstream in(known);
    std::stringstream pinned;
    pinned << in.rdbuf();
    CHECK(pinned.str() == daemon_key + " " + d.endpoint() + "\n");

    // Pinned: the key may be left out; a different key is now refused as a changed key.
    CHECK(run_client({"list", "--server", d.endpoint()}, tmp.path, env).status == 0);
    const auto c =
        run_client({"list", "--server", d.endpoint(), "--server-key", wrong_key}, tmp.path, env);
    CHECK(c.status == 2);
    CHECK(c.err.find("CHANGED") != std::string::npos);
}

TEST_CASE("a killed rank: the job, run.json and merge say failed, for dlsmd and for dlsm run",
          "[dead-rank]") {
    TempDir tmp("dead-rank");
    // A long bar with many frames: some are written before the kill, most never.
    make_bar(tmp.path / "model", 400000, 400, 1.0);
    const auto kill_a_rank = [](const std::string& results) {
        std::vector<pid_t> ranks;
        REQUIRE(wait_until(
            [&] {
                ranks = solver_processes(results);
                return ranks.size() == 2 &&
                       fs::exists(fs::path(results) / dlsm::frame_file_name(1, 1));
            },
            kLong));
        REQUIRE(::kill(ranks[0], SIGKILL) == 0);
    };

    SECTION("a job of dlsmd") {
        Daemon d(tmp.path / "state");
        const std::string job = submit(d, tmp.path / "model", tmp.path);
        auto w = watch({"--server", d.endpoint()}, job, tmp.path);
        kill_a_rank((tmp.path / "state" / "jobs" / job / "results").string());
        REQUIRE(w->wait_exit(kLong) != 0);
        const json st = status(d, job, tmp.path);
        CHECK(st["state"] == "failed");
        const auto f = run_client(
            {"fetch", job, "-o", (tmp.path / "fetched").string(), "--server", d.endpoint()},
            tmp.path);
        INFO(f.err);
        REQUIRE(f.status == 0);
        const auto m = dlsm::read_run_manifest(tmp.path / "fetched");
        CHECK(m.status == dlsm::RunStatus::Failed);
        CHECK(m.finished.has_value());
        // The job's failure message, e.g. "mpirun … exit 137 …; stderr ends: …".
        CHECK(m.message.value_or("") == st["attempts"][0].value("message", std::string("?")));
        check_merge_of_killed_run(tmp.path / "fetched", tmp.path);
    }
    SECTION("dlsm run") {
        const fs::path out = tmp.path / "local";
        Proc run({kClient, "run", (tmp.path / "model").string(), "--ranks", "2", "--no-merge",
                  "--json", "-o", out.string()},
                 tmp.path / "run.err", mpi_env());
        kill_a_rank(out.string());
        REQUIRE(run.wait_exit(kLong) != 0);
        const auto m = dlsm::read_run_manifest(out);
        CHECK(m.status == dlsm::RunStatus::Failed);
        CHECK(m.message.value_or("").find("without the run's end recorded") != std::string::npos);
        check_merge_of_killed_run(out, tmp.path);
    }
}

// `dlsm run`'s progress line on a terminal (issue 25): fitted to its width, redrawn at most ~10
// times a second, and the solver's messages (its stderr) each on a line of its own; plain lines,
// without control characters, when stdout is not a terminal.
TEST_CASE("dlsm run's progress line fits the terminal and never mixes with the solver's lines",
          "[progress-tty]") {
    TempDir tmp("progress-tty");
    make_bar(tmp.path / "model", 6000, 4, 4.0, {10, 10, 20});
    constexpr unsigned short kColumns = 60;
    const auto start = Clock::now();
    PtyClient c({"run", (tmp.path / "model").string(), "--ranks", "1", "--threads", "2",
                 "--no-merge", "-o", (tmp.path / "res").string()},
                {}, kColumns);
    REQUIRE(c.wait_exit(kLong) == 0);
    const double seconds_run = std::chrono::duration<double>(Clock::now() - start).count();
    const std::string& t = c.seen();
    INFO(t.substr(t.size() > 3000 ? t.size() - 3000 : 0));
    // What the terminal shows between control sequences: the progress line never as wide as
    // the terminal (a line in the last column wraps), every solver line at a line's start.
    std::size_t redraws = 0, widest = 0, solver_lines = 0, misplaced = 0;
    std::size_t at = 0;
    bool redrawn = false; // the piece follows "\r\033[K": the progress line
    while (at < t.size()) {
        std::size_t next = t.find_first_of("\r\n\033", at);
        if (next == std::string::npos)
            next = t.size();
        const std::string piece = t.substr(at, next - at);
        if (redrawn && piece.find(" ETA ") != std::string::npos)
            widest = std::max(widest, piece.size());
        for (std::size_t k = piece.find("dlsm-solve:"); k != std::string::npos;
             k = piece.find("dlsm-solve:", k + 1)) {
            ++solver_lines;
            misplaced += k != 0;
        }
        redrawn = t.compare(next, 4, "\r\033[K") == 0;
        redraws += redrawn;
        at = next + (redrawn ? 4 : 1);
    }
    CHECK(widest < kColumns);
    CHECK(solver_lines > 0); // its summary line, at least
    CHECK(misplaced == 0);
    CHECK(redraws > 0);
    // (an upper bound: messages clear and redraw the line once more each)
    CHECK(double(redraws) <= 10.0 * seconds_run + 20 + double(solver_lines));
    const std::string n = std::to_string(6000 / kSanitizerStepDivisor);
    CHECK(t.find("step " + n + "/" + n) != std::string::npos); // the last record is drawn

    // Not a terminal: plain lines.
    const auto plain = run_client({"run", (tmp.path / "model").string(), "--ranks", "1",
                                   "--no-merge", "-o", (tmp.path / "res2").string()},
                                  tmp.path);
    REQUIRE(plain.status == 0);
    CHECK(plain.out.find('\r') == std::string::npos);
    CHECK(plain.out.find('\033') == std::string::npos);
    CHECK(plain.out.find("step " + n + "/" + n) != std::string::npos);
}
