// dlsmd --backend slurm against a real Slurm (tests/support/slurm_cluster.hpp: munged,
// slurmctld and two slurmd n1, n2 on this machine): the real client, the real solver under
// `srun --mpi=pmix`, and the local backend's result as the reference. Each case has its own
// cluster and daemon; every wait is on what the programs say, with a deadline.
#include <signal.h>
#include <sys/stat.h>

#include <catch2/catch.hpp>

#include <fstream>
#include <set>

#include "../support/slurm_cluster.hpp"
#include "dlsm/base/hash.hpp"
#include "support.hpp"

using namespace dlsm::itest;
using dlsm::test::SlurmCluster;

namespace {

constexpr auto kLong = seconds(240);

// munged insists that every folder above its socket be searchable by all: the temporary folder
// (mkdtemp: 0700) is opened to 0755 for the cluster inside it.
fs::path open_for_munge(const fs::path& dir) {
    fs::permissions(dir, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec |
                             fs::perms::others_read | fs::perms::others_exec);
    return dir;
}

// The cluster's environment for the client too (sbatch is run by the daemon only, but
// OMPI_MCA_btl matters to `dlsm run`'s reference run as little as it does to the job).
struct Site {
    TempDir tmp;
    SlurmCluster cluster;
    std::unique_ptr<Daemon> daemon;
    explicit Site(const std::string& tag, std::vector<std::string> daemon_args = {})
        : tmp(tag), cluster(open_for_munge(tmp.path) / "slurm") {
        start(std::move(daemon_args));
    }
    void start(std::vector<std::string> args = {}) {
        std::vector<std::string> a{"--backend", "slurm", "--slurm-poll", "1"};
        a.insert(a.end(), args.begin(), args.end());
        daemon = std::make_unique<Daemon>(tmp.path / "state", a, false, cluster.env());
    }
    const fs::path& path() const { return tmp.path; }
    std::vector<std::string> server() const { return {"--server", daemon->endpoint()}; }
    // `dlsm submit MODEL EXTRA…` (one rank unless EXTRA says --ranks).
    std::string submit(const fs::path& model, const std::vector<std::string>& extra) const {
        std::vector<std::string> args{"submit", model.string(), "--server", daemon->endpoint()};
        args.insert(args.end(), extra.begin(), extra.end());
        const auto r = run_client(args, tmp.path);
        INFO(r.err);
        REQUIRE(r.status == 0);
        std::string id = r.out.substr(0, r.out.find('\n'));
        REQUIRE(dlsm::protocol::is_job_id(id));
        return id;
    }
    json status(const std::string& job) const {
        return dlsm::itest::status(*daemon, job, tmp.path);
    }
    std::unique_ptr<Proc> watch(const std::string& job) const {
        return dlsm::itest::watch(server(), job, tmp.path);
    }
    fs::path job_dir(const std::string& job) const { return tmp.path / "state" / "jobs" / job; }
    // Slurm's jobs named after a dlsm job (any attempt).
    std::vector<std::string> slurm_jobs_of(const std::string& job) const {
        const auto r = cluster.run({"squeue", "--noheader", "--states=all", "--format=%i %j"});
        REQUIRE(r.status == 0);
        std::vector<std::string> ids;
        std::istringstream in(r.output);
        std::string id, name;
        while (in >> id >> name) {
            if (name.rfind("dlsm-" + job + "-", 0) == 0)
                ids.push_back(id);
        }
        return ids;
    }
};

bool has_event(const std::string& out, const std::string& type, const std::string& key,
               const std::string& contains) {
    for (const auto& e : json_lines(out)) {
        if (e.value("type", std::string()) == type &&
            e.value(key, std::string()).find(contains) != std::string::npos)
            return true;
    }
    return false;
}

void local_run(const fs::path& model, const fs::path& out, const fs::path& scratch) {
    const auto r = run_client({"run", model.string(), "--ranks", "2", "-o", out.string()}, scratch);
    INFO(r.err);
    REQUIRE(r.status == 0);
}

} // namespace

TEST_CASE("a 2-node, 4-rank job through Slurm: watched, fetched while it runs, merged equal to "
          "a local run",
          "[flow]") {
    Site s("slurm-flow");
    make_bar(s.path() / "model", 20000, 6, 12.0);
    const std::string job = s.submit(s.path() / "model", {"--ranks", "4", "--nodes", "2"});
    Proc fetch({kClient, "fetch", job, "--follow", "--json", "-o", (s.path() / "fetched").string(),
                "--server", s.daemon->endpoint()},
               s.path() / "fetch.err", mpi_env());
    auto w = s.watch(job);
    const auto wrc = w->wait_exit(kLong);
    INFO(w->err());
    INFO(s.daemon->log());
    REQUIRE(wrc == 0);
    const auto frc = fetch.wait_exit(kLong);
    INFO(fetch.err());
    REQUIRE(frc == 0);
    // Some file came while the job ran.
    bool while_running = false;
    for (const auto& e : json_lines(fetch.out())) {
        while_running = while_running || (e.value("event", std::string()) == "fetched" &&
                                          e.value("job_state", std::string()) == "running");
    }
    CHECK(while_running);
    // watch told what Slurm did with it.
    CHECK(has_event(w->out(), "note", "message", "RUNNING"));

    const json st = s.status(job);
    CHECK(st["backend"] == "slurm");
    REQUIRE(st["attempts"].size() == 1);
    const json batch = st["attempts"][0]["batch"];
    CHECK(!batch.value("id", std::string()).empty());
    CHECK(batch.value("nodes", std::string()) == "n[1-2]"); // ranks on both nodes
    // The batch script's own start record says the same; the exact script and sbatch command
    // are kept with the attempt.
    const fs::path attempt = s.job_dir(job) / "attempts" / "1";
    const auto started = json::parse(std::ifstream(attempt / "started.json"));
    CHECK(started["nodes"] == "n[1-2]");
    CHECK(fs::exists(attempt / "job.sbatch"));
    const auto sb = json::parse(std::ifstream(attempt / "sbatch.json"));
    bool nodes_arg = false;
    for (const auto& a : sb["argv"])
        nodes_arg = nodes_arg || a == "--nodes=2";
    CHECK(nodes_arg);
    CHECK(s.slurm_jobs_of(job).size() == 1);

    local_run(s.path() / "model", s.path() / "local", s.path());
    require_same_results(s.path() / "fetched", s.path() / "local");
}

TEST_CASE("cancel of a running Slurm job: every rank gone, the state cancelled, a checkpoint "
          "written",
          "[cancel]") {
    Site s("slurm-cancel", {"--cancel-grace", "20s"});
    make_bar(s.path() / "model", 4000000, 4, 1.0);
    const std::string job = s.submit(s.path() / "model", {"--ranks", "2"});
    auto w = s.watch(job);
    REQUIRE(w->line_where([](const std::string& l) { return is_event(l, "progress"); }, kLong));
    const fs::path results = s.job_dir(job) / "results";
    const auto ranks = solver_processes(results);
    REQUIRE(ranks.size() == 2);
    const auto t0 = Clock::now();
    const auto c = run_client({"cancel", job, "--server", s.daemon->endpoint()}, s.path());
    INFO(c.err);
    REQUIRE(c.status == 0);
    REQUIRE(w->wait_exit(kLong) == 3);      // watch: cancelled
    CHECK(Clock::now() - t0 < seconds(20)); // within the grace period
    CHECK(s.status(job)["state"] == "cancelled");
    CHECK(solver_processes(results).empty());
    for (pid_t p : ranks)
        CHECK((::kill(p, 0) != 0 || comm_of(p) != "dlsm-solve"));
    // The ranks got SIGTERM first and checkpointed: `dlsm restart` can continue.
    CHECK(fs::exists(results / "checkpoint" / "latest.json"));
}

TEST_CASE("a failing job and an unknown partition end failed with the reason; the daemon goes "
          "on serving",
          "[fail]") {
    Site s("slurm-fail");
    make_bar(s.path() / "model", 4000000, 4, 1.0);
    make_bar(s.path() / "small", 300, 1, 1.0);

    // An unknown partition: sbatch refuses, the job fails with Slurm's words.
    const std::string bad = s.submit(s.path() / "small", {"--partition", "nosuch"});
    auto wb = s.watch(bad);
    CHECK(wb->wait_exit(kLong) == 1);
    const json sb = s.status(bad);
    CHECK(sb["state"] == "failed");
    INFO(sb.dump());
    CHECK(sb["message"].get<std::string>().find("sbatch refused") != std::string::npos);
    CHECK(sb["message"].get<std::string>().find("artition") != std::string::npos);

    // A rank killed: srun ends the step, the job fails with the exit status.
    const std::string job = s.submit(s.path() / "model", {"--ranks", "2"});
    auto w = s.watch(job);
    REQUIRE(w->line_where([](const std::string& l) { return is_event(l, "progress"); }, kLong));
    const auto ranks = solver_processes(s.job_dir(job) / "results");
    REQUIRE(!ranks.empty());
    ::kill(ranks.front(), SIGKILL);
    CHECK(w->wait_exit(kLong) == 1); // watch: failed
    const json st = s.status(job);
    CHECK(st["state"] == "failed");
    CHECK(st["attempts"][0]["exit_code"].is_number_integer());
    CHECK(st["attempts"][0]["exit_code"] != 0);
    CHECK(solver_processes(s.job_dir(job) / "results").empty());

    // Still serving: a good job runs to the end.
    const std::string good = s.submit(s.path() / "small", {});
    CHECK(s.watch(good)->wait_exit(kLong) == 0);
}

TEST_CASE("a run longer than its wall time goes on from its checkpoint in new Slurm jobs and "
          "ends bit-identical to an uninterrupted run",
          "[walltime]") {
    // Slurm's limit is whole minutes: --time 1, and the daemon's warning at half of it (its cap
    // for short limits), so Slurm's SIGTERM reaches the ranks 30 s into each attempt. The run
    // takes about 40 s on an idle 2-core machine, longer beside the reference run (on one rank,
    // at the same time): two attempts at least.
    Site s("slurm-walltime", {"--slurm-warn", "50s"});
    make_bar(s.path() / "model", 160000, 5, 0.02);
    Proc reference({kClient, "run", (s.path() / "model").string(), "--ranks", "1", "-o",
                    (s.path() / "local").string()},
                   s.path() / "reference.err", mpi_env());
    const std::string job =
        s.submit(s.path() / "model", {"--ranks", "2", "--time", "1", "--continue", "20"});
    auto w = s.watch(job);
    const auto wrc = w->wait_exit(seconds(900));
    INFO(w->err());
    INFO(s.daemon->log());
    REQUIRE(wrc == 0);
    const json st = s.status(job);
    INFO(st.dump(1));
    CHECK(st["state"] == "completed");
    REQUIRE(st["attempts"].size() >= 2); // it was stopped at least once
    std::set<std::string> ids;
    for (std::size_t i = 0; i < st["attempts"].size(); ++i) {
        const json& a = st["attempts"][i];
        ids.insert(a["batch"].value("id", std::string()));
        if (i > 0) {
            CHECK(a["continuation"] == true);
            CHECK(a["restart"] == true);
        }
        if (i + 1 < st["attempts"].size())
            CHECK(a["exit_code"] == 3); // stopped by the signal, checkpoint written
    }
    CHECK(ids.size() == st["attempts"].size()); // one Slurm job per attempt

    const auto f = run_client({"fetch", job, "--follow", "--json", "-o",
                               (s.path() / "fetched").string(), "--server", s.daemon->endpoint()},
                              s.path());
    INFO(f.err);
    REQUIRE(f.status == 0);
    const auto rrc = reference.wait_exit(seconds(600));
    INFO(reference.err());
    REQUIRE(rrc == 0);
    require_same_results(s.path() / "fetched", s.path() / "local");
}

TEST_CASE("dlsmd killed -9 while its Slurm job runs: re-adopted, completes, submitted once",
          "[daemon-restart]") {
    Site s("slurm-kill9");
    make_bar(s.path() / "model", 30000, 4, 1.0);
    const std::string job = s.submit(s.path() / "model", {"--ranks", "2"});
    auto w = s.watch(job);
    REQUIRE(w->line_where([](const std::string& l) { return is_event(l, "progress"); }, kLong));
    s.daemon->kill9();
    REQUIRE(!solver_processes(s.job_dir(job) / "results").empty()); // the job runs on
    s.start();
    auto w2 = s.watch(job);
    const auto rc = w2->wait_exit(kLong);
    INFO(w2->err());
    INFO(s.daemon->log());
    REQUIRE(rc == 0);
    CHECK(has_event(w2->out(), "note", "message", "re-adopted"));
    const json st = s.status(job);
    CHECK(st["state"] == "completed");
    CHECK(st["attempts"].size() == 1);
    CHECK(s.slurm_jobs_of(job).size() == 1); // never submitted twice
}

TEST_CASE("slurmctld restarted while a job runs: the job completes and dlsm reports it",
          "[ctld-restart]") {
    Site s("slurm-ctld");
    make_bar(s.path() / "model", 30000, 4, 1.0);
    const std::string job = s.submit(s.path() / "model", {"--ranks", "2"});
    auto w = s.watch(job);
    REQUIRE(w->line_where([](const std::string& l) { return is_event(l, "progress"); }, kLong));
    s.cluster.stop_controller();
    // The ranks go on without the controller.
    CHECK(!solver_processes(s.job_dir(job) / "results").empty());
    s.cluster.start_controller();
    const auto rc = w->wait_exit(kLong);
    INFO(w->err());
    INFO(s.daemon->log());
    REQUIRE(rc == 0);
    CHECK(s.status(job)["state"] == "completed");
}

TEST_CASE("a job Slurm cannot start yet shows PENDING with Slurm's reason", "[pending]") {
    Site s("slurm-pending");
    make_bar(s.path() / "long", 4000000, 4, 1.0);
    make_bar(s.path() / "small", 300, 1, 1.0);
    // The first job takes every CPU of both nodes; the second has to wait.
    const int cpus = 2 * s.cluster.cpus_per_node();
    const std::string a = s.submit(s.path() / "long", {"--ranks", std::to_string(cpus)});
    auto wa = s.watch(a);
    REQUIRE(wa->line_where([](const std::string& l) { return is_event(l, "progress"); }, kLong));
    const std::string b = s.submit(s.path() / "small", {});
    auto wb = s.watch(b);
    const auto pending = wb->line_where(
        [](const std::string& l) {
            const auto j = json::parse(l, nullptr, false);
            return j.is_object() && j.value("type", std::string()) == "note" &&
                   j.value("message", std::string()).find("PENDING (Resources)") !=
                       std::string::npos;
        },
        kLong);
    INFO(wb->out());
    REQUIRE(pending);
    const json st = s.status(b);
    CHECK(st["state"] == "starting");
    CHECK(st["attempts"][0]["batch"]["state"] == "PENDING");
    CHECK(st["attempts"][0]["batch"]["reason"] == "Resources");
    // The human status says so too.
    const auto human = run_client({"status", b, "--server", s.daemon->endpoint()}, s.path());
    CHECK(human.out.find("PENDING") != std::string::npos);
    CHECK(human.out.find("Resources") != std::string::npos);
    for (const auto& j : {a, b}) {
        const auto c = run_client({"cancel", j, "--server", s.daemon->endpoint()}, s.path());
        CHECK(c.status == 0);
    }
    CHECK(wb->wait_exit(kLong) == 3);
    CHECK(wa->wait_exit(kLong) == 3);
}

TEST_CASE("50 queued jobs cost one squeue per poll interval, not one per job", "[poll-cost]") {
    TempDir tmp("slurm-poll");
    SlurmCluster cluster(open_for_munge(tmp.path) / "slurm");
    // A squeue on PATH that counts its calls, then runs the real one.
    const fs::path bin = tmp.path / "bin";
    fs::create_directories(bin);
    const fs::path calls = tmp.path / "squeue.calls";
    {
        std::ofstream f(bin / "squeue");
        f << "#!/bin/sh\necho x >> '" << calls.string() << "'\nexec /usr/bin/squeue \"$@\"\n";
    }
    fs::permissions(bin / "squeue", fs::perms::owner_all);
    std::vector<std::string> env = cluster.env();
    env.push_back("PATH=" + bin.string() + ":" + std::getenv("PATH"));
    // The daemon's options from its config file this time (CLI11: TOML or INI).
    {
        std::ofstream f(tmp.path / "dlsmd.toml");
        f << "backend = \"slurm\"\nslurm-poll = \"2s\"\nsbatch-allow = [\"begin\"]\n";
    }
    Daemon d(tmp.path / "state", {"--config", (tmp.path / "dlsmd.toml").string()}, false, env);
    make_bar(tmp.path / "model", 300, 1, 1.0);
    std::vector<std::string> jobs;
    jobs.reserve(50);
    for (int i = 0; i < 50; ++i) {
        jobs.push_back(submit(d, tmp.path / "model", tmp.path, {"--sbatch", "begin=now+1hour"}));
    }
    // Every one is in Slurm's queue, waiting for its begin time.
    REQUIRE(wait_until(
        [&] {
            const auto r = cluster.run({"squeue", "--noheader", "--states=PENDING", "--format=%j"});
            return std::count(r.output.begin(), r.output.end(), '\n') + 1 >= 50;
        },
        seconds(120)));
    auto count = [&] {
        std::ifstream in(calls);
        return std::count(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>(),
                          '\n');
    };
    // Quiet now: over 8 s at a 2 s interval (1 s right after a change) at most ~9 polls.
    const auto before = count();
    const auto t0 = Clock::now();
    std::this_thread::sleep_for(seconds(8)); // the measured window, not a synchronisation
    const auto polls = count() - before;
    const double window = std::chrono::duration<double>(Clock::now() - t0).count();
    INFO("squeue calls in " << window << " s: " << polls);
    CHECK(polls >= 3);          // it does poll
    CHECK(polls <= window + 2); // one call per interval for all 50 jobs, never one per job
    const json st = status(d, jobs.back(), tmp.path);
    CHECK(st["attempts"][0]["batch"]["state"] == "PENDING");
    CHECK(st["attempts"][0]["batch"]["reason"] == "BeginTime");
}

TEST_CASE("dlsm server start --backend slurm starts a Slurm daemon; info and status name the "
          "cluster and its partitions",
          "[server-start]") {
    TempDir tmp("slurm-start");
    SlurmCluster cluster(open_for_munge(tmp.path) / "slurm");
    const fs::path state = tmp.path / "state";
    std::vector<std::string> env = cluster.env();
    env.push_back("DLSM_STATE_DIR=" + state.string());
    const auto start =
        run_client({"server", "start", "--backend", "slurm", "--json"}, tmp.path, env);
    INFO(start.err);
    REQUIRE(start.status == 0);
    struct Stop { // the daemon is detached: stopped however the test ends
        std::vector<std::string> env;
        fs::path scratch;
        ~Stop() {
            try {
                run_client({"server", "stop"}, scratch, env);
            } catch (...) { // a destructor must not throw; the fixture's teardown follows
            }
        }
    } stop{env, tmp.path};
    const json pong = json::parse(start.out);
    CHECK(pong["backend"] == "slurm");
    CHECK(pong["scheduler"]["cluster"] == cluster.cluster_name());
    bool debug_default = false, small = false;
    for (const auto& p : pong["scheduler"]["partitions"]) {
        debug_default =
            debug_default || (p["name"] == "debug" && p["default"] == true && p["nodes"] == 2);
        small = small || p["name"] == "small";
    }
    CHECK(debug_default);
    CHECK(small);
    const auto status = run_client({"server", "status"}, tmp.path, env);
    CHECK(status.status == 0);
    CHECK(status.out.find("slurm") != std::string::npos);
    CHECK(status.out.find(cluster.cluster_name()) != std::string::npos);
    // dlsmd info (what the client asks over SSH) says the same.
    Proc info({kDaemon, "info", "--state-dir", state.string()}, tmp.path / "info.err");
    REQUIRE(info.wait_exit(seconds(30)) == 0);
    const json i = json::parse(info.out());
    CHECK(i["running"] == true);
    CHECK(i["backend"] == "slurm");
    CHECK(i["scheduler"]["cluster"] == cluster.cluster_name());
    // An sbatch option outside the daemon's allow-list (here empty) is refused, naming it.
    make_bar(tmp.path / "model", 300, 1, 1.0);
    const auto bad = run_client({"submit", (tmp.path / "model").string(), "--sbatch", "gres=gpu:1"},
                                tmp.path, env);
    CHECK(bad.status != 0);
    CHECK(bad.err.find("gres") != std::string::npos);
    CHECK(bad.err.find("allow") != std::string::npos);
}

TEST_CASE("sbatch's reply lost with the daemon (killed -9): the restarted daemon finds the job "
          "by its name and never submits it twice",
          "[lost-reply]") {
    TempDir tmp("slurm-lost");
    SlurmCluster cluster(open_for_munge(tmp.path) / "slurm");
    // An sbatch whose submission reaches Slurm but whose reply never comes back.
    const fs::path bin = tmp.path / "bin";
    fs::create_directories(bin);
    const fs::path marker = tmp.path / "submitted";
    {
        std::ofstream f(bin / "sbatch");
        f << "#!/bin/sh\nout=$(/usr/bin/sbatch \"$@\") || exit $?\necho \"$out\" > '"
          << marker.string() << ".tmp'\nmv '" << marker.string() << ".tmp' '" << marker.string()
          << "'\nexec sleep 300\n";
    }
    fs::permissions(bin / "sbatch", fs::perms::owner_all);
    std::vector<std::string> env = cluster.env();
    const fs::path state = tmp.path / "state";
    const std::vector<std::string> args{"--backend", "slurm", "--slurm-poll", "1"};
    auto lost_env = env;
    lost_env.push_back("PATH=" + bin.string() + ":" + std::getenv("PATH"));
    auto d = std::make_unique<Daemon>(state, args, false, lost_env);
    make_bar(tmp.path / "model", 3000, 2, 1.0);
    const std::string job = submit(*d, tmp.path / "model", tmp.path);
    REQUIRE(wait_until([&] { return fs::exists(marker); }, seconds(60)));
    // Slurm has the job; the daemon does not know its id. Kill both the daemon and its sbatch.
    d->kill9();
    const fs::path attempt = state / "jobs" / job / "attempts" / "1";
    REQUIRE(!fs::exists(attempt / "slurm.json"));
    const auto pid = json::parse(std::ifstream(attempt / "sbatch.pid")).value("pid", 0);
    REQUIRE(pid > 0);
    ::kill(pid, SIGKILL);
    REQUIRE(
        wait_until([&] { return ::kill(pid, 0) != 0 || comm_of(pid) != "sleep"; }, seconds(10)));

    Daemon d2(state, args, false, env);
    auto w = watch({"--server", d2.endpoint()}, job, tmp.path);
    const auto rc = w->wait_exit(kLong);
    INFO(w->err());
    INFO(d2.log());
    REQUIRE(rc == 0);
    std::string submitted;
    std::getline(std::ifstream(marker), submitted);
    const json st = status(d2, job, tmp.path);
    CHECK(st["state"] == "completed");
    CHECK(st["attempts"].size() == 1);
    CHECK(st["attempts"][0]["batch"]["id"] == submitted); // the job Slurm got, adopted
    const auto r = cluster.run({"squeue", "--noheader", "--states=all", "--format=%j"});
    int named = 0;
    std::istringstream in(r.output);
    for (std::string name; in >> name;)
        named += name.rfind("dlsm-" + job + "-", 0) == 0;
    CHECK(named == 1); // submitted once
}
