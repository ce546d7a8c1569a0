// Job states, specifications and the submit request (protocol_job.hpp).
#include "dlsm/protocol/protocol_job.hpp"

#include <array>
#include <utility>

#include "dlsm/base/hash.hpp"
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

} // namespace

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
