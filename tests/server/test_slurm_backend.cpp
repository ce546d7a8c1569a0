// The Slurm backend's pure parts (server/src/slurm_backend.hpp): squeue's output, Slurm's state
// words, the sbatch argv and the batch script. The backend against a real Slurm is tested in
// tests/slurm.
#include <catch2/catch.hpp>

#include <set>
#include <string>
#include <vector>

#include "../support/temp_dir.hpp"
#include "dlsm/base/process.hpp"
#include "job_store.hpp"
#include "slurm_backend.hpp"

using namespace dlsm::server;

namespace {

LaunchSpec sample_spec(const std::filesystem::path& root) {
    LaunchSpec s;
    s.job_id = "0123456789abcdef";
    s.attempt = 2;
    s.spec.ranks = 4;
    s.spec.threads = 2;
    s.solver = {"/opt/dlsm/bin/dlsm-solve",
                (root / "input").string(),
                "-o",
                (root / "results").string(),
                "--threads",
                "2",
                "-q"};
    s.attempt_dir = root / "attempts" / "2";
    s.work_dir = root;
    s.stdout_path = root / "logs" / "2.stdout";
    s.stderr_path = root / "logs" / "2.stderr";
    return s;
}

bool has(const std::vector<std::string>& v, const std::string& x) {
    return std::find(v.begin(), v.end(), x) != v.end();
}

} // namespace

TEST_CASE("squeue lines are parsed field by field; foreign lines are skipped", "[slurm]") {
    const auto rows = parse_squeue("12|PENDING|Resources||dlsm-aa-1\n"
                                   "13|RUNNING|None|n[1-2]|dlsm-bb-1\n"
                                   "garbage line\n"
                                   "x1|RUNNING|None|n1|other\n"
                                   "14|COMPLETED|None|n1|name|with|bars\n"
                                   "15||None|n1|empty-state\n");
    REQUIRE(rows.size() == 3);
    CHECK(rows[0].id == "12");
    CHECK(rows[0].state == "PENDING");
    CHECK(rows[0].reason == "Resources");
    CHECK(rows[0].nodes.empty());
    CHECK(rows[1].reason.empty()); // "None" is no reason
    CHECK(rows[1].nodes == "n[1-2]");
    CHECK(rows[2].name == "name|with|bars"); // the name is the last field: it may hold '|'
    CHECK(parse_squeue("").empty());
    // Fields are bounded as job.json's reader bounds them.
    const auto longs = parse_squeue("16|" + std::string(500, 'S') + "|" + std::string(900, 'r') +
                                    "|" + std::string(9000, 'n') + "|dlsm-x-1\n");
    REQUIRE(longs.size() == 1);
    CHECK(longs[0].state.size() == kMaxBatchState);
    CHECK(longs[0].reason.size() == kMaxBatchReason);
    CHECK(longs[0].nodes.size() == kMaxBatchNodes);
}

TEST_CASE("Slurm's state words map to waiting, running and ended", "[slurm]") {
    for (const char* s : {"PENDING", "REQUEUED", "SUSPENDED"})
        CHECK(batch_phase(s) == BatchPhase::Waiting);
    for (const char* s : {"CONFIGURING", "RUNNING", "COMPLETING"})
        CHECK(batch_phase(s) == BatchPhase::Running);
    for (const char* s : {"COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL", "PREEMPTED",
                          "OUT_OF_MEMORY", "BOOT_FAIL", "DEADLINE", "SOMETHING_NEW"})
        CHECK(batch_phase(s) == BatchPhase::Ended);
}

TEST_CASE("the sbatch argv carries the spec as separate options, never a shell string", "[slurm]") {
    TempDir tmp("slurm");
    SlurmConfig c;
    c.warn_s = 120;
    LaunchSpec s = sample_spec(tmp.path / "a%b");
    s.spec.scheduler.nodes = 2;
    s.spec.scheduler.time = "0:10:00";
    s.spec.scheduler.time_s = 600;
    s.spec.scheduler.partition = "debug";
    s.spec.scheduler.account = "rock";
    s.spec.scheduler.qos = "long";
    s.spec.scheduler.mem_per_cpu = "2G";
    s.spec.scheduler.options = {{"constraint", "ib&avx2"}, {"exclusive", ""}};
    const auto a = sbatch_argv(c, s, "/x/job.sbatch");
    CHECK(a.front() == "sbatch");
    CHECK(a.back() == "/x/job.sbatch");
    CHECK(has(a, "--parsable"));
    CHECK(has(a, "--job-name=dlsm-0123456789abcdef-2"));
    CHECK(has(a, "--ntasks=4"));
    CHECK(has(a, "--cpus-per-task=2"));
    CHECK(has(a, "--nodes=2"));
    CHECK(has(a, "--time=0:10:00"));
    CHECK(has(a, "--partition=debug"));
    CHECK(has(a, "--account=rock"));
    CHECK(has(a, "--qos=long"));
    CHECK(has(a, "--mem-per-cpu=2G"));
    CHECK(has(a, "--no-requeue"));
    CHECK(has(a, "--signal=TERM@120"));
    CHECK(has(a, "--constraint=ib&avx2"));
    CHECK(has(a, "--exclusive"));
    // sbatch expands %-patterns in file names: a literal % is doubled.
    CHECK(has(a, "--output=" + (tmp.path / "a%%b" / "logs" / "2.stdout").string()));

    // A limit shorter than twice the warning is warned at its half.
    s.spec.scheduler.time_s = 60;
    CHECK(has(sbatch_argv(c, s, "/x/job.sbatch"), "--signal=TERM@30"));
    // Without scheduler options: no --nodes, --time, --partition …
    LaunchSpec plain = sample_spec(tmp.path);
    const auto p = sbatch_argv(c, plain, "/x/job.sbatch");
    for (const auto& x : p) {
        CHECK(x.rfind("--nodes", 0) != 0);
        CHECK(x.rfind("--partition", 0) != 0);
        CHECK(x.rfind("--time", 0) != 0);
    }
}

TEST_CASE("an allow-list may not free the options dlsmd sets itself", "[slurm]") {
    CHECK_NOTHROW(check_allowed_options({"constraint", "gres", "exclusive"}));
    for (const char* bad : {"output", "chdir", "wrap", "job-name", "export", "signal", "time"})
        CHECK_THROWS_WITH(check_allowed_options({bad}), Catch::Contains(bad));
    CHECK_THROWS_WITH(check_allowed_options({"--gres"}), Catch::Contains("without"));
    // sbatch reads an abbreviation as the whole option: --out is --output.
    CHECK_THROWS_WITH(check_allowed_options({"out"}), Catch::Contains("--output"));
    CHECK_THROWS_WITH(check_allowed_options({"part"}), Catch::Contains("--partition"));
    CHECK_THROWS(check_allowed_options({"Gres"}));
    CHECK_THROWS(check_allowed_options({""}));
}

TEST_CASE("shell_quote survives bash for any bytes", "[slurm]") {
    for (const std::string& text :
         {std::string("plain"), std::string("it's"), std::string("$(touch /tmp/x) `id` ;|&"),
          std::string("'''"), std::string("new\nline"), std::string(" lead and trail "),
          std::string("")}) {
        dlsm::SpawnOptions o;
        o.argv = {"/bin/bash", "-c", "printf %s " + shell_quote(text)};
        o.out = dlsm::Stdio::pipe();
        const auto r = dlsm::run_captured(o);
        REQUIRE(r.exit_status() == 0);
        // run_captured trims trailing newlines and spaces.
        std::string want = text;
        while (!want.empty() && (want.back() == '\n' || want.back() == ' '))
            want.pop_back();
        CHECK(r.output == want);
    }
}

TEST_CASE("the batch script runs srun --mpi=pmix with the solver and records srun's status",
          "[slurm]") {
    TempDir tmp("slurm");
    SlurmConfig c;
    c.srun = "/usr/bin/srun";
    c.srun_args = {"--cpu-bind=cores"};
    LaunchSpec s = sample_spec(tmp.path);
    s.env = {"OMP_NUM_THREADS=2", "DLSM_X=a b'c"};
    const std::string text = batch_script(c, s);
    CHECK(text.rfind("#!/bin/bash\n", 0) == 0);
    CHECK(text.find("'/usr/bin/srun' --mpi=pmix --kill-on-bad-exit=1 '--cpu-bind=cores' "
                    "'/opt/dlsm/bin/dlsm-solve'") != std::string::npos);
    CHECK(text.find("export OMP_NUM_THREADS=2\n") != std::string::npos);
    CHECK(text.find("export DLSM_X='a b'\\''c'\n") != std::string::npos);
    CHECK(text.find("exit $rc\n") != std::string::npos);
    // bash can parse it.
    dlsm::SpawnOptions o;
    o.argv = {"/bin/bash", "-n", "-c", text};
    o.out = dlsm::Stdio::pipe();
    o.err = dlsm::Stdio::as_stdout();
    const auto r = dlsm::run_captured(o);
    INFO(r.output);
    CHECK(r.exit_status() == 0);
}
