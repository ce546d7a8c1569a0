// The scheduler's options of `dlsm submit` and the descriptions of scheduler requests and batch
// jobs (job_scheduler.hpp).
#include "job_scheduler.hpp"

#include <algorithm>
#include <cctype>

#include <fmt/format.h>

#include "cli_support.hpp"
#include "dlsm/protocol/protocol.hpp"

namespace dlsm::client {

using nlohmann::json;

namespace {

constexpr const char* kGroup = "Slurm (only for a daemon started with --backend slurm; --ranks "
                               "is sbatch's --ntasks, --threads its --cpus-per-task)";

// Runs a protocol form check; its refusal becomes the command line's (exit 2).
template <class F> auto checked(F&& f) {
    try {
        return f();
    } catch (const protocol::ProtocolError& e) {
        throw UsageError(e.what());
    }
}

std::string string_of(const json& o, const char* key) {
    const auto it = o.find(key);
    return it != o.end() && it->is_string() ? it->get<std::string>() : std::string();
}

std::string upper(std::string s) {
    std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::toupper(c); });
    return s;
}

} // namespace

void add_scheduler_options(CLI::App& cmd, SchedulerOptions& o) {
    cmd.add_option("--nodes", o.nodes, "nodes (sbatch --nodes; at most --ranks)")
        ->check(CLI::Range(1, protocol::kMaxRanks))
        ->type_name("N")
        ->group(kGroup);
    cmd.add_option("--time", o.time,
                   "wall time (sbatch --time): M, M:S, H:M:S, D-H, D-H:M or D-H:M:S")
        ->type_name("T")
        ->group(kGroup);
    cmd.add_option("--partition", o.partition, "partition (sbatch --partition)")
        ->type_name("P")
        ->group(kGroup);
    cmd.add_option("--account", o.account, "account to charge (sbatch --account)")
        ->type_name("A")
        ->group(kGroup);
    cmd.add_option("--qos", o.qos, "quality of service (sbatch --qos)")
        ->type_name("Q")
        ->group(kGroup);
    cmd.add_option("--mem-per-cpu", o.mem_per_cpu,
                   "memory per CPU (sbatch --mem-per-cpu): digits and an optional K, M, G or T")
        ->type_name("M")
        ->group(kGroup);
    cmd.add_option("--continue", o.continues,
                   fmt::format("when the wall time runs out, continue from the last checkpoint "
                               "in a new Slurm job, up to N times (0 … {})",
                               protocol::kMaxContinues))
        ->check(CLI::Range(0, protocol::kMaxContinues))
        ->type_name("N")
        ->group(kGroup);
    cmd.add_option("--sbatch", o.sbatch,
                   "another sbatch option, NAME=VALUE or NAME for a flag (NAME without \"--\", "
                   "e.g. --sbatch exclusive); only the names the daemon's administrator allows; "
                   "repeatable")
        ->type_name("NAME[=VALUE]")
        ->take_all()
        ->allow_extra_args(false)
        ->group(kGroup);
}

void refuse_scheduler_options(CLI::App& cmd, const std::string& command) {
    for (const char* name : {"--nodes", "--time", "--partition", "--account", "--qos",
                             "--mem-per-cpu", "--continue", "--sbatch"}) {
        const std::string n = name;
        cmd.add_option_function<std::string>(
               n,
               [n, command](const std::string&) {
                   throw UsageError(n +
                                    " is an option of `dlsm submit` to a daemon started with "
                                    "--backend slurm; `dlsm " +
                                    command + "` runs on this machine without a scheduler");
               },
               "")
            ->group("");
    }
}

protocol::SchedulerSpec scheduler_spec_of(const SchedulerOptions& o, int ranks) {
    protocol::SchedulerSpec s;
    if (o.nodes != 0) {
        if (o.nodes < 1 || o.nodes > protocol::kMaxRanks) {
            throw UsageError(
                fmt::format("--nodes {}: must be in [1, {}]", o.nodes, protocol::kMaxRanks));
        }
        if (o.nodes > ranks) {
            throw UsageError(fmt::format(
                "--nodes {}: more nodes than --ranks {} (every node needs at least one rank)",
                o.nodes, ranks));
        }
        s.nodes = o.nodes;
    }
    if (!o.time.empty()) {
        s.time_s = checked([&] { return protocol::parse_wall_time(o.time, "--time"); });
        s.time = o.time;
    }
    for (const auto& named :
         {std::tuple{&o.partition, "--partition", &s.partition},
          std::tuple{&o.account, "--account", &s.account}, std::tuple{&o.qos, "--qos", &s.qos}}) {
        // (named variables, not a structured binding: clang 14 cannot capture those)
        const std::string* value = std::get<0>(named);
        const char* option = std::get<1>(named);
        if (!value->empty()) {
            checked([&] { protocol::check_scheduler_name(*value, option); });
            *std::get<2>(named) = *value;
        }
    }
    if (!o.mem_per_cpu.empty()) {
        checked([&] { protocol::check_mem_per_cpu(o.mem_per_cpu, "--mem-per-cpu"); });
        s.mem_per_cpu = o.mem_per_cpu;
    }
    if (o.continues < 0 || o.continues > protocol::kMaxContinues) {
        throw UsageError(
            fmt::format("--continue {}: must be in [0, {}]", o.continues, protocol::kMaxContinues));
    }
    s.continues = o.continues;
    if (o.sbatch.size() > protocol::kMaxSbatchOptions) {
        throw UsageError(fmt::format("--sbatch: at most {} options; got {}",
                                     protocol::kMaxSbatchOptions, o.sbatch.size()));
    }
    for (const std::string& given : o.sbatch) {
        const auto eq = given.find('=');
        const std::string name = given.substr(0, eq);
        const std::string value = eq == std::string::npos ? std::string() : given.substr(eq + 1);
        checked([&] { protocol::check_sbatch_name(name, "--sbatch"); });
        checked([&] { protocol::check_sbatch_value(value, "--sbatch " + name); });
        if (!s.options.emplace(name, value).second)
            throw UsageError("--sbatch " + name + ": given twice");
    }
    return s;
}

std::string describe_scheduler(const json& spec) {
    if (!spec.is_object())
        return {};
    std::vector<std::string> parts;
    if (spec.contains("nodes") && spec["nodes"].is_number_integer()) {
        const int n = spec["nodes"].get<int>();
        parts.push_back(fmt::format("{} node{}", n, n == 1 ? "" : "s"));
    }
    for (const char* key : {"partition", "account", "qos"}) {
        if (const std::string v = string_of(spec, key); !v.empty())
            parts.push_back(std::string(key) + " " + v);
    }
    if (const std::string t = string_of(spec, "time"); !t.empty()) {
        std::string shown = t;
        try {
            shown = protocol::format_wall_time(protocol::parse_wall_time(t, "time"));
        } catch (const protocol::ProtocolError&) {
        }
        parts.push_back("time " + shown);
    }
    if (const std::string m = string_of(spec, "mem_per_cpu"); !m.empty())
        parts.push_back("mem-per-cpu " + m);
    if (spec.contains("continue") && spec["continue"].is_number_integer() &&
        spec["continue"].get<int>() > 0)
        parts.push_back(fmt::format("continue {}", spec["continue"].get<int>()));
    if (spec.contains("sbatch") && spec["sbatch"].is_object() && !spec["sbatch"].empty()) {
        std::string options;
        for (const auto& [name, value] : spec["sbatch"].items()) {
            options += (options.empty() ? "--" : " --") + name;
            if (value.is_string() && !value.get<std::string>().empty())
                options += "=" + value.get<std::string>();
        }
        parts.push_back("sbatch " + options);
    }
    std::string out;
    for (const auto& p : parts)
        out += (out.empty() ? "" : ", ") + p;
    return out;
}

std::string describe_batch(const json& batch, const std::string& attempt_state) {
    if (!batch.is_object() || batch.empty())
        return {};
    const std::string id = string_of(batch, "id"), state = string_of(batch, "state"),
                      reason = string_of(batch, "reason"), nodes = string_of(batch, "nodes");
    std::string out = ", Slurm job";
    if (!id.empty())
        out += " " + id;
    if (!state.empty() && state != upper(attempt_state))
        out += " " + state;
    if (!reason.empty() && reason != "None")
        out += " (" + reason + ")";
    if (!nodes.empty())
        out += " on " + nodes;
    return out;
}

std::string describe_backend(const json& pong) {
    const std::string backend = string_of(pong, "backend");
    if (backend.empty())
        return {};
    std::string out = "backend: " + backend;
    const auto sit = pong.find("scheduler");
    if (sit == pong.end() || !sit->is_object())
        return out + "\n";
    const json& s = *sit;
    if (const std::string cluster = string_of(s, "cluster"); !cluster.empty())
        out += " (cluster " + cluster + ")";
    out += "\n";
    const auto pit = s.find("partitions");
    if (pit != s.end() && pit->is_array() && !pit->empty()) {
        std::string list;
        for (const json& p : *pit) {
            if (!p.is_object())
                continue;
            std::vector<std::string> facts;
            if (p.value("default", false))
                facts.push_back("default");
            if (const std::string st = string_of(p, "state"); !st.empty())
                facts.push_back(st);
            if (p.contains("nodes") && p["nodes"].is_number_integer()) {
                const int n = p["nodes"].get<int>();
                facts.push_back(fmt::format("{} node{}", n, n == 1 ? "" : "s"));
            }
            std::string f;
            for (const auto& x : facts)
                f += (f.empty() ? "" : ", ") + x;
            list += (list.empty() ? "" : ", ") + string_of(p, "name") +
                    (f.empty() ? "" : " (" + f + ")");
        }
        if (!list.empty())
            out += "partitions: " + list + "\n";
    }
    return out;
}

} // namespace dlsm::client
