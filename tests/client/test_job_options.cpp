// The scheduler options of `dlsm submit` (client/src/job_scheduler.hpp, issue 22): each one
// checked with the protocol's form checks, refusals naming the option and the value, and before
// the client talks to any daemon; `dlsm run` refuses them; the descriptions `status`, `submit`
// and `server status` print.
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "../support/temp_dir.hpp"
#include "cli_support.hpp"
#include "commands.hpp"
#include "job_scheduler.hpp"

using namespace dlsm;
using namespace dlsm::client;
using Catch::Matchers::Contains;
using nlohmann::json;

namespace {

struct CliResult {
    int status = 0;
    std::string err;
};

// Runs `dlsm ARGS` in this process with the job and run commands, capturing std::cerr.
CliResult run_cli(const std::vector<std::string>& args) {
    CLI::App app;
    configure_app(app);
    add_job_commands(app);
    add_run_command(app);
    std::vector<const char*> argv{"dlsm"};
    for (const auto& a : args)
        argv.push_back(a.c_str());
    std::ostringstream err;
    std::streambuf* old = std::cerr.rdbuf(err.rdbuf());
    const int status = run_app(app, static_cast<int>(argv.size()), argv.data());
    std::cerr.rdbuf(old);
    return {status, err.str()};
}

std::string usage_error_of(const SchedulerOptions& o, int ranks) {
    try {
        scheduler_spec_of(o, ranks);
    } catch (const UsageError& e) {
        return e.what();
    }
    FAIL("accepted");
    return {};
}

} // namespace

TEST_CASE("scheduler options become the spec's scheduler fields", "[client][scheduler]") {
    SchedulerOptions o;
    CHECK_FALSE(o.any());
    CHECK(scheduler_spec_of(o, 4).empty());
    o.nodes = 2;
    o.time = "1-00:30";
    o.partition = "debug";
    o.account = "proj-1";
    o.qos = "normal";
    o.mem_per_cpu = "2G";
    o.continues = 3;
    o.sbatch = {"exclusive", "constraint=ib&avx2", "comment-x=a=b", "gres="};
    CHECK(o.any());
    const protocol::SchedulerSpec s = scheduler_spec_of(o, 4);
    CHECK(s.nodes == 2);
    CHECK(s.time == "1-00:30");
    CHECK(s.time_s == 86400 + 1800);
    CHECK(s.partition == "debug");
    CHECK(s.account == "proj-1");
    CHECK(s.qos == "normal");
    CHECK(s.mem_per_cpu == "2G");
    CHECK(s.continues == 3);
    CHECK(s.options ==
          std::map<std::string, std::string>{
              {"exclusive", ""}, {"constraint", "ib&avx2"}, {"comment-x", "a=b"}, {"gres", ""}});
}

TEST_CASE("scheduler options: a refusal names the option and quotes the value",
          "[client][scheduler]") {
    auto with = [](auto set) {
        SchedulerOptions o;
        set(o);
        return o;
    };
    CHECK_THAT(usage_error_of(with([](auto& o) { o.nodes = 5; }), 4),
               Contains("--nodes 5: more nodes than --ranks 4"));
    CHECK_THAT(usage_error_of(with([](auto& o) { o.nodes = -1; }), 4), Contains("--nodes -1"));
    CHECK_THAT(usage_error_of(with([](auto& o) { o.time = "1:61"; }), 4),
               Contains("--time: \"1:61\"") && Contains("seconds 61"));
    CHECK_THAT(usage_error_of(with([](auto& o) { o.time = "soon"; }), 4),
               Contains("--time: \"soon\" is not a wall time"));
    CHECK_THAT(usage_error_of(with([](auto& o) { o.partition = "-x"; }), 4),
               Contains("--partition: \"-x\""));
    CHECK_THAT(usage_error_of(with([](auto& o) { o.account = "a b"; }), 4),
               Contains("--account: \"a b\""));
    CHECK_THAT(usage_error_of(with([](auto& o) { o.qos = "q;id"; }), 4),
               Contains("--qos: \"q;id\""));
    CHECK_THAT(usage_error_of(with([](auto& o) { o.mem_per_cpu = "4GB"; }), 4),
               Contains("--mem-per-cpu: \"4GB\" is not a memory size"));
    CHECK_THAT(usage_error_of(with([](auto& o) { o.continues = 101; }), 4),
               Contains("--continue 101"));
    CHECK_THAT(usage_error_of(with([](auto& o) { o.sbatch = {"--exclusive"}; }), 4),
               Contains("--sbatch: \"--exclusive\"") && Contains("without the leading"));
    CHECK_THAT(usage_error_of(with([](auto& o) { o.sbatch = {"=x"}; }), 4),
               Contains("--sbatch: \"\""));
    CHECK_THAT(usage_error_of(with([](auto& o) { o.sbatch = {"time=1:00"}; }), 4),
               Contains("--sbatch: \"time\"") && Contains("--time"));
    CHECK_THAT(usage_error_of(with([](auto& o) { o.sbatch = {"constraint=a\tb"}; }), 4),
               Contains("--sbatch constraint: \"a\\x09b\""));
    CHECK_THAT(usage_error_of(with([](auto& o) {
                                  o.sbatch = {"gres=gpu:1", "gres=gpu:2"};
                              }),
                              4),
               Contains("--sbatch gres: given twice"));
    CHECK_THAT(usage_error_of(with([](auto& o) { o.time = std::string(100000, '9'); }), 4),
               Contains("--time: \"999") && Contains("…"));
    CHECK(usage_error_of(with([](auto& o) { o.time = std::string(100000, '9'); }), 4).size() < 400);
}

TEST_CASE("dlsm submit checks the scheduler options before it contacts a daemon; dlsm run "
          "refuses them",
          "[client][scheduler][cli]") {
    TempDir tmp("joboptions");
    const std::string model = tmp.path.string(); // never read: the options are checked first
    // A server that cannot be reached (and is not started): a check after contacting it would
    // fail with exit 1, "unreachable", instead.
    const std::vector<std::string> server{"--server", "ipc://" + (tmp.path / "none").string(),
                                          "--no-start"};
    auto submit = [&](std::vector<std::string> extra) {
        std::vector<std::string> args{"submit", model, "--ranks", "4"};
        args.insert(args.end(), extra.begin(), extra.end());
        args.insert(args.end(), server.begin(), server.end());
        return run_cli(args);
    };
    struct Case {
        std::vector<std::string> args;
        std::string message;
    };
    const std::vector<Case> cases{
        {{"--time", "25:99"}, "--time: \"25:99\""},
        {{"--nodes", "8"}, "--nodes 8: more nodes than --ranks 4"},
        {{"--nodes", "0"}, "--nodes"},
        {{"--partition", "de bug"}, "--partition: \"de bug\""},
        {{"--account", "-a"}, "--account: \"-a\""},
        {{"--qos", "a/b"}, "--qos: \"a/b\""},
        {{"--mem-per-cpu", "lots"}, "--mem-per-cpu: \"lots\""},
        {{"--continue", "-1"}, "--continue"},
        {{"--sbatch", "exclusive", "--sbatch", "ntasks=9"}, "--sbatch: \"ntasks\""},
    };
    for (const auto& c : cases) {
        INFO(c.args[0] << " " << c.args[1]);
        const CliResult r = submit(c.args);
        CHECK(r.status == kExitBadInput);
        CHECK_THAT(r.err, Contains(c.message));
        CHECK_THAT(r.err, !Contains("dlsmd"));
    }
    // Every option is known to `submit` and each --sbatch takes one value: the model folder
    // after the options is not swallowed (the run gets as far as the model, which is missing).
    const CliResult ok =
        run_cli({"submit",     "--ranks", "4",           "--nodes",       "2",
                 "--time",     "30",      "--partition", "debug",         "--account",
                 "a",          "--qos",   "q",           "--mem-per-cpu", "1G",
                 "--continue", "2",       "--sbatch",    "exclusive",     "--sbatch",
                 "gres=gpu:1", model,     "--server",    server[1],       "--no-start"});
    CHECK(ok.status == kExitFailure);
    CHECK_THAT(ok.err, Contains("cannot open model file") && Contains("model.json"));

    for (const char* option : {"--nodes", "--time", "--partition", "--account", "--qos",
                               "--mem-per-cpu", "--continue", "--sbatch"}) {
        INFO(option);
        const CliResult r = run_cli({"run", model, "--ranks", "2", option, "1"});
        CHECK(r.status == kExitBadInput);
        CHECK_THAT(r.err, Contains(std::string(option) + " is an option of `dlsm submit`") &&
                              Contains("--backend slurm"));
    }
}

TEST_CASE("scheduler requests, batch jobs and backends are described in one line each",
          "[client][scheduler]") {
    CHECK(describe_scheduler(json{{"ranks", 2}, {"threads", 1}}).empty());
    CHECK(describe_scheduler(json()).empty());
    CHECK(describe_scheduler(json::parse(R"({"ranks":4,"threads":1,"nodes":2,"partition":"debug",
        "time":"30","continue":2})")) == "2 nodes, partition debug, time 0:30:00, continue 2");
    CHECK(describe_scheduler(json::parse(R"({"ranks":4,"threads":1,"nodes":1,"account":"a",
        "qos":"q","time":"1-0","mem_per_cpu":"2G","continue":0,
        "sbatch":{"exclusive":"","gres":"gpu:1"}})")) ==
          "1 node, account a, qos q, time 1-00:00:00, mem-per-cpu 2G, sbatch --exclusive "
          "--gres=gpu:1");

    CHECK(describe_batch(json(), "running").empty());
    CHECK(describe_batch(json::object(), "running").empty());
    CHECK(describe_batch(json{{"id", "124"}, {"state", "RUNNING"}, {"nodes", "n[1-2]"}},
                         "running") == ", Slurm job 124 on n[1-2]");
    CHECK(describe_batch(json{{"id", "123"}, {"state", "PENDING"}, {"reason", "Resources"}},
                         "starting") == ", Slurm job 123 PENDING (Resources)");
    CHECK(describe_batch(json{{"id", "125"}, {"state", "TIMEOUT"}, {"reason", "None"}}, "failed") ==
          ", Slurm job 125 TIMEOUT");
    CHECK(describe_batch(json{{"state", "PENDING"}}, "starting") == ", Slurm job PENDING");

    CHECK(describe_backend(json{{"version", "1"}}).empty()); // an older daemon
    CHECK(describe_backend(json{{"backend", "local-mpirun"}}) == "backend: local-mpirun\n");
    CHECK(describe_backend(json::parse(R"({"backend":"slurm","scheduler":{"cluster":"c",
        "partitions":[{"name":"debug","default":true,"state":"up","nodes":2},
                      {"name":"big","state":"down","nodes":1}]}})")) ==
          "backend: slurm (cluster c)\npartitions: debug (default, up, 2 nodes), big (down, 1 "
          "node)\n");
}
