// `dlsm server start|stop|status`: the local daemon (the one a command uses when it is given no
// --server). `start` starts it unless it runs (detached, own session); `stop` asks it to stop
// (running jobs go on under their shepherds and are re-adopted by the next daemon); `status`
// pings it (exit 1 if it does not answer).
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <iostream>
#include <thread>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "cli_support.hpp"
#include "commands.hpp"
#include "job_connection.hpp"
#include "job_scheduler.hpp"

namespace dlsm::client {

namespace fs = std::filesystem;
using nlohmann::json;
using protocol::Type;

namespace {

struct ServerArgs {
    bool json = false;
    ServerOptions server;
    std::string backend; // `start --backend`: "" (the daemon's default), local or slurm
};

void print_pong(const json& p, bool as_json) {
    if (as_json) {
        json out = p;
        out.erase("req");
        out["running"] = true;
        std::cout << out.dump(2) << std::endl;
        return;
    }
    std::cout << fmt::format(
        "dlsmd {} running: pid {}, endpoint {}, user {}, since {} (epoch {}); at most {} jobs, "
        "{} cores\n",
        p.value("version", ""), p.value("pid", 0), p.value("endpoint", ""), p.value("user", ""),
        p.value("started", ""), p.value("epoch", ""), p.value("max_jobs", 0),
        p.value("max_cores", 0));
    std::cout << describe_backend(p);
}

void run_start(const ServerArgs& a) {
    ServerOptions o = a.server;
    o.no_start = false;
    o.start_remote = true; // ssh://: start a dlsmd on the head node if none runs there
    if (!a.backend.empty())
        o.daemon_args = {"--backend", a.backend};
    Connection conn(o);
    const json pong = conn.connect();
    print_pong(pong, a.json);
    const std::string runs = pong.value("backend", std::string("local-mpirun"));
    const bool same =
        a.backend.empty() || runs == a.backend || (a.backend == "local" && runs == "local-mpirun");
    if (!same) {
        std::cerr << "dlsm: warning: the daemon already ran with backend " << runs << ", not "
                  << a.backend << ": stop it (`dlsm server stop`) and start it again to change"
                  << std::endl;
    }
}

void run_status(const ServerArgs& a) {
    ServerOptions o = a.server;
    o.no_start = true;
    Connection conn(o);
    try {
        print_pong(conn.connect(), a.json);
    } catch (const Unreachable& e) {
        if (a.json) {
            std::cout << json{{"running", false}, {"message", e.what()}}.dump(2) << std::endl;
        } else {
            std::cout << "dlsmd is not running: " << e.what() << "\n";
        }
        throw CommandExit(kExitFailure);
    }
}

void run_stop(const ServerArgs& a) {
    ServerOptions o = a.server;
    o.no_start = true;
    Connection conn(o);
    try {
        conn.connect();
    } catch (const Unreachable&) {
        std::cout << "dlsmd is not running\n";
        return;
    }
    conn.call(Type::Shutdown, json::object());
    // For the local daemon, wait until it has let go of its state folder.
    if (o.server.empty()) {
        const fs::path lock =
            (o.state_dir.empty() ? default_state_dir() : o.state_dir) / "dlsmd.lock";
        const int fd = ::open(lock.c_str(), O_RDONLY | O_CLOEXEC);
        if (fd >= 0) {
            ::flock(fd, LOCK_SH); // blocks until the daemon has exited
            ::close(fd);
        }
    }
    std::cout << "dlsmd stopped (running jobs continue under their shepherds)\n";
}

} // namespace

void add_server_commands(CLI::App& app) {
    auto* group = app.add_subcommand(
        "server", "the daemon (local, or on a head node with --server ssh://…): start, "
                  "stop, status");
    group->require_subcommand(1);
    const std::pair<const char*, const char*> subs[] = {
        {"start",
         "start dlsmd unless it runs (locally, or over SSH on the head node); print its endpoint"},
        {"stop", "stop the daemon (jobs keep running and are re-adopted at its next start)"},
        {"status", "is the daemon running? (exit 1 if not)"},
    };
    for (const auto& [name, help] : subs) {
        auto a = std::make_shared<ServerArgs>();
        auto* cmd = group->add_subcommand(name, help);
        cmd->add_flag("--json", a->json, "print JSON");
        add_server_options(*cmd, a->server);
        if (std::string(name) == "start") {
            cmd->add_option("--backend", a->backend,
                            "for a daemon this starts: local (mpirun on its machine) or slurm "
                            "(every job a Slurm batch job; on a login node)")
                ->check(CLI::IsMember({"local", "slurm"}));
        }
        const std::string n = name;
        cmd->callback([a, n] {
            if (n == "start")
                run_start(*a);
            if (n == "stop")
                run_stop(*a);
            if (n == "status")
                run_status(*a);
        });
    }
}

} // namespace dlsm::client
