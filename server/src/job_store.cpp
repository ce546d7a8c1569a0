// The daemon's durable job store (job_store.hpp).
#include "job_store.hpp"

#include <sys/stat.h>

#include <system_error>

#include "dlsm/base/error.hpp"
#include "dlsm/base/hash.hpp"
#include "dlsm/protocol/protocol.hpp"
#include "dlsm/protocol/protocol_names.hpp"
#include "posix_util.hpp"

namespace dlsm::server {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr const char* kJobFormat = "dlsm-job";
constexpr int kJobVersion = 1;

json to_json(const Attempt& a) {
    json j{{"n", a.n},
           {"state", protocol::to_string(a.state)},
           {"restart", a.restart},
           {"queued", a.queued},
           {"started", a.started},
           {"ended", a.ended},
           {"cancel_requested", a.cancel_requested},
           {"message", a.message},
           {"shepherd_pid", a.shepherd_pid},
           {"shepherd_start", a.shepherd_start},
           {"sid", a.sid},
           {"mpirun_pid", a.mpirun_pid},
           {"progress_start", a.progress_start}};
    j["from_step"] = a.from_step ? json(*a.from_step) : json();
    j["exit_code"] = a.exit_code ? json(*a.exit_code) : json();
    j["signal"] = a.signal ? json(*a.signal) : json();
    if (!a.batch_id.empty()) {
        j["batch"] = {{"id", a.batch_id},
                      {"state", a.batch_state},
                      {"reason", a.batch_reason},
                      {"nodes", a.batch_nodes}};
    }
    if (a.continuation)
        j["continuation"] = true;
    return j;
}

[[noreturn]] void bad_record(const std::string& what) {
    throw Error(ErrorCode::InvalidResult, "job.json: " + what);
}

Attempt attempt_from_json(const json& j) {
    protocol::HeaderReader r(j, "attempts[]", true);
    Attempt a;
    a.n = int(r.integer("n", 1, 1 << 20));
    const auto state = protocol::job_state_from_string(r.string("state", 1, 32));
    if (!state)
        bad_record("unknown state " + j.value("state", std::string()));
    a.state = *state;
    a.restart = r.boolean("restart");
    a.from_step = r.opt_integer("from_step", 0, INT64_MAX);
    a.queued = r.string("queued", 0, 64);
    a.started = r.string("started", 0, 64);
    a.ended = r.string("ended", 0, 64);
    a.cancel_requested = r.string("cancel_requested", 0, 64);
    a.message = r.string("message", 0, 1 << 20);
    if (auto c = r.opt_integer("exit_code", -1000, 1000))
        a.exit_code = int(*c);
    if (auto s = r.opt_integer("signal", 0, 1000))
        a.signal = int(*s);
    a.shepherd_pid = pid_t(r.integer("shepherd_pid", 0, INT32_MAX));
    a.shepherd_start = std::uint64_t(r.integer("shepherd_start", 0, INT64_MAX));
    a.sid = pid_t(r.integer("sid", 0, INT32_MAX));
    a.mpirun_pid = pid_t(r.integer("mpirun_pid", 0, INT32_MAX));
    a.progress_start = r.opt_integer("progress_start", 0, INT64_MAX).value_or(0);
    if (r.has("batch")) {
        protocol::HeaderReader b(r.object("batch"), "attempts[].batch", true);
        a.batch_id = b.string("id", 0, kMaxBatchId);
        a.batch_state = b.opt_string("state", 0, kMaxBatchState).value_or("");
        a.batch_reason = b.opt_string("reason", 0, kMaxBatchReason).value_or("");
        a.batch_nodes = b.opt_string("nodes", 0, kMaxBatchNodes).value_or("");
    }
    if (r.has("continuation"))
        a.continuation = r.boolean("continuation");
    return a;
}

} // namespace

std::int64_t Job::input_bytes() const {
    std::int64_t n = 0;
    for (const auto& f : files)
        n += f.size;
    return n;
}

std::string Job::finished() const {
    return protocol::is_terminal(state()) ? current().ended : std::string();
}

json to_json(const Job& job) {
    json files = json::array();
    for (const auto& f : job.files)
        files.push_back(protocol::to_json(f));
    json attempts = json::array();
    for (const auto& a : job.attempts)
        attempts.push_back(to_json(a));
    return {{"format", kJobFormat},
            {"version", kJobVersion},
            {"id", job.id},
            {"owner", job.owner},
            {"name", job.name},
            {"client", job.client},
            {"key", job.key},
            {"fingerprint", job.fingerprint},
            {"created", job.created},
            {"updated", job.updated},
            {"spec", protocol::to_json(job.spec)},
            {"files", files},
            {"attempts", attempts}};
}

Job job_from_json(const json& j) {
    try {
        protocol::HeaderReader r(j, "job", true);
        if (r.string("format", 0, 64) != kJobFormat)
            bad_record("not a dlsm job record");
        if (r.integer("version", 1, 1000) > kJobVersion)
            bad_record("written by a newer dlsmd");
        Job job;
        job.id = r.string("id", 0, 64);
        if (!protocol::is_job_id(job.id))
            bad_record("bad id");
        job.owner = r.string("owner", 1, 256);
        job.name = r.string("name", 0, 1024);
        job.client = r.string("client", 0, 256);
        job.key = r.string("key", 0, 256);
        job.fingerprint = r.string("fingerprint", 0, 128);
        job.created = r.string("created", 0, 64);
        job.updated = r.string("updated", 0, 64);
        job.spec = protocol::job_spec_from_json(r.object("spec"), "job.spec", false);
        job.files = protocol::parse_manifest(r.array("files", protocol::kMaxManifestFiles),
                                             "job.files", protocol::kMaxManifestFiles, false);
        for (const auto& a : r.array("attempts", 1 << 20))
            job.attempts.push_back(attempt_from_json(a));
        if (job.attempts.empty())
            bad_record("no attempts");
        return job;
    } catch (const protocol::ProtocolError& e) {
        bad_record(e.what());
    }
}

// ---------------------------------------------------------------------------------------------

JobStore::JobStore(fs::path state_dir) : root_(std::move(state_dir)) {
    make_private_dir(root_);
    make_private_dir(jobs_dir());
    make_private_dir(root_ / "keys");
}

std::string JobStore::new_id() const {
    while (true) {
        std::string id = random_hex(protocol::kJobIdLength / 2);
        if (!fs::exists(job_dir(id)))
            return id;
    }
}

void JobStore::create(const Job& job) {
    const fs::path dir = job_dir(job.id);
    const fs::path tmp = jobs_dir() / (".new-" + job.id);
    std::error_code ec;
    fs::remove_all(tmp, ec);
    make_private_dir(tmp);
    for (const char* sub : {"input", "results", "results/frames", "logs", "attempts"}) {
        make_private_dir(tmp / sub);
    }
    write_file_atomic(tmp / "job.json", to_json(job).dump(1), {.mode = 0600});
    // The folder appears under its id only when it is complete.
    fs::rename(tmp, dir, ec);
    if (ec)
        throw Error(ErrorCode::Io,
                    dir.string() + ": cannot create the job folder: " + ec.message());
    fsync_dir(jobs_dir());
}

void JobStore::save(Job& job, bool sync) {
    job.updated = utc_now_millis();
    write_file_atomic(job_dir(job.id) / "job.json", to_json(job).dump(1),
                      {.mode = 0600, .durable = sync});
}

std::vector<Job> JobStore::load_all(std::vector<std::string>& problems) const {
    std::vector<Job> jobs;
    for (const auto& entry : fs::directory_iterator(jobs_dir())) {
        const std::string name = entry.path().filename().string();
        if (name.rfind(".new-", 0) == 0) {
            // A creation interrupted before the rename: no client heard of it.
            std::error_code ec;
            fs::remove_all(entry.path(), ec);
            continue;
        }
        if (!protocol::is_job_id(name))
            continue;
        try {
            const auto text = read_file_if_exists(entry.path() / "job.json");
            if (!text)
                throw Error(ErrorCode::InvalidResult, "job.json is missing");
            const auto j = json::parse(*text, nullptr, false);
            if (j.is_discarded())
                throw Error(ErrorCode::InvalidResult, "job.json is not JSON");
            Job job = job_from_json(j);
            if (job.id != name)
                throw Error(ErrorCode::InvalidResult, "job.json names job " + job.id);
            jobs.push_back(std::move(job));
        } catch (const Error& e) {
            problems.push_back(entry.path().string() + ": " + e.what());
        }
    }
    return jobs;
}

void JobStore::remove(const std::string& id) {
    if (!protocol::is_job_id(id))
        throw Error(ErrorCode::Internal, "remove: bad job id");
    const fs::path dir = job_dir(id);
    const fs::path doomed = jobs_dir() / (".new-" + id + "-closed");
    std::error_code ec;
    // Rename first: the job disappears at once even if deleting its files takes a while.
    fs::rename(dir, doomed, ec);
    if (ec)
        throw Error(ErrorCode::Io, dir.string() + ": cannot remove: " + ec.message());
    fsync_dir(jobs_dir());
    fs::remove_all(doomed, ec);
}

fs::path JobStore::key_file(const std::string& owner, const std::string& client,
                            const std::string& key) const {
    return root_ / "keys" / (sha256_hex(owner + '\0' + client + '\0' + key) + ".json");
}

std::optional<json> JobStore::find_key(const std::string& owner, const std::string& client,
                                       const std::string& key) const {
    const auto text = read_file_if_exists(key_file(owner, client, key));
    if (!text)
        return std::nullopt;
    auto j = json::parse(*text, nullptr, false);
    if (j.is_discarded() || !j.is_object())
        return std::nullopt;
    return j;
}

void JobStore::save_key(const std::string& owner, const std::string& client, const std::string& key,
                        const json& record) {
    json r = record;
    r["owner"] = owner;
    r["client"] = client;
    r["key"] = key;
    r["time_ms"] = unix_ms();
    write_file_atomic(key_file(owner, client, key), r.dump(), {.mode = 0600});
}

void JobStore::purge_keys(std::int64_t max_age_ms) {
    const std::int64_t now = unix_ms();
    std::error_code ec;
    for (const auto& entry : fs::directory_iterator(root_ / "keys", ec)) {
        const auto text = read_file_if_exists(entry.path());
        if (!text)
            continue;
        const auto j = json::parse(*text, nullptr, false);
        const std::int64_t t = j.is_object() ? j.value("time_ms", std::int64_t(0)) : 0;
        if (now - t > max_age_ms)
            fs::remove(entry.path(), ec);
    }
}

} // namespace dlsm::server
