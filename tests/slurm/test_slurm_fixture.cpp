// Smoke tests of the Slurm fixture (tests/support/slurm_cluster.hpp): a real slurmctld and two
// slurmd on this machine. Each case is its own ctest test (slurm.fixture.<tag>) with its own
// cluster, folder and ports. They wait on what Slurm reports, with deadlines, never on sleeps.
//
// Measured on the 2-core Debian 12 test machine (Slurm 22.05.8), for the backend's author:
// - bring-up to both nodes idle ~1.3 s; sbatch to RUNNING 0.15–1.1 s (the once-a-second main
//   scheduler; batch_sched_delay=0 helps only the first job); a 2-node srun job ~2 s in all.
// - `squeue -h -t all --me -o '%i|%T|%r|%N|%j'` prints e.g.
//     18|PENDING|Resources||wrap          (nodes busy)     19|PENDING|Priority||wrap
//     20|PENDING|JobHeldUser||wrap        (sbatch -H)      13|PENDING|PartitionNodeLimit||wrap
//     17|RUNNING|None|n[1-2]|wrap         1|FAILED|NonZeroExitCode|n1|wrap
//     12|COMPLETED|None|n[1-2]|job.sh     17|CANCELLED|None|n[1-2]|wrap  26|TIMEOUT|TimeLimit|n1|w
//   `-j a,b` with unknown ids leaves them out (rc 0); `-j x` of one unknown id is rc 1.
// - `--nodes=3` (only 2 exist) is accepted (rc 0, EnforcePartLimits is off) and pends with
//   reason PartitionNodeLimit; `-n 9` (more CPUs than exist) pends with PartitionConfig; an
//   unknown partition is refused at sbatch (rc 1, "Invalid partition name specified").
// - `scancel --signal=TERM JOB` reaches the srun steps' ranks only (not the batch shell); srun
//   returns the ranks' exit code, the job ends FAILED 42:0 when they exit 42 (the step's log says
//   "STEP … CANCELLED" all the same). `--full` also signals the batch shell, and srun then kills
//   its ranks (SIGKILL). On a pending job `--signal` fails, rc 228 ("can not be altered now").
//   A plain scancel: CANCELLED, ExitCode 0:15.
// - `--time` is whole minutes: `--time=0:05` becomes TimeLimit=00:01:00. `--signal=TERM@40`
//   signals the steps only (B: for the batch shell), on time (±1 s).
// - While slurmctld is down every client command takes ~9 s to fail (rc 1, "Unable to contact
//   slurm controller"); stopping it takes ~1.5 s, restarting 0.2–1 s, then the nodes are "unk"
//   for a moment while jobs run on.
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
