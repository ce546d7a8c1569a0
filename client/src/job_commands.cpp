// Job commands on a daemon: `dlsm submit`, `list`, `status`, `logs`, `cancel`, `restart`,
// `close` (docs/PROTOCOL.md). Every read command has --json; every mutating one sends an
// idempotency key and retries with the same key after a lost connection, so it acts once.
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <iostream>
#include <map>
#include <thread>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "cli_support.hpp"
#include "commands.hpp"
#include "dlsm/base/hash.hpp"
#include "dlsm/model/model_data.hpp"
#include "dlsm/protocol/protocol_job.hpp"
#include "job_connection.hpp"
#include "job_scheduler.hpp"
#include "job_util.hpp"

namespace dlsm::client {

namespace fs = std::filesystem;
using nlohmann::json;
using protocol::Type;

// ---------------------------------------------------------------------------------------------
// submit

namespace {

struct SubmitArgs {
    fs::path model;
    int ranks = 1;
    int threads = 1;
    std::string decomp;
    std::string name;
    SchedulerOptions scheduler;
    bool json = false;
    ServerOptions server;
};

protocol::JobSpec spec_of(int ranks, int threads, const std::string& decomp) {
    protocol::JobSpec s;
    s.ranks = ranks;
    s.threads = threads;
    if (!decomp.empty()) {
        std::array<int, 3> d{};
        char x1 = 0, x2 = 0;
        std::istringstream in(decomp);
        if (!(in >> d[0] >> x1 >> d[1] >> x2 >> d[2]) || x1 != 'x' || x2 != 'x' || !in.eof() ||
            d[0] < 1 || d[1] < 1 || d[2] < 1) {
            throw UsageError("--decomp \"" + decomp + "\" is not a process grid like 2x2x1");
        }
        if (d[0] * d[1] * d[2] != ranks) {
            throw UsageError("--decomp " + decomp + " has " + std::to_string(d[0] * d[1] * d[2]) +
                             " subdomains but --ranks is " + std::to_string(ranks));
        }
        s.decomposition = d;
    }
    return s;
}

void run_submit(const SubmitArgs& a) {
    // 1. The options and the same validator as the solver's, before anything leaves this
    // machine.
    protocol::JobSpec spec = spec_of(a.ranks, a.threads, a.decomp);
    spec.scheduler = scheduler_spec_of(a.scheduler, a.ranks);
    Model model;
    try {
        model = load_model(a.model);
    } catch (const Error& e) {
        const std::string what = e.what();
        throw Error(e.code(),
                    what.starts_with(a.model.string()) ? what : a.model.string() + ": " + what);
    }
    protocol::SubmitRequest q;
    q.name = a.name.empty() ? model.config.name : a.name;
    q.spec = spec;
    std::map<std::string, fs::path> local;
    for (const char* f : {kModelJson, kParticlesH5}) {
        const fs::path p = a.model / f;
        protocol::FileEntry e;
        e.path = f;
        e.size = std::int64_t(fs::file_size(p));
        e.sha256 = sha256_file(p);
        q.files.push_back(e);
        local[f] = p;
    }
    std::int64_t total = 0;
    for (const auto& f : q.files)
        total += f.size;

    // 2. Submit (the job exists on the daemon from its reply on), then serve its chunk requests.
    Connection conn(a.server);
    const json pong = conn.connect();
    // A daemon that runs jobs with its own mpirun has no scheduler to give them to (the daemon
    // refuses them too; this says so before the upload).
    if (!spec.scheduler.empty() && pong.value("backend", std::string()) == "local-mpirun") {
        throw UsageError("dlsmd at " + conn.endpoint() +
                         " runs jobs with mpirun on its own machine (backend local-mpirun): "
                         "--nodes, --time, --partition, --account, --qos, --mem-per-cpu, "
                         "--continue and --sbatch need a daemon started with --backend slurm");
    }
    q.client = conn.client_id();
    q.key = Connection::new_key();
    const json header = protocol::to_json(q);
    LocalFiles files(local);
    const bool tty = !a.json && isatty(STDERR_FILENO);
    std::string job, state;
    bool done = false;
    std::int64_t sent = 0;
    auto handle = [&](protocol::Message& m) {
        if (m.header.value("job", std::string()) != job && !job.empty())
            return;
        if (m.type == Type::UploadGet) {
            const std::string path = m.header.value("path", std::string());
            const std::int64_t offset = m.header.value("offset", std::int64_t(0));
            const std::int64_t length = m.header.value("length", std::int64_t(0));
            std::string bytes;
            if (!files.read(path, offset, length, bytes))
                return; // not a file we announced
            conn.send(Type::UploadChunk, {{"job", job}, {"path", path}, {"offset", offset}},
                      {std::move(bytes)});
            sent += length;
            if (tty)
                std::fprintf(stderr, "\ruploading %s / %s", human_bytes(sent).c_str(),
                             human_bytes(total).c_str());
        } else if (m.type == Type::UploadDone) {
            state = m.header.value("state", std::string("queued"));
            done = true;
        } else if (m.type == Type::Error) {
            if (tty)
                std::fprintf(stderr, "\n");
            throw_remote(m);
        }
    };
    conn.on_push = handle;
    Backoff backoff;
    for (int attempt = 0; !done; ++attempt) {
        try {
            const auto reply = conn.call(Type::Submit, header, Ms(15000));
            job = reply.header.value("job", std::string());
            state = reply.header.value("state", std::string());
            if (state == "rejected" || state == "cancelled") {
                throw UsageError("job " + job + " was " + state + ": " +
                                 reply.header.value("message", std::string()));
            }
            if (state != "uploading")
                break; // a retried submit of a job past its upload
            // Serve chunk requests until the daemon says the upload is complete and valid.
            while (!done) {
                auto m = conn.receive(Ms(20000));
                if (!m)
                    throw Unreachable("the upload stalled");
                handle(*m);
            }
        } catch (const Unreachable& e) {
            if (attempt >= 8)
                throw;
            if (tty)
                std::fprintf(stderr, "\n");
            std::fprintf(stderr, "dlsm: %s; retrying the submit (same key: no second job)\n",
                         e.what());
            backoff.wait();
            try {
                conn.reconnect();
            } catch (const Unreachable&) {
            }
        }
    }
    if (tty)
        std::fprintf(stderr, "\n");
    if (a.json) {
        std::cout << json{{"job", job},
                          {"state", state},
                          {"name", q.name},
                          {"endpoint", conn.endpoint()}}
                         .dump(2)
                  << std::endl;
        return;
    }
    std::cout << job << std::endl;
    const std::string slurm = describe_scheduler(protocol::to_json(q.spec));
    std::cerr << fmt::format(
        "dlsm: job {} ({}) {}: {} ranks x {} threads{}; follow it with `dlsm watch {}`\n", job,
        q.name, state, q.spec.ranks, q.spec.threads, slurm.empty() ? "" : "; slurm: " + slurm, job);
}

// ---------------------------------------------------------------------------------------------
// list, status

struct ReadArgs {
    std::string job;
    bool json = false;
    ServerOptions server;
};

void run_list(const ReadArgs& a) {
    Connection conn(a.server);
    conn.connect();
    json jobs = json::array();
    std::string after;
    while (true) {
        const auto r = conn.call(Type::List, {{"after", after}});
        for (const auto& j : r.header.value("jobs", json::array()))
            jobs.push_back(j);
        if (!r.header.value("more", false) || jobs.empty())
            break;
        after = jobs.back().value("id", std::string());
    }
    std::vector<json> sorted(jobs.begin(), jobs.end());
    std::sort(sorted.begin(), sorted.end(), [](const json& x, const json& y) {
        return x.value("created", std::string()) < y.value("created", std::string());
    });
    if (a.json) {
        std::cout << json(sorted).dump(2) << std::endl;
        return;
    }
    if (sorted.empty()) {
        std::cout << "no jobs\n";
        return;
    }
    std::cout << fmt::format("{:<12}  {:<20}  {:<10}  {:>3}  {:>6}  {:>7}  {}\n", "JOB", "NAME",
                             "STATE", "ATT", "DONE", "CORES", "CREATED");
    for (const auto& j : sorted) {
        const auto& p = j["progress"];
        const std::string done = p.is_object() && p.contains("fraction")
                                     ? fmt::format("{:.1f}%", 100 * p["fraction"].get<double>())
                                     : "-";
        std::cout << fmt::format(
            "{:<12}  {:<20}  {:<10}  {:>3}  {:>6}  {:>7}  {}\n", j.value("id", ""),
            j.value("name", "").substr(0, 20), j.value("state", ""), j.value("attempt", 0), done,
            fmt::format("{}x{}", j["spec"].value("ranks", 0), j["spec"].value("threads", 0)),
            j.value("created", ""));
    }
}

void run_status(const ReadArgs& a) {
    Connection conn(a.server);
    conn.connect();
    const auto r = conn.call(Type::Status, {{"job", a.job}});
    const json& j = r.header["job"];
    if (a.json) {
        std::cout << j.dump(2) << std::endl;
        return;
    }
    std::cout << fmt::format("job {} ({})\n  state:    {} (attempt {})\n", j.value("id", ""),
                             j.value("name", ""), j.value("state", ""), j.value("attempt", 0));
    if (!j.value("message", std::string()).empty())
        std::cout << "  message:  " << j.value("message", "") << "\n";
    std::cout << fmt::format("  owner:    {}\n  spec:     {} ranks x {} threads\n  created:  {}\n",
                             j.value("owner", ""), j["spec"].value("ranks", 0),
                             j["spec"].value("threads", 0), j.value("created", ""));
    if (!j.value("backend", std::string()).empty())
        std::cout << "  backend:  " << j.value("backend", "") << "\n";
    if (const std::string slurm = describe_scheduler(j["spec"]); !slurm.empty())
        std::cout << "  slurm:    " << slurm << "\n";
    if (!j.value("finished", std::string()).empty())
        std::cout << "  finished: " << j.value("finished", "") << "\n";
    if (j["progress"].is_object())
        std::cout << "  progress: " << ProgressView::format(j["progress"], false) << "\n";
    std::cout << fmt::format("  results:  {} files, {}\n", j["results"].value("files", 0),
                             human_bytes(j["results"].value("bytes", std::int64_t(0))));
    for (const auto& t : j.value("attempts", json::array())) {
        std::string end;
        if (t["exit_code"].is_number())
            end = fmt::format(", exit {}", t["exit_code"].get<int>());
        if (t["signal"].is_number())
            end = fmt::format(", signal {}", t["signal"].get<int>());
        const std::string state = t.value("state", "");
        std::cout << fmt::format(
            "  attempt {}: {}{}{}{}{}\n", t.value("n", 0), state,
            t.value("restart", false) ? " (restart)" : "",
            describe_batch(t.contains("batch") ? t["batch"] : json(), state), end,
            t.value("started", std::string()).empty() ? "" : ", started " + t.value("started", ""));
    }
}

// ---------------------------------------------------------------------------------------------
// cancel, restart, close

struct MutateArgs {
    std::string job;
    bool json = false;
    ServerOptions server;
};

void run_mutation(const MutateArgs& a, Type op) {
    Connection conn(a.server);
    conn.connect();
    const std::string key = Connection::new_key();
    Backoff backoff;
    json reply;
    for (int attempt = 0;; ++attempt) {
        try {
            reply =
                conn.call(op, {{"client", conn.client_id()}, {"key", key}, {"job", a.job}}).header;
            break;
        } catch (const Unreachable&) {
            if (attempt >= 6)
                throw;
            backoff.wait();
            try {
                conn.reconnect();
            } catch (const Unreachable&) {
            }
        }
    }
    if (a.json) {
        reply.erase("req");
        std::cout << reply.dump(2) << std::endl;
        return;
    }
    if (op == Type::Restart) {
        std::cout << fmt::format("job {}: attempt {} queued, from step {}\n", a.job,
                                 reply.value("attempt", 0),
                                 reply.value("from_step", std::int64_t(0)));
    } else {
        std::cout << fmt::format("job {}: {}\n", a.job, reply.value("state", ""));
    }
}

// ---------------------------------------------------------------------------------------------
// logs

struct LogsArgs {
    std::string job;
    bool follow = false;
    bool json = false;
    std::string stream = "both";
    int attempt = 0;
    ServerOptions server;
};

void run_logs(const LogsArgs& a) {
    Connection conn(a.server);
    conn.connect();
    std::vector<std::string> streams;
    if (a.stream != "stderr")
        streams.push_back("stdout");
    if (a.stream != "stdout")
        streams.push_back("stderr");
    std::map<std::string, std::int64_t> offset;
    std::map<std::string, std::string> text;
    std::int64_t after = 0;
    int attempt = a.attempt;
    Backoff backoff;
    while (true) {
        try {
            bool running = false;
            std::string state;
            for (const auto& s : streams) {
                while (true) {
                    json h{{"job", a.job}, {"stream", s}, {"offset", offset[s]}};
                    if (attempt > 0)
                        h["attempt"] = attempt;
                    const auto r = conn.call(Type::LogRead, h);
                    attempt = r.header.value("attempt", attempt);
                    running = r.header.value("running", false);
                    state = r.header.value("state", std::string());
                    const std::string& data = r.payload.empty() ? std::string() : r.payload[0];
                    if (data.empty())
                        break;
                    offset[s] += std::int64_t(data.size());
                    if (a.json && !a.follow) {
                        text[s] += data;
                    } else if (a.json) {
                        std::cout << json{{"stream", s}, {"text", data}}.dump() << std::endl;
                    } else {
                        (s == "stderr" ? std::cerr : std::cout) << data << std::flush;
                    }
                }
            }
            if (!a.follow || !running) {
                if (a.json && !a.follow) {
                    json out{{"job", a.job}, {"attempt", attempt}, {"state", state}};
                    for (const auto& s : streams)
                        out[s] = text[s];
                    std::cout << out.dump(2) << std::endl;
                }
                return;
            }
            // Wait for something to happen to the job (a log line, a state change).
            const auto r = conn.call(
                Type::Events, {{"job", a.job}, {"after", after}, {"max", 1000}, {"wait_ms", 10000}},
                Ms(20000));
            after = r.header.value("last", after);
            backoff.reset();
        } catch (const Unreachable&) {
            backoff.wait();
            try {
                conn.reconnect();
            } catch (const Unreachable&) {
            }
        }
    }
}

void add_read_options(CLI::App* cmd, ReadArgs& a, bool job) {
    if (job)
        cmd->add_option("JOB", a.job, "job id")->required()->check(job_id_check());
    cmd->add_flag("--json", a.json, "print JSON");
    add_server_options(*cmd, a.server);
}

} // namespace

void add_job_commands(CLI::App& app) {
    {
        auto a = std::make_shared<SubmitArgs>();
        auto* cmd = app.add_subcommand(
            "submit",
            "validate a model locally, upload it to dlsmd and queue it; prints the job id");
        cmd->add_option("MODEL_DIR", a->model, "model folder (model.json + particles.h5)")
            ->required()
            ->check(CLI::ExistingDirectory);
        cmd->add_option("--ranks", a->ranks, "MPI ranks")
            ->check(CLI::Range(1, protocol::kMaxRanks));
        cmd->add_option("--threads", a->threads, "OpenMP threads per rank")
            ->check(CLI::Range(1, protocol::kMaxThreads));
        cmd->add_option("--decomp", a->decomp,
                        "process grid AxBxC (product = ranks; default: the solver's choice)");
        cmd->add_option("--name", a->name, "job name (default: the model's name)");
        cmd->add_flag("--json", a->json, "print {job, state, name, endpoint} as JSON");
        add_scheduler_options(*cmd, a->scheduler);
        add_server_options(*cmd, a->server);
        cmd->callback([a] { run_submit(*a); });
    }
    {
        auto a = std::make_shared<ReadArgs>();
        auto* cmd = app.add_subcommand("list", "list your jobs on the daemon");
        add_read_options(cmd, *a, false);
        cmd->callback([a] { run_list(*a); });
    }
    {
        auto a = std::make_shared<ReadArgs>();
        auto* cmd = app.add_subcommand("status", "show a job: state, attempts, progress, results");
        add_read_options(cmd, *a, true);
        cmd->callback([a] { run_status(*a); });
    }
    {
        auto a = std::make_shared<LogsArgs>();
        auto* cmd =
            app.add_subcommand("logs", "print a job's solver output (mpirun stdout and stderr)");
        cmd->add_option("JOB", a->job, "job id")->required()->check(job_id_check());
        cmd->add_flag("-f,--follow", a->follow, "keep printing until the attempt ends");
        cmd->add_option("--stream", a->stream, "stdout, stderr or both")
            ->check(CLI::IsMember({"stdout", "stderr", "both"}));
        cmd->add_option("--attempt", a->attempt, "attempt number (default: the current one)")
            ->check(CLI::Range(1, 1 << 20));
        cmd->add_flag("--json", a->json,
                      "print JSON ({stdout, stderr}; with -f one object per piece)");
        add_server_options(*cmd, a->server);
        cmd->callback([a] { run_logs(*a); });
    }
    const std::pair<const char*, const char*> mutations[] = {
        {"cancel",
         "stop a job: SIGTERM to mpirun and every rank (checkpoint), SIGKILL after the grace time"},
        {"restart",
         "run a failed or cancelled job again as a new attempt, from its last checkpoint"},
        {"close", "delete a finished job and all its files on the daemon"},
    };
    for (const auto& [name, help] : mutations) {
        auto a = std::make_shared<MutateArgs>();
        auto* cmd = app.add_subcommand(name, help);
        cmd->add_option("JOB", a->job, "job id")->required()->check(job_id_check());
        cmd->add_flag("--json", a->json, "print the reply as JSON");
        add_server_options(*cmd, a->server);
        const Type op = std::string(name) == "cancel"    ? Type::Cancel
                        : std::string(name) == "restart" ? Type::Restart
                                                         : Type::Close;
        cmd->callback([a, op] { run_mutation(*a, op); });
    }
}

} // namespace dlsm::client
