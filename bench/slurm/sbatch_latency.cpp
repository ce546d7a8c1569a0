// Submit-to-sbatch latency of the Slurm backend (bench/slurm/run.sh, bench/README.md): the wall
// time from launch() to the Slurm id being known (slurm.json written and observe() returning the
// batch id), one submission at a time, driven as dlsmd drives the backend (tick, waitpid(-1) +
// reaped, observe).
//
//   dlsm-slurm-sbatch-latency real|fake WORK_DIR [SUBMISSIONS=10]
//
// real: a throw-away Slurm cluster (tests/support/slurm_cluster.hpp: needs root, slurm-wlm and
//       munge) under WORK_DIR, the real sbatch, a batch script that runs srun /bin/true;
// fake: an sbatch that prints an id at once (`echo $$`): the backend's own overhead.
// Prints "mode=<m> submissions=<k> launch_med_us= launch_max_us= known_med_us= known_max_us="
// (launch: the launch() call alone; known: launch() called → id known). WORK_DIR must be empty
// or missing, the folders above it searchable by all (munged's rule); it is left behind (run.sh
// removes it).
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <spdlog/spdlog.h>

#include "dlsm/base/time.hpp"
#include "launcher.hpp"
#include "slurm_backend.hpp"
#include "slurm_cluster.hpp"

namespace fs = std::filesystem;
using namespace dlsm::server;
using Clock = std::chrono::steady_clock;

namespace {

[[noreturn]] void die(const std::string& what) {
    std::cerr << "dlsm-slurm-sbatch-latency: " << what << "\n";
    std::exit(1);
}

std::int64_t us_since(Clock::time_point t0) {
    return std::chrono::duration_cast<std::chrono::microseconds>(Clock::now() - t0).count();
}

// Reaps every child that has exited and hands it to the backend, which must own it (this
// process's other children, the fixture's daemons, never exit while it runs).
void reap_all(Backend& b) {
    for (;;) {
        int st = 0;
        const pid_t pid = ::waitpid(-1, &st, WNOHANG);
        if (pid <= 0)
            return;
        if (!b.reaped(pid, st))
            die("a child the backend does not know exited: pid " + std::to_string(pid));
    }
}

} // namespace

int run(int argc, char** argv) {
    if (argc < 3 || (std::string(argv[1]) != "real" && std::string(argv[1]) != "fake")) {
        std::cerr << "usage: dlsm-slurm-sbatch-latency real|fake WORK_DIR [SUBMISSIONS=10]\n";
        return 2;
    }
    spdlog::set_level(spdlog::level::warn);
    const bool real = std::string(argv[1]) == "real";
    const fs::path work = fs::absolute(argv[2]);
    const int count = argc > 3 ? std::clamp(std::atoi(argv[3]), 1, 1000) : 10;
    fs::create_directories(work);
    // munged demands that every folder above its socket be searchable by all.
    fs::permissions(work, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec |
                              fs::perms::others_read | fs::perms::others_exec);

    // SIGCHLD held pending: the loop sleeps in sigtimedwait until a child exits (spawned
    // children get an empty mask).
    sigset_t chld;
    sigemptyset(&chld);
    sigaddset(&chld, SIGCHLD);
    sigprocmask(SIG_BLOCK, &chld, nullptr);

    std::unique_ptr<dlsm::test::SlurmCluster> cluster;
    SlurmConfig c;
    c.work_dir = work / "state";
    c.poll_s = 15;
    c.fast_poll_s = 1;
    if (real) {
        cluster = std::make_unique<dlsm::test::SlurmCluster>(work / "slurm");
        for (const auto& e : cluster->env()) {
            const auto eq = e.find('=');
            ::setenv(e.substr(0, eq).c_str(), e.substr(eq + 1).c_str(), 1);
        }
    } else {
        const fs::path sbatch = work / "sbatch";
        std::ofstream(sbatch) << "#!/bin/sh\necho $$\n";
        fs::permissions(sbatch, fs::perms::owner_all);
        c.sbatch = sbatch.string();
        c.squeue = c.scancel = c.sinfo = c.scontrol = "/bin/true";
    }
    auto b = make_slurm_backend(c);

    std::vector<std::int64_t> launch_us, known_us;
    std::vector<std::string> ids;
    for (int i = 0; i < count; ++i) {
        char job[17];
        std::snprintf(job, sizeof job, "%016x", 0xbe00 + i);
        LaunchSpec s;
        s.job_id = job;
        s.attempt = 1;
        s.spec.ranks = 1;
        s.solver = s.argv = {"/bin/true"};
        s.attempt_dir = work / "jobs" / job / "attempts" / "1";
        s.work_dir = work / "jobs" / job;
        s.stdout_path = s.attempt_dir / "stdout.log";
        s.stderr_path = s.attempt_dir / "stderr.log";
        fs::create_directories(s.attempt_dir);

        const auto t0 = Clock::now();
        b->launch(s);
        launch_us.push_back(us_since(t0));
        std::string id;
        for (;;) {
            reap_all(*b);
            (void)b->tick(dlsm::unix_ms());
            const Observation ob = b->observe(s.attempt_dir);
            if (!ob.batch.id.empty() && fs::exists(s.attempt_dir / "slurm.json")) {
                id = ob.batch.id;
                break;
            }
            if (ob.kind == Observation::Kind::Exited)
                die(std::string(job) + ": " + ob.exit.message);
            if (us_since(t0) > 60000000)
                die(std::string(job) + ": no Slurm id after 60 s");
            const timespec wait{0, 100 * 1000 * 1000};
            if (::sigtimedwait(&chld, nullptr, &wait) < 0 && errno != EAGAIN && errno != EINTR)
                die(std::string("sigtimedwait: ") + std::strerror(errno));
        }
        known_us.push_back(us_since(t0));
        ids.push_back(id);
    }
    if (real) {
        // Slurm has every job under its id and name.
        const auto r = cluster->run({"squeue", "--noheader", "--states=all", "--format=%i|%j"});
        for (int i = 0; i < count; ++i) {
            char job[17];
            std::snprintf(job, sizeof job, "%016x", 0xbe00 + i);
            const std::string line = ids[i] + "|dlsm-" + job + "-1";
            if (r.output.find(line) == std::string::npos)
                die("squeue does not list " + line + ":\n" + r.output);
        }
    }
    auto med_max = [](std::vector<std::int64_t> v) {
        std::sort(v.begin(), v.end());
        return std::to_string(v[v.size() / 2]) + " " + std::to_string(v.back());
    };
    const std::string l = med_max(launch_us), k = med_max(known_us);
    std::cout << "mode=" << argv[1] << " submissions=" << count
              << " launch_med_us=" << l.substr(0, l.find(' '))
              << " launch_max_us=" << l.substr(l.find(' ') + 1)
              << " known_med_us=" << k.substr(0, k.find(' '))
              << " known_max_us=" << k.substr(k.find(' ') + 1) << std::endl;
    // Children still running (a poll) are left to the fixture's teardown or exit.
    return 0;
}

int main(int argc, char** argv) {
    try {
        return run(argc, argv);
    } catch (const std::exception& e) {
        die(e.what());
    }
}
