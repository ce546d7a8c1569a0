// The Slurm backend's CPU time per poll (bench/slurm/run.sh, bench/README.md): N attempt folders
// with a known Slurm id each and a fake squeue that prints N PENDING rows; the backend is driven
// as dlsmd drives it (tick, waitpid(-1) + reaped, observe of every followed attempt).
//
//   dlsm-slurm-poll-bench WORK_DIR [POLLS=30, at most 100] [N…=10 100 1000]
//
// Prints one line per N (after 3 unmeasured warm-up polls), all times CPU microseconds of this
// process (getrusage RUSAGE_SELF, user + system), per poll:
//   N=<n> polls=<p> first_observe_us=<µs for the first observe of all N: reads their files>
//     process_med= process_max= (tick() that takes in the finished squeue: read + parse + match)
//     observe_med= observe_max= (observe() of all N folders)
//     total_med= total_max=     (the two together, per poll)
//     spawn_med= spawn_max=     (tick() that starts squeue: fork + exec)
//     child_med= child_max=     (the fake squeue's own CPU: RUSAGE_CHILDREN once reaped)
// WORK_DIR must be empty or missing; it is left behind (run.sh removes it).
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>

#include <algorithm>
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include <spdlog/spdlog.h>

#include "dlsm/base/time.hpp"
#include "launcher.hpp"
#include "slurm_backend.hpp"

namespace fs = std::filesystem;
using namespace dlsm::server;

namespace {

std::int64_t cpu_us(int who) {
    rusage u{};
    ::getrusage(who, &u);
    return std::int64_t(u.ru_utime.tv_sec + u.ru_stime.tv_sec) * 1000000 + u.ru_utime.tv_usec +
           u.ru_stime.tv_usec;
}

[[noreturn]] void die(const std::string& what) {
    std::cerr << "dlsm-slurm-poll-bench: " << what << "\n";
    std::exit(1);
}

struct Stat {
    std::int64_t med, max;
};
Stat stat_of(std::vector<std::int64_t> v) {
    std::sort(v.begin(), v.end());
    return {v[v.size() / 2], v.back()};
}

std::string hex16(unsigned long long x) {
    char b[17];
    std::snprintf(b, sizeof b, "%016llx", x);
    return b;
}

void write_text(const fs::path& p, const std::string& text) {
    std::ofstream f(p, std::ios::binary | std::ios::trunc);
    f << text;
    if (!f.flush())
        die("cannot write " + p.string());
}

// Waits for one child of this process and hands it to the backend, which must own it. Adds the
// child's CPU time (µs) to `child_us`.
void reap_one(Backend& b, std::vector<std::int64_t>* child_us) {
    const std::int64_t c0 = cpu_us(RUSAGE_CHILDREN);
    int st = 0;
    pid_t pid;
    do
        pid = ::waitpid(-1, &st, 0);
    while (pid < 0 && errno == EINTR);
    if (pid < 0)
        die(std::string("waitpid: ") + std::strerror(errno) + " (no squeue was started)");
    if (child_us)
        child_us->push_back(cpu_us(RUSAGE_CHILDREN) - c0);
    if (!b.reaped(pid, st))
        die("a child the backend does not know: pid " + std::to_string(pid));
    if (!WIFEXITED(st) || WEXITSTATUS(st) != 0)
        die("the fake squeue failed (status " + std::to_string(st) + ")");
}

void run(const fs::path& work, int n, int polls) {
    const fs::path root = work / ("n" + std::to_string(n));
    fs::create_directories(root / "jobs");
    // N attempts as a daemon leaves them once sbatch answered: submit.json and slurm.json.
    std::vector<fs::path> dirs;
    std::string rows;
    for (int i = 0; i < n; ++i) {
        const std::string job = hex16(0x5eed000000000000ULL + unsigned(i));
        const std::string id = std::to_string(1000000 + i);
        const fs::path d = root / "jobs" / job / "attempts" / "1";
        fs::create_directories(d);
        write_text(d / "submit.json", "{\"job_name\":\"dlsm-" + job + "-1\",\"intent_ms\":0}\n");
        write_text(d / "slurm.json", "{\"job_id\":\"" + id + "\",\"submitted_ms\":0}\n");
        dirs.push_back(d);
        rows += id + "|PENDING|Priority|(null)|dlsm-" + job + "-1\n";
    }
    // A fake squeue: refuses any other command line, then prints the N rows.
    write_text(root / "squeue.rows", rows);
    const fs::path squeue = root / "squeue";
    write_text(squeue, std::string("#!/bin/sh\n[ \"$*\" = \"--noheader --me --states=all "
                                   "--format=") +
                           kSqueueFormat +
                           "\" ] || { echo \"unexpected arguments: $*\" >&2; exit 2; }\n"
                           "exec cat '" +
                           (root / "squeue.rows").string() + "'\n");
    fs::permissions(squeue, fs::perms::owner_all);

    SlurmConfig c;
    c.work_dir = root / "state";
    c.squeue = squeue.string();
    c.sbatch = c.scancel = c.sinfo = c.scontrol = "/bin/true";
    // One poll a second of the backend's clock: the bench hands tick() that clock advanced to
    // next_tick_ms() to start a poll, and the real time to take its answer in, so that the two
    // are separate turns as in dlsmd (the gain stays far below the 120 s after which the
    // backend forgets an attempt it was not asked about).
    c.poll_s = c.fast_poll_s = 1;
    auto b = make_slurm_backend(c);

    const std::int64_t f0 = cpu_us(RUSAGE_SELF);
    for (const auto& d : dirs)
        (void)b->observe(d);
    const std::int64_t first = cpu_us(RUSAGE_SELF) - f0;

    const int warmup = 3;
    std::vector<std::int64_t> process, observe, total, spawn, child;
    for (int k = 0; k < warmup + polls; ++k) {
        const bool measured = k >= warmup;
        const std::int64_t now = std::max(dlsm::unix_ms(), b->next_tick_ms());
        const std::int64_t s0 = cpu_us(RUSAGE_SELF);
        (void)b->tick(now);
        const std::int64_t s1 = cpu_us(RUSAGE_SELF);
        reap_one(*b, measured ? &child : nullptr);
        const std::int64_t t0 = cpu_us(RUSAGE_SELF);
        const bool changed = b->tick(dlsm::unix_ms());
        const std::int64_t t1 = cpu_us(RUSAGE_SELF);
        int pending = 0;
        for (const auto& d : dirs) {
            const Observation ob = b->observe(d);
            pending += ob.kind == Observation::Kind::Starting && ob.batch.state == "PENDING";
        }
        const std::int64_t t2 = cpu_us(RUSAGE_SELF);
        if (!changed)
            die("tick() did not take in the finished squeue");
        if (pending != n) {
            die("N=" + std::to_string(n) + ": " + std::to_string(pending) +
                " attempts observed as PENDING");
        }
        if (measured) {
            spawn.push_back(s1 - s0);
            process.push_back(t1 - t0);
            observe.push_back(t2 - t1);
            total.push_back(t2 - t0);
        }
    }
    const auto p = stat_of(process), o = stat_of(observe), t = stat_of(total), s = stat_of(spawn),
               ch = stat_of(child);
    std::cout << "N=" << n << " polls=" << polls << " first_observe_us=" << first
              << " process_med=" << p.med << " process_max=" << p.max << " observe_med=" << o.med
              << " observe_max=" << o.max << " total_med=" << t.med << " total_max=" << t.max
              << " spawn_med=" << s.med << " spawn_max=" << s.max << " child_med=" << ch.med
              << " child_max=" << ch.max << std::endl;
}

} // namespace

int main(int argc, char** argv) {
    if (argc < 2) {
        std::cerr << "usage: dlsm-slurm-poll-bench WORK_DIR [POLLS=30] [N…=10 100 1000]\n";
        return 2;
    }
    spdlog::set_level(spdlog::level::warn);
    const fs::path work = argv[1];
    const int polls = argc > 2 ? std::clamp(std::atoi(argv[2]), 1, 100) : 30;
    std::vector<int> counts;
    for (int i = 3; i < argc; ++i)
        counts.push_back(std::atoi(argv[i]));
    if (counts.empty())
        counts = {10, 100, 1000};
    for (int n : counts)
        run(work, n, polls);
    return 0;
}
