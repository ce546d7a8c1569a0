// Smoke tests of the Slurm fixture (tests/support/slurm_cluster.hpp): a real slurmctld and two
// slurmd on this machine. Each case is its own ctest test (slurm.fixture.<tag>) with its own
// cluster, folder and ports. They wait on what Slurm reports, with deadlines, never on sleeps.
//
// Measured on the 2-core Debian 12 test machine (Slurm 22.05.8), for the backend's author (the
// hidden case "[measure]" at the end prints most of it again):
// - bring-up to both nodes idle 1.0-1.5 s. sbatch to RUNNING: 0.8-1.1 s (the once-a-second main
//   scheduler), but ~2.1 s for the first job after slurmctld starts (its scheduler begins ~3 s
//   after start). A 4-rank srun job on both nodes: ~3 s from sbatch to COMPLETED.
// - `squeue -h -t all --me -o '%i|%T|%r|%N|%j'` prints e.g.
//     7|PENDING|Resources||wrap            (nodes busy)   8|PENDING|Priority||wrap (behind 7)
//     9|PENDING|JobHeldUser||wrap          (sbatch -H)    10|PENDING|PartitionNodeLimit||wrap
//     11|PENDING|PartitionConfig||wrap     (-n9)          6|RUNNING|None|n[1-2]|wrap
//     12|PENDING|Nodes required for job are DOWN, DRAINED or reserved for jobs in higher
//        priority partitions||wrap         (-p small while n1 is busy: a reason with spaces)
//     1|FAILED|NonZeroExitCode|n1|wrap     3|COMPLETED|None|n1|wrap
//     6|CANCELLED|None|n[1-2]|wrap         26|TIMEOUT|TimeLimit|n1|wrap
//   `-j a,b` with unknown ids leaves them out (rc 0); `-j x` of one unknown id is rc 1.
// - `--nodes=3` (only 2 exist) is accepted (rc 0, EnforcePartLimits is off) and pends with
//   reason PartitionNodeLimit; `-n 9` (more CPUs than exist) pends with PartitionConfig; an
//   unknown partition is refused at sbatch (rc 1, "Invalid partition name specified").
// - `scancel --signal=TERM JOB` reaches the srun steps' ranks only (not the batch shell), within
//   0.2 s; srun returns the ranks' exit code (42 here); the step's log says "STEP … CANCELLED"
//   all the same; the job's state is the batch script's exit (`srun …; echo` is COMPLETED 0:0,
//   `exec srun` FAILED 42:0). `--full` also signals the batch shell, and srun then SIGKILLs its
//   ranks. On a PENDING job `scancel --signal=TERM` blocks ~95 s retrying, then rc 228 ("Job
//   can not be altered now"): use `scancel --state=RUNNING --signal=TERM` (instant, rc 0, the
//   pending job untouched) and a plain scancel for pending ones (CANCELLED, ExitCode 0:15).
// - `--time` is whole minutes: `--time=0:05` becomes TimeLimit=00:01:00 (TIMEOUT at 60 s ±0.3).
//   `--signal=TERM@40` signals the steps only (B: for the batch shell), on time (±1 s).
// - While slurmctld is down every client command takes ~9 s to fail (rc 1, "Unable to contact
//   slurm controller"). Stopping it takes 0.1-1.7 s, restarting 0.1-1 s; the nodes are "unk"
//   for a moment after while jobs run on. A batch job that ended while it was down was recorded
//   0.6-15 s after the restart (slurmd retries the completion).
// - --mem/--mem-per-cpu need RealMemory on the nodes (Options::real_memory_mb), else sbatch
//   fails "Requested node configuration is not available".
#include <signal.h>

#include <catch2/catch.hpp>

#include <algorithm>
#include <fstream>
#include <map>
#include <optional>
#include <regex>
#include <set>
#include <sstream>
#include <thread>

#include "../support/slurm_cluster.hpp"
#include "../support/temp_dir.hpp"
#include "dlsm/base/process.hpp"

namespace fs = std::filesystem;
using dlsm::test::SlurmCluster;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

namespace {

// The Key=value fields of `scontrol show job -o ID`; empty when Slurm does not know the job.
std::map<std::string, std::string> job_fields(const SlurmCluster& c, const std::string& id) {
    const auto r = c.run({"scontrol", "show", "job", "-o", id});
    std::map<std::string, std::string> out;
    if (r.status != 0)
        return out;
    std::istringstream words(r.output);
    for (std::string w; words >> w;) {
        const auto eq = w.find('=');
        if (eq != std::string::npos)
            out.emplace(w.substr(0, eq), w.substr(eq + 1));
    }
    return out;
}

// Waits until the job's JobState is one of `states`; returns its fields then. FAILs the test
// with the last fields seen when `timeout` passes first.
std::map<std::string, std::string> wait_state(const SlurmCluster& c, const std::string& id,
                                              const std::set<std::string>& states,
                                              std::chrono::seconds timeout) {
    const auto end = Clock::now() + timeout;
    std::map<std::string, std::string> f;
    for (;;) {
        f = job_fields(c, id);
        if (states.count(f["JobState"]))
            return f;
        if (Clock::now() > end)
            FAIL("job " << id << " never reached the state asked for; last JobState="
                        << f["JobState"] << " Reason=" << f["Reason"]);
        std::this_thread::sleep_for(50ms);
    }
}

std::string submit(const SlurmCluster& c, const std::vector<std::string>& args) {
    std::vector<std::string> argv{"sbatch", "--parsable"};
    argv.insert(argv.end(), args.begin(), args.end());
    const auto r = c.run(argv);
    INFO(r.output);
    REQUIRE(r.status == 0);
    REQUIRE(std::regex_match(r.output, std::regex("[0-9]+")));
    return r.output;
}

std::string slurp(const fs::path& p) {
    std::ifstream in(p);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
}

// Gone, or a zombie that nobody has reaped yet.
bool gone(pid_t pid) {
    std::ifstream in("/proc/" + std::to_string(pid) + "/stat");
    std::string s((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (s.empty())
        return true;
    const auto close = s.rfind(')');
    return close != std::string::npos && close + 2 < s.size() && s[close + 2] == 'Z';
}

template <class F> double seconds_of(F&& f) {
    const auto t0 = Clock::now();
    f();
    return std::chrono::duration<double>(Clock::now() - t0).count();
}

} // namespace

TEST_CASE("bring-up: both nodes idle in the default partition, the cluster named", "[bring-up]") {
    TempDir tmp("slurm");
    std::unique_ptr<SlurmCluster> c;
    const double up = seconds_of([&] { c = std::make_unique<SlurmCluster>(tmp.path); });
    WARN("bring-up took " << up << " s");
    CHECK(up < 15);

    const auto nodes = c->run({"sinfo", "-h", "-N", "-o", "%N|%P|%t|%c"});
    INFO(nodes.output);
    REQUIRE(nodes.status == 0);
    // n1 and n2 idle in debug (the default, marked *), n1 also in small; 2 CPUs each.
    std::set<std::string> lines;
    std::istringstream in(nodes.output);
    for (std::string l; std::getline(in, l);)
        lines.insert(l);
    CHECK(lines ==
          std::set<std::string>{"n1|debug*|idle|2", "n2|debug*|idle|2", "n1|small|idle|2"});
    CHECK(c->partition() == "debug");

    const auto conf = c->run({"scontrol", "show", "config"});
    REQUIRE(conf.status == 0);
    CHECK(std::regex_search(conf.output, std::regex("ClusterName\\s*=\\s*" + c->cluster_name())));
    CHECK(c->cluster_name() == "dlsmtest");
    CHECK(c->env().front() == "SLURM_CONF=" + c->conf().string());
    CHECK(fs::exists(c->log_dir() / "slurmctld.log"));
    CHECK(c->daemon_pids().size() == 4);
}

TEST_CASE("a batch job's exit code: exit 7 ends FAILED 7:0", "[exit-code]") {
    TempDir tmp("slurm");
    SlurmCluster c(tmp.path);
    const auto t0 = Clock::now();
    const std::string id = submit(c, {"-D", tmp.path.string(), "--wrap", "exit 7"});
    const auto f = wait_state(c, id, {"FAILED", "COMPLETED"}, 30s);
    WARN("sbatch to FAILED took " << std::chrono::duration<double>(Clock::now() - t0).count()
                                  << " s");
    CHECK(f.at("JobState") == "FAILED");
    CHECK(f.at("ExitCode") == "7:0");
    CHECK(f.at("Reason") == "NonZeroExitCode");
    // The one permanent record without accounting (jobcomp/filetxt).
    const std::string jobcomp = slurp(c.log_dir() / "jobcomp.txt");
    CHECK(std::regex_search(jobcomp,
                            std::regex("JobId=" + id + " .*JobState=FAILED .*ExitCode=7:0")));
    // squeue sees it too, with the reason.
    const auto q = c.run({"squeue", "-h", "-t", "all", "-j", id, "-o", "%i|%T|%r"});
    CHECK(q.output == id + "|FAILED|NonZeroExitCode");
}

TEST_CASE("an MPI job through srun --mpi=pmix spans both nodes", "[mpi]") {
    TempDir tmp("slurm");
    SlurmCluster c(tmp.path);
    const fs::path script = tmp.path / "mpi.sh";
    {
        std::ofstream s(script);
        s << "#!/bin/sh\n"
          << "export OMPI_MCA_btl=self,tcp\n"
          << "exec srun --mpi=pmix -N2 -n4 " << DLSM_MPI_PROBE_EXE << "\n";
    }
    fs::permissions(script, fs::perms(0755));
    const auto t0 = Clock::now();
    const std::string id = submit(c, {"-N2", "-n4", "-D", tmp.path.string(), "-o",
                                      (tmp.path / "mpi-%j.out").string(), script.string()});
    const auto f = wait_state(c, id, {"COMPLETED", "FAILED", "CANCELLED", "TIMEOUT"}, 60s);
    WARN("sbatch of the 4-rank job to its end took "
         << std::chrono::duration<double>(Clock::now() - t0).count() << " s");
    const std::string out = slurp(tmp.path / ("mpi-" + id + ".out"));
    INFO(out);
    REQUIRE(f.at("JobState") == "COMPLETED");
    CHECK(f.at("NodeList") == "n[1-2]");

    const std::regex line("rank ([0-9]+) size ([0-9]+) nodeid ([0-9]+) node (n[12]) sum ([0-9]+)");
    std::set<int> ranks;
    std::map<std::string, std::string> node_of_id;
    std::istringstream in(out);
    for (std::string l; std::getline(in, l);) {
        std::smatch m;
        if (!std::regex_match(l, m, line))
            continue;
        ranks.insert(std::stoi(m[1]));
        CHECK(m[2] == "4");
        CHECK(m[5] == "6"); // 0+1+2+3: the allreduce crossed both nodes
        node_of_id[m[3]] = m[4];
    }
    CHECK(ranks == std::set<int>{0, 1, 2, 3});
    CHECK(node_of_id == std::map<std::string, std::string>{{"0", "n1"}, {"1", "n2"}});
}

TEST_CASE("a job survives a restart of slurmctld and completes", "[controller-restart]") {
    TempDir tmp("slurm");
    SlurmCluster c(tmp.path);
    // Long enough to outlast stop (~1.5 s) + start (~1 s): the job is still running when the
    // controller comes back. (One that ends while it is down is recorded later, see the top.)
    const std::string id = submit(c, {"-D", tmp.path.string(), "--wrap", "sleep 6"});
    wait_state(c, id, {"RUNNING"}, 30s);

    const double down = seconds_of([&] { c.stop_controller(); });
    CHECK_FALSE(c.controller_running());
    const auto ping = c.run({"scontrol", "ping"});
    CHECK(ping.output.find("DOWN") != std::string::npos);
    const double up = seconds_of([&] { c.start_controller(); });
    WARN("slurmctld stop " << down << " s, start " << up << " s");

    CHECK(job_fields(c, id).at("JobState") == "RUNNING"); // recovered from the state folder
    const auto f = wait_state(c, id, {"COMPLETED", "FAILED", "CANCELLED"}, 60s);
    CHECK(f.at("JobState") == "COMPLETED");
    CHECK(f.at("ExitCode") == "0:0");
    // New jobs are taken after the restart as well.
    const std::string next = submit(c, {"-D", tmp.path.string(), "--wrap", "true"});
    CHECK(wait_state(c, next, {"COMPLETED", "FAILED"}, 30s).at("JobState") == "COMPLETED");
}

TEST_CASE("teardown leaves no process of the fixture alive", "[teardown]") {
    TempDir tmp("slurm");
    std::optional<SlurmCluster> c(std::in_place, tmp.path);
    std::vector<pid_t> pids = c->daemon_pids();
    REQUIRE(pids.size() == 4);
    // A job running when the fixture goes: its slurmstepd and sleep must go too.
    const std::string id = submit(*c, {"-D", tmp.path.string(), "--wrap", "sleep 300"});
    wait_state(*c, id, {"RUNNING"}, 30s);
    std::vector<pid_t> job_pids;
    const auto end = Clock::now() + 10s;
    while (job_pids.empty() && Clock::now() < end) {
        job_pids = SlurmCluster::processes_under(tmp.path);
        std::erase_if(job_pids, [&](pid_t p) {
            return std::find(pids.begin(), pids.end(), p) != pids.end();
        });
        std::this_thread::sleep_for(20ms);
    }
    // slurmstepd (its log is in the folder) and the job's shell and sleep (SLURM_CONF).
    INFO("job processes: " << job_pids.size());
    REQUIRE(job_pids.size() >= 2);
    pids.insert(pids.end(), job_pids.begin(), job_pids.end());
    for (const pid_t p : pids)
        REQUIRE_FALSE(gone(p));

    const double down = seconds_of([&] { c.reset(); });
    WARN("teardown with a running job took " << down << " s");
    CHECK(down < 30);
    for (const pid_t p : pids) {
        INFO("pid " << p);
        CHECK(gone(p));
    }
    CHECK(SlurmCluster::processes_under(tmp.path).empty());
}

TEST_CASE("a cluster that cannot start says which part failed, and leaves nothing running",
          "[bring-up-failure]") {
    TempDir tmp("slurm");
    SlurmCluster::Options o;
    o.conf = {"NoSuchKeyword=1"}; // slurmctld and slurmd refuse a slurm.conf they cannot parse
    std::string message;
    try {
        SlurmCluster c(tmp.path, o);
    } catch (const std::runtime_error& e) {
        message = e.what();
    }
    INFO(message);
    CHECK(std::regex_search(message, std::regex("slurm(ctld|d-n[12]) exited at start")));
    CHECK(message.find("NoSuchKeyword") != std::string::npos); // the log's tail
    CHECK(SlurmCluster::processes_under(tmp.path).empty());    // munged stopped again
}

// Run by the [killed] case as a child of its own: a cluster with a running job in the folder
// named by DLSM_SLURM_TEST_DIR; writes "ready" there, then waits to be killed.
TEST_CASE("helper: a process that dies with its cluster up", "[.][killed-helper]") {
    const char* dir = std::getenv("DLSM_SLURM_TEST_DIR");
    REQUIRE(dir);
    SlurmCluster c(dir);
    const std::string id = submit(c, {"-D", dir, "--wrap", "sleep 300"});
    wait_state(c, id, {"RUNNING"}, 30s);
    std::ofstream(fs::path(dir) / "ready") << id;
    std::this_thread::sleep_for(120s); // SIGKILLed long before
}

TEST_CASE("a test process killed with its cluster up leaves no Slurm behind",
          "[teardown][killed]") {
    TempDir tmp("slurm");
    dlsm::SpawnOptions o;
    o.argv = {"/proc/self/exe", "[killed-helper]"};
    o.search_path = false;
    o.env_add = {"DLSM_SLURM_TEST_DIR=" + tmp.path.string()};
    o.out = dlsm::Stdio::file(tmp.path / "helper.out");
    o.err = dlsm::Stdio::as_stdout();
    const pid_t helper = dlsm::spawn(o).pid;
    const auto ready_by = Clock::now() + 40s;
    while (!fs::exists(tmp.path / "ready") && Clock::now() < ready_by)
        std::this_thread::sleep_for(20ms);
    INFO(slurp(tmp.path / "helper.out"));
    REQUIRE(fs::exists(tmp.path / "ready"));
    const auto before = SlurmCluster::processes_under(tmp.path);
    REQUIRE(before.size() >= 6); // munged, slurmctld, 2 slurmd, slurmstepd, the job's shell, …

    ::kill(helper, SIGKILL); // no destructor runs: the watchdog must clean up
    dlsm::wait_for(helper);
    const auto t0 = Clock::now();
    std::vector<pid_t> left;
    const auto end = Clock::now() + 40s;
    do {
        left = SlurmCluster::processes_under(tmp.path);
        if (!left.empty())
            std::this_thread::sleep_for(50ms);
    } while (!left.empty() && Clock::now() < end);
    WARN("the watchdog cleaned up in " << std::chrono::duration<double>(Clock::now() - t0).count()
                                       << " s");
    CHECK(left.empty());
    for (const pid_t p : before)
        CHECK(gone(p));
}

// Not a test: prints what the top comment of this file states (latencies, squeue's states and
// reasons, scancel --signal), for whoever writes or revises the backend.
//   test_slurm_fixture "[measure]"
TEST_CASE("measure: latencies, squeue lines, scancel --signal=TERM on a step", "[.][measure]") {
    TempDir tmp("slurm");
    SlurmCluster c(tmp.path);
    const std::string d = tmp.path.string();
    auto squeue = [&](const std::string& ids) {
        return c.run({"squeue", "-h", "-t", "all", "--me", "-j", ids, "-o", "%i|%T|%r|%N|%j"})
            .output;
    };
    for (int i = 0; i < 5; ++i) {
        const auto t0 = Clock::now();
        const std::string id = submit(c, {"-D", d, "--wrap", "true"});
        wait_state(c, id, {"RUNNING", "COMPLETED"}, 30s);
        const double run = std::chrono::duration<double>(Clock::now() - t0).count();
        wait_state(c, id, {"COMPLETED"}, 30s);
        WARN("job " << id << ": sbatch to RUNNING " << run << " s, to COMPLETED "
                    << std::chrono::duration<double>(Clock::now() - t0).count() << " s");
    }
    const std::string busy = submit(c, {"-D", d, "-N2", "-n4", "--wrap", "sleep 30"});
    wait_state(c, busy, {"RUNNING"}, 30s);
    const std::string res = submit(c, {"-D", d, "--wrap", "true"});
    const std::string prio = submit(c, {"-D", d, "--wrap", "true"});
    const std::string held = submit(c, {"-D", d, "-H", "--wrap", "true"});
    const std::string three = submit(c, {"-D", d, "-N3", "--wrap", "true"});
    const std::string many = submit(c, {"-D", d, "-n9", "--wrap", "true"});
    const std::string failed = submit(c, {"-D", d, "-p", "small", "--wrap", "exit 3"});
    // Until the scheduler has given every pending job its reason (none is "None" any more).
    const std::string all =
        busy + "," + res + "," + prio + "," + held + "," + three + "," + many + "," + failed;
    std::string lines;
    const auto reasons_by = Clock::now() + 30s;
    do {
        lines = squeue(all);
    } while (lines.find("PENDING|None|") != std::string::npos && Clock::now() < reasons_by);
    WARN("squeue:\n" << lines);
    WARN("unknown partition: "
         << c.run({"sbatch", "--parsable", "-p", "nosuch", "--wrap", "true"}).output);
    c.run({"scancel", busy, res, prio, three, many});
    wait_state(c, busy, {"CANCELLED"}, 30s);
    WARN("after scancel:\n" << squeue(busy + "," + three));

    const fs::path script = tmp.path / "term.sh";
    std::ofstream(script) << "#!/bin/sh\nsrun --mpi=pmix -N2 -n4 " << DLSM_MPI_PROBE_EXE
                          << " --wait-term 60\necho srun exit $?\n";
    fs::permissions(script, fs::perms(0755));
    const std::string term =
        submit(c, {"-D", d, "-N2", "-n4", "-o", d + "/term.out", script.string()});
    const auto up_by = Clock::now() + 30s;
    while (slurp(tmp.path / "term.out").find("rank 3 size") == std::string::npos &&
           Clock::now() < up_by)
        std::this_thread::sleep_for(20ms);
    const auto t0 = Clock::now();
    c.run({"scancel", "--signal=TERM", term});
    const auto f = wait_state(c, term, {"COMPLETED", "FAILED", "CANCELLED"}, 60s);
    WARN("scancel --signal=TERM: " << f.at("JobState") << " " << f.at("ExitCode") << " after "
                                   << std::chrono::duration<double>(Clock::now() - t0).count()
                                   << " s\n"
                                   << slurp(tmp.path / "term.out") << squeue(term));
    const auto t2 = Clock::now();
    const auto running_only = c.run({"scancel", "--state=RUNNING", "--signal=TERM", held});
    WARN("scancel --state=RUNNING --signal=TERM on a pending job: rc "
         << running_only.status << " after "
         << std::chrono::duration<double>(Clock::now() - t2).count()
         << " s: " << running_only.output << "; then " << squeue(held));
    const auto t1 = Clock::now();
    const auto pending_signal = c.run({"scancel", "--signal=TERM", held}, 120s);
    WARN("scancel --signal=TERM on a pending job: rc "
         << pending_signal.status << " after "
         << std::chrono::duration<double>(Clock::now() - t1).count()
         << " s: " << pending_signal.output);
}
