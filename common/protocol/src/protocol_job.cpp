// Job states, specifications and the submit request (protocol_job.hpp).
#include "dlsm/protocol/protocol_job.hpp"

#include <algorithm>
#include <array>
#include <cstdio>
#include <utility>

#include "dlsm/base/hash.hpp"
#include "dlsm/base/untrusted_text.hpp"
#include "dlsm/protocol/protocol.hpp"
#include "dlsm/protocol/protocol_names.hpp"

namespace dlsm::protocol {

namespace {

constexpr std::array<std::pair<JobState, const char*>, 9> kStates{{
    {JobState::Uploading, "uploading"},
    {JobState::Queued, "queued"},
    {JobState::Starting, "starting"},
    {JobState::Running, "running"},
    {JobState::Cancelling, "cancelling"},
    {JobState::Completed, "completed"},
    {JobState::Failed, "failed"},
    {JobState::Cancelled, "cancelled"},
    {JobState::Rejected, "rejected"},
}};

// An untrusted value in a message: 80 bytes at most, everything but printable ASCII as \xNN.
std::string shown(const std::string& value) {
    return text::quoted(value, 80, text::Escape::NonPrintable);
}

[[noreturn]] void refuse(const std::string& field, const std::string& value,
                         const std::string& why) {
    throw ProtocolError(Code::InvalidField, field + ": " + shown(value) + " " + why, field);
}

bool is_digit(char c) {
    return c >= '0' && c <= '9';
}

// sbatch options that a SchedulerSpec field (or ranks, threads) sets, with the field to use.
constexpr std::array<std::pair<const char*, const char*>, 8> kSpecOptions{{
    {"nodes", "nodes (dlsm submit --nodes)"},
    {"ntasks", "ranks (dlsm submit --ranks)"},
    {"cpus-per-task", "threads (dlsm submit --threads)"},
    {"time", "time (dlsm submit --time)"},
    {"partition", "partition (dlsm submit --partition)"},
    {"account", "account (dlsm submit --account)"},
    {"qos", "qos (dlsm submit --qos)"},
    {"mem-per-cpu", "mem_per_cpu (dlsm submit --mem-per-cpu)"},
}};
// sbatch options the daemon sets for its own bookkeeping (its batch script, logs, job name).
constexpr std::array<const char*, 7> kDaemonOptions{"job-name", "comment", "output",  "error",
                                                    "chdir",    "wrap",    "parsable"};

} // namespace

std::int64_t parse_wall_time(const std::string& text, const std::string& field) {
    const char* kForms = "is not a wall time (M, M:S, H:M:S, D-H, D-H:M or D-H:M:S)";
    // Split into an optional day part and 1 … 3 colon-separated parts, each 1 … 9 digits.
    std::string_view rest = text;
    std::optional<std::int64_t> days;
    std::vector<std::int64_t> parts;
    auto number = [&](std::string_view digits) {
        if (digits.empty() || digits.size() > 9 ||
            !std::all_of(digits.begin(), digits.end(), is_digit))
            refuse(field, text, kForms);
        std::int64_t v = 0;
        for (const char c : digits)
            v = v * 10 + (c - '0');
        return v;
    };
    if (const auto dash = rest.find('-'); dash != std::string_view::npos) {
        days = number(rest.substr(0, dash));
        rest.remove_prefix(dash + 1);
    }
    while (true) {
        const auto colon = rest.find(':');
        parts.push_back(number(rest.substr(0, colon)));
        if (colon == std::string_view::npos)
            break;
        rest.remove_prefix(colon + 1);
        if (parts.size() == 3)
            refuse(field, text, kForms);
    }
    std::int64_t h = 0, m = 0, sec = 0;
    if (days) {
        // D-H, D-H:M, D-H:M:S
        h = parts[0];
        m = parts.size() > 1 ? parts[1] : 0;
        sec = parts.size() > 2 ? parts[2] : 0;
        if (h >= 24)
            refuse(field, text,
                   "has hours " + std::to_string(h) + " after a day part: must be < 24");
        if (parts.size() > 1 && m >= 60)
            refuse(field, text, "has minutes " + std::to_string(m) + ": must be < 60");
    } else if (parts.size() == 1) {
        m = parts[0]; // M
    } else if (parts.size() == 2) {
        m = parts[0]; // M:S
        sec = parts[1];
    } else {
        h = parts[0]; // H:M:S
        m = parts[1];
        sec = parts[2];
        if (m >= 60)
            refuse(field, text, "has minutes " + std::to_string(m) + ": must be < 60");
    }
    if (sec >= 60 && (days || parts.size() > 1))
        refuse(field, text, "has seconds " + std::to_string(sec) + ": must be < 60");
    // Each part has at most 9 digits: no overflow below.
    const std::int64_t total = ((days.value_or(0) * 24 + h) * 60 + m) * 60 + sec;
    if (total < 1 || total > kMaxWallTimeS) {
        refuse(field, text,
               "is out of range: a wall time from 1 s to " + format_wall_time(kMaxWallTimeS));
    }
    return total;
}

std::string format_wall_time(std::int64_t s) {
    const std::int64_t d = s / 86400, h = s / 3600 % 24, m = s / 60 % 60, sec = s % 60;
    char out[64];
    if (d > 0) {
        std::snprintf(out, sizeof out, "%lld-%02lld:%02lld:%02lld", (long long)d, (long long)h,
                      (long long)m, (long long)sec);
    } else {
        std::snprintf(out, sizeof out, "%lld:%02lld:%02lld", (long long)h, (long long)m,
                      (long long)sec);
    }
    return out;
}

void check_scheduler_name(const std::string& v, const std::string& field) {
    const bool ok = !v.empty() && v.size() <= kMaxSchedulerNameBytes && v[0] != '-' &&
                    std::all_of(v.begin(), v.end(), [](char c) {
                        return is_digit(c) || (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') ||
                               c == '.' || c == '_' || c == '-' || c == ',';
                    });
    if (!ok) {
        refuse(field, v,
               "is not a Slurm name: 1 to " + std::to_string(kMaxSchedulerNameBytes) +
                   " of A-Z a-z 0-9 . _ - , not starting with '-'");
    }
}

void check_mem_per_cpu(const std::string& v, const std::string& field) {
    std::size_t digits = 0;
    while (digits < v.size() && is_digit(v[digits]))
        ++digits;
    const bool unit =
        digits + 1 == v.size() && std::string_view("KMGT").find(v.back()) != std::string_view::npos;
    if (digits < 1 || digits > 9 || !(digits == v.size() || unit))
        refuse(field, v, "is not a memory size: 1 to 9 digits and an optional K, M, G or T");
}

void check_sbatch_name(const std::string& name, const std::string& field) {
    const bool ok = !name.empty() && name.size() <= kMaxSbatchNameBytes && name[0] >= 'a' &&
                    name[0] <= 'z' && std::all_of(name.begin(), name.end(), [](char c) {
                        return is_digit(c) || (c >= 'a' && c <= 'z') || c == '-';
                    });
    if (!ok) {
        refuse(field, name,
               "is not an sbatch long option's name: 1 to " + std::to_string(kMaxSbatchNameBytes) +
                   " of a-z 0-9 -, starting with a letter, without the leading \"--\"");
    }
    for (const auto& [option, instead] : kSpecOptions) {
        if (name == option)
            refuse(field, name, std::string("is set from the job's ") + instead);
    }
    for (const char* option : kDaemonOptions) {
        if (name == option)
            refuse(field, name, "is set by the daemon");
    }
}

void check_sbatch_value(const std::string& value, const std::string& field) {
    if (value.size() > kMaxSbatchValueBytes ||
        !std::all_of(value.begin(), value.end(), [](char c) { return c >= 0x20 && c < 0x7f; })) {
        refuse(field, value,
               "is not an sbatch option's value: 0 to " + std::to_string(kMaxSbatchValueBytes) +
                   " printable ASCII characters");
    }
}

const char* to_string(JobState state) {
    for (const auto& [s, name] : kStates) {
        if (s == state)
            return name;
    }
    return "failed";
}

std::optional<JobState> job_state_from_string(std::string_view text) {
    for (const auto& [s, name] : kStates) {
        if (text == name)
            return s;
    }
    return std::nullopt;
}

bool is_terminal(JobState s) {
    return s == JobState::Completed || s == JobState::Failed || s == JobState::Cancelled ||
           s == JobState::Rejected;
}

bool can_transition(JobState from, JobState to) {
    using S = JobState;
    switch (from) {
    case S::Uploading:
        return to == S::Queued || to == S::Rejected || to == S::Cancelled;
    case S::Queued:
        return to == S::Starting || to == S::Cancelled;
    case S::Starting:
        return to == S::Running || to == S::Completed || to == S::Failed || to == S::Cancelling;
    case S::Running:
        return to == S::Completed || to == S::Failed || to == S::Cancelling;
    case S::Cancelling:
        return to == S::Cancelled || to == S::Completed;
    case S::Completed:
    case S::Failed:
    case S::Cancelled:
    case S::Rejected:
        return false;
    }
    return false;
}

bool can_restart(JobState s) {
    return s == JobState::Failed || s == JobState::Cancelled;
}

bool holds_cores(JobState s) {
    return s == JobState::Starting || s == JobState::Running || s == JobState::Cancelling;
}

nlohmann::json to_json(const JobSpec& spec) {
    nlohmann::json j{{"ranks", spec.ranks}, {"threads", spec.threads}};
    if (spec.decomposition)
        j["decomp"] = *spec.decomposition;
    // The scheduler's fields only when given: a spec without them is the same JSON (and
    // fingerprint) as before they existed.
    const SchedulerSpec& q = spec.scheduler;
    if (q.nodes > 0)
        j["nodes"] = q.nodes;
    if (!q.time.empty())
        j["time"] = q.time;
    if (!q.partition.empty())
        j["partition"] = q.partition;
    if (!q.account.empty())
        j["account"] = q.account;
    if (!q.qos.empty())
        j["qos"] = q.qos;
    if (!q.mem_per_cpu.empty())
        j["mem_per_cpu"] = q.mem_per_cpu;
    if (q.continues > 0)
        j["continue"] = q.continues;
    if (!q.options.empty())
        j["sbatch"] = q.options;
    return j;
}

JobSpec job_spec_from_json(const nlohmann::json& object, const std::string& path, bool strict) {
    HeaderReader r(object, path, !strict);
    JobSpec s;
    s.ranks = int(r.integer("ranks", 1, kMaxRanks));
    s.threads = int(r.integer("threads", 1, kMaxThreads));
    if (r.has("decomp")) {
        const auto& d = r.array("decomp", 3);
        if (d.size() != 3) {
            throw ProtocolError(Code::InvalidField,
                                r.path_of("decomp") + ": must be [npx, npy, npz]",
                                r.path_of("decomp"));
        }
        std::array<int, 3> grid{};
        for (int k = 0; k < 3; ++k) {
            if (!d[std::size_t(k)].is_number_integer() ||
                d[std::size_t(k)].get<std::int64_t>() < 1 ||
                d[std::size_t(k)].get<std::int64_t>() > kMaxRanks) {
                throw ProtocolError(Code::InvalidField,
                                    r.path_of("decomp") + ": entries must be integers in [1, " +
                                        std::to_string(kMaxRanks) + "]",
                                    r.path_of("decomp"));
            }
            grid[std::size_t(k)] = d[std::size_t(k)].get<int>();
        }
        if (std::int64_t(grid[0]) * grid[1] * grid[2] != s.ranks) {
            throw ProtocolError(Code::InvalidField,
                                r.path_of("decomp") + ": " + std::to_string(grid[0]) + "x" +
                                    std::to_string(grid[1]) + "x" + std::to_string(grid[2]) +
                                    " does not have ranks = " + std::to_string(s.ranks) +
                                    " subdomains",
                                r.path_of("decomp"));
        }
        s.decomposition = grid;
    }
    SchedulerSpec& q = s.scheduler;
    if (r.has("nodes")) {
        q.nodes = int(r.integer("nodes", 1, kMaxRanks));
        if (q.nodes > s.ranks) {
            throw ProtocolError(Code::InvalidField,
                                r.path_of("nodes") + ": " + std::to_string(q.nodes) +
                                    " nodes for " + std::to_string(s.ranks) +
                                    " ranks: every node needs at least one rank",
                                r.path_of("nodes"));
        }
    }
    // Strings are read at any length and then checked, so that the refusal quotes the value.
    auto read_text = [&](const char* key) { return r.string(key, 0, kMaxHeaderBytes); };
    if (r.has("time")) {
        q.time = read_text("time");
        q.time_s = parse_wall_time(q.time, r.path_of("time"));
    }
    for (auto [key, target] : {std::pair{"partition", &q.partition},
                               std::pair{"account", &q.account}, std::pair{"qos", &q.qos}}) {
        if (r.has(key)) {
            *target = read_text(key);
            check_scheduler_name(*target, r.path_of(key));
        }
    }
    if (r.has("mem_per_cpu")) {
        q.mem_per_cpu = read_text("mem_per_cpu");
        check_mem_per_cpu(q.mem_per_cpu, r.path_of("mem_per_cpu"));
    }
    if (r.has("continue"))
        q.continues = int(r.integer("continue", 0, kMaxContinues));
    if (r.has("sbatch")) {
        const nlohmann::json& o = r.object("sbatch");
        const std::string at = r.path_of("sbatch");
        if (o.size() > kMaxSbatchOptions) {
            throw ProtocolError(Code::InvalidField,
                                at + ": at most " + std::to_string(kMaxSbatchOptions) +
                                    " options; got " + std::to_string(o.size()),
                                at);
        }
        for (const auto& [name, value] : o.items()) {
            if (!value.is_string()) {
                const std::string field = at + "." + text::shortened(name, text::kShownKeyBytes);
                throw ProtocolError(Code::InvalidField,
                                    field + ": must be a string (\"\" for a flag)", field);
            }
            check_sbatch_name(name, at);
            check_sbatch_value(value.get<std::string>(), at + "." + name);
            q.options[name] = value.get<std::string>();
        }
    }
    r.finish();
    return s;
}

nlohmann::json to_json(const SubmitRequest& q) {
    nlohmann::json files = nlohmann::json::array();
    for (const auto& f : q.files)
        files.push_back({{"path", f.path}, {"size", f.size}, {"sha256", f.sha256}});
    return {{"client", q.client},
            {"key", q.key},
            {"name", q.name},
            {"spec", to_json(q.spec)},
            {"files", files}};
}

SubmitRequest parse_submit(const nlohmann::json& header) {
    HeaderReader r(header);
    r.has("req"); // read by the dispatcher
    SubmitRequest q;
    q.client = r.string("client", 1, kMaxKeyBytes);
    check_key(q.client, r.path_of("client"));
    q.key = r.string("key", 1, kMaxKeyBytes);
    check_key(q.key, r.path_of("key"));
    q.name = r.opt_string("name", 0, kMaxJobNameBytes).value_or("");
    check_job_name(q.name, r.path_of("name"));
    q.spec = job_spec_from_json(r.object("spec"), r.path_of("spec"), true);
    q.files = parse_manifest(r.array("files", kMaxManifestFiles), r.path_of("files"),
                             kMaxManifestFiles, true);
    for (const char* required : {"model.json", "particles.h5"}) {
        bool found = false;
        for (const auto& f : q.files)
            found = found || f.path == required;
        if (!found) {
            throw ProtocolError(Code::InvalidField,
                                r.path_of("files") + ": the model's " + required + " is missing",
                                r.path_of("files"));
        }
    }
    for (const auto& f : q.files) {
        if (!f.complete) {
            throw ProtocolError(Code::InvalidField,
                                r.path_of("files") + ": \"" + f.path + "\" must be complete",
                                r.path_of("files"));
        }
    }
    r.finish();
    return q;
}

std::string fingerprint(const SubmitRequest& q) {
    nlohmann::json j = to_json(q);
    j.erase("key");
    j.erase("client");
    return sha256_hex(j.dump());
}

std::vector<std::string> solver_argv(const SolverCommand& c, const JobSpec& spec,
                                     const std::filesystem::path& model_dir,
                                     const std::filesystem::path& results_dir, bool restart,
                                     bool quiet) {
    std::vector<std::string> argv{c.mpirun,          "-np",       std::to_string(spec.ranks),
                                  "--oversubscribe", "--bind-to", "none"};
    argv.insert(argv.end(), c.mpirun_args.begin(), c.mpirun_args.end());
    argv.insert(argv.end(), {c.solver, model_dir.string(), "-o", results_dir.string(), "--threads",
                             std::to_string(spec.threads)});
    if (spec.decomposition) {
        const auto& d = *spec.decomposition;
        argv.push_back("--decomp");
        argv.push_back(std::to_string(d[0]) + "x" + std::to_string(d[1]) + "x" +
                       std::to_string(d[2]));
    }
    if (restart)
        argv.push_back("--restart");
    if (quiet)
        argv.push_back("-q");
    return argv;
}

} // namespace dlsm::protocol
