// `dlsm watch JOB`: follows a job's numbered events (long-polled `events after N`) and shows
// its progress; survives a dropped connection and a daemon restart (reconnects with back-off and
// asks for the events after the last one it has seen); exits with the job's outcome.
#include <unistd.h>

#include <cstdio>
#include <iostream>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "cli_support.hpp"
#include "commands.hpp"
#include "dlsm/protocol/protocol_job.hpp"
#include "job_connection.hpp"
#include "job_progress.hpp"
#include "job_util.hpp"

namespace dlsm::client {

namespace {

using nlohmann::json;
using protocol::Type;

struct WatchArgs {
    std::string job;
    bool json = false;
    bool logs = false;
    double give_up_s = 0; // 0: never
    ServerOptions server;
};

void run_watch(const WatchArgs& a) {
    Connection conn(a.server);
    const bool tty = !a.json && isatty(STDOUT_FILENO);
    ProgressView view(stdout, tty);
    Backoff backoff;
    bool connected = false, lost = false;
    std::string epoch;
    std::int64_t last = 0;
    auto lost_since = std::chrono::steady_clock::now();
    auto say = [&](const std::string& line) {
        if (a.json) {
            std::cerr << "dlsm: " << line << std::endl;
        } else {
            view.message(line);
        }
    };
    while (true) {
        try {
            if (!connected) {
                conn.reconnect();
                connected = true;
                if (lost)
                    say("reconnected to dlsmd at " + conn.endpoint() + "; continuing after event " +
                        std::to_string(last));
                lost = false;
                backoff.reset();
            }
            const auto r = conn.call(Type::Events,
                                     {{"job", a.job},
                                      {"after", last},
                                      {"max", protocol::kMaxEventsPerReply},
                                      {"wait_ms", 10000}},
                                     Ms(20000));
            const std::string ep = r.header.value("epoch", std::string());
            if (!epoch.empty() && ep != epoch)
                say("dlsmd restarted (epoch " + ep + "); the job's events continue");
            epoch = ep;
            for (const auto& ev : r.header.value("events", json::array())) {
                last = std::max(last, ev.value("seq", last));
                const std::string type = ev.value("type", std::string());
                if (a.json) {
                    std::cout << ev.dump() << std::endl;
                    continue;
                }
                if (type == protocol::kEventProgress) {
                    view.progress(ev);
                } else if (type == protocol::kEventState) {
                    std::string line = fmt::format("job {}: {} (attempt {})", a.job,
                                                   ev.value("state", ""), ev.value("attempt", 0));
                    if (!ev.value("message", std::string()).empty())
                        line += ": " + ev.value("message", "");
                    say(line);
                } else if (type == protocol::kEventNote) {
                    say("note: " + ev.value("message", ""));
                } else if (type == protocol::kEventLog && a.logs) {
                    say(ev.value("stream", "") + ": " + ev.value("line", ""));
                }
            }
            const std::string state = r.header.value("state", std::string());
            const auto js = protocol::job_state_from_string(state);
            if (js && protocol::is_terminal(*js) && !r.header.value("more", false) &&
                last >= r.header.value("last", last)) {
                view.finish();
                const int code = exit_code_of_state(state);
                if (code != 0)
                    throw CommandExit(code);
                return;
            }
        } catch (const Unreachable& e) {
            if (!lost) {
                say(std::string("lost the connection to dlsmd (") + e.what() + "); reconnecting");
                lost = true;
                lost_since = std::chrono::steady_clock::now();
            }
            connected = false;
            if (a.give_up_s > 0 && std::chrono::steady_clock::now() - lost_since >
                                       std::chrono::duration<double>(a.give_up_s)) {
                view.finish();
                throw;
            }
            backoff.wait();
        }
    }
}

} // namespace

void add_watch_command(CLI::App& app) {
    auto a = std::make_shared<WatchArgs>();
    auto* cmd = app.add_subcommand("watch", "follow a job's progress until it ends (exit 0 "
                                            "completed, 1 failed, 2 rejected, 3 cancelled)");
    cmd->add_option("JOB", a->job, "job id")->required()->check(job_id_check());
    cmd->add_flag("--json", a->json, "print every event as one JSON line");
    cmd->add_flag("--logs", a->logs, "also show the solver's output lines");
    cmd->add_option("--give-up", a->give_up_s,
                    "stop after this many seconds without a daemon (default: never)")
        ->check(CLI::Range(0.0, 1e9));
    add_server_options(*cmd, a->server);
    cmd->callback([a] { run_watch(*a); });
}

} // namespace dlsm::client
