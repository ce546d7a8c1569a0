// Bad input against a real dlsmd (tcp://127.0.0.1:*, port read back): one test per kind of bad
// input of issue 5. Each checks the error code, that the daemon keeps serving (a ping on the
// same and on a new connection), and that nothing stored is lost (a completed job's record,
// events and result files are unchanged, and no job appeared).
#include <catch2/catch.hpp>

#include <fstream>
#include <iterator>
#include <map>

#include <limits>

#include "dlsm/base/hash.hpp"
#include "dlsm/protocol/protocol_names.hpp"
#include "support.hpp"

using namespace dlsm::itest;
using dlsm::protocol::Message;
using dlsm::protocol::Type;

namespace {

// One daemon for the whole file, holding one completed job.
struct Fixture {
    TempDir tmp{"bad"};
    std::unique_ptr<Daemon> daemon;
    std::string job;
    fs::path state() const { return tmp.path / "state"; }
    fs::path job_dir() const { return state() / "jobs" / job; }

    Fixture() {
        make_bar(tmp.path / "model", 300, 1, 1.0);
        daemon = std::make_unique<Daemon>(state());
        const auto r = run_client({"submit", (tmp.path / "model").string(), "--ranks", "2",
                                   "--server", daemon->endpoint()},
                                  tmp.path);
        if (r.status != 0)
            throw std::runtime_error("submit failed: " + r.err);
        job = r.out.substr(0, r.out.find('\n'));
        const auto w = run_client({"watch", job, "--server", daemon->endpoint()}, tmp.path);
        if (w.status != 0)
            throw std::runtime_error("the fixture job did not complete: " + w.err);
    }
};

Fixture& fx() {
    static Fixture f;
    return f;
}

// What must survive every bad request: the job's record, its events and result files, the list
// of jobs.
struct Snapshot {
    std::string record, events;
    std::map<std::string, std::string> results;
    std::size_t jobs = 0;
    bool operator==(const Snapshot&) const = default;
};

Snapshot snapshot() {
    Snapshot s;
    s.record = dlsm::sha256_file(fx().job_dir() / "job.json");
    s.events = dlsm::sha256_file(fx().job_dir() / "events.jsonl");
    for (const auto& e : fs::recursive_directory_iterator(fx().job_dir() / "results")) {
        if (e.is_regular_file())
            s.results[e.path().string()] = dlsm::sha256_file(e.path());
    }
    for (const auto& e : fs::directory_iterator(fx().state() / "jobs"))
        s.jobs += dlsm::protocol::is_job_id(e.path().filename().string());
    return s;
}

// The daemon answers pings on this connection and on a new one.
void check_serving(RawClient& c) {
    CHECK(c.call(Type::Ping, json::object()).type == Type::Pong);
    RawClient fresh(fx().daemon->endpoint());
    const auto pong = fresh.call(Type::Ping, json::object());
    CHECK(pong.type == Type::Pong);
    REQUIRE(fx().daemon->alive());
}

// Sends raw frames; expects an `error` with `code` (and `req` when the header was readable).
json expect_error(RawClient& c, const std::vector<std::string>& frames, const std::string& code) {
    c.send_frames(frames);
    const auto m = c.receive(seconds(10));
    REQUIRE(m);
    REQUIRE(m->type == Type::Error);
    CHECK(m->header.value("code", std::string()) == code);
    CHECK(!m->header.value("message", std::string()).empty());
    return m->header;
}

json call_error(RawClient& c, Type t, json h, const std::string& code,
                std::vector<std::string> payload = {}) {
    const auto m = c.call(t, std::move(h), std::move(payload));
    REQUIRE(m.type == Type::Error);
    CHECK(m.header.value("code", std::string()) == code);
    return m.header;
}

json model_files(const std::string& a_sha, std::int64_t a_size,
                 const std::string& name = "model.json") {
    return json::array(
        {{{"path", name}, {"size", a_size}, {"sha256", a_sha}},
         {{"path", "particles.h5"}, {"size", 4}, {"sha256", dlsm::sha256_hex("junk")}}});
}

json submit_header(json files, const std::string& key, int ranks = 1) {
    return {{"client", "test@host"},
            {"key", key},
            {"name", "t"},
            {"spec", {{"ranks", ranks}, {"threads", 1}}},
            {"files", std::move(files)}};
}

const std::string ok_header = R"({"req":1})";

// Serves the daemon's chunk requests for `job` from `files` (path → bytes) until it sends
// something else: the verdict on the upload.
std::optional<Message> serve_upload(RawClient& c, const std::string& job,
                                    const std::map<std::string, std::string>& files,
                                    milliseconds wait = seconds(10)) {
    for (int i = 0; i < 1000; ++i) {
        auto m = c.pushes.empty() ? c.receive(wait) : std::optional<Message>(c.pushes.front());
        if (!c.pushes.empty())
            c.pushes.erase(c.pushes.begin());
        if (!m)
            return std::nullopt;
        if (m->type != Type::UploadGet)
            return m;
        const std::string path = m->header["path"];
        const std::string& src = files.at(path);
        const std::int64_t off = m->header["offset"], len = m->header["length"];
        c.send_frames(dlsm::protocol::encode(
            Message(Type::UploadChunk, {{"job", job}, {"path", path}, {"offset", off}},
                    {src.substr(std::size_t(off), std::size_t(len))})));
    }
    return std::nullopt;
}

std::string file_bytes(const fs::path& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
}

} // namespace

TEST_CASE("malformed frames or JSON: malformed, and the daemon keeps serving", "[bad]") {
    const Snapshot before = snapshot();
    RawClient c(fx().daemon->endpoint());
    expect_error(c, {"DLSM/1", "ping"}, "malformed");
    expect_error(c, {""}, "malformed");
    expect_error(c, {"GET / HTTP/1.1", "ping", ok_header}, "malformed");
    expect_error(c, {"DLSM/1", "ping", "{\"req\": 2,"}, "malformed");
    expect_error(c, {"DLSM/1", "ping", "[1, 2, 3]"}, "malformed");
    expect_error(c, {"DLSM/1", "ping", "{\"x\": \"\xc3\x28\"}"}, "malformed");
    expect_error(c,
                 {"DLSM/1", "ping",
                  std::string("{\"x\":") + std::string(50, '[') + std::string(50, ']') + "}"},
                 "malformed");
    // A readable header with a bad field is named; a payload where none belongs is refused.
    const auto h = call_error(c, Type::Status, {{"job", 12}}, "invalid_field");
    CHECK(h.value("field", std::string()) == "header.job");
    call_error(c, Type::Ping, json::object(), "malformed", {"unexpected"});
    check_serving(c);
    CHECK(snapshot() == before);
}

TEST_CASE("unknown message type: unknown_type", "[bad]") {
    const Snapshot before = snapshot();
    RawClient c(fx().daemon->endpoint());
    const auto h = expect_error(c, {"DLSM/1", "frobnicate", ok_header}, "unknown_type");
    CHECK(h["req"] == 1);
    expect_error(c, {"DLSM/1", "pong", ok_header}, "unknown_type"); // a reply is not a request
    check_serving(c);
    CHECK(snapshot() == before);
}

TEST_CASE("wrong protocol version: unsupported_version naming the supported one", "[bad]") {
    const Snapshot before = snapshot();
    RawClient c(fx().daemon->endpoint());
    const auto h = expect_error(c, {"DLSM/2", "ping", ok_header}, "unsupported_version");
    CHECK(h["supported"] == json::array({1}));
    expect_error(c, {"DLSM/0", "status", R"({"req":1,"job":"0123456789ab"})"},
                 "unsupported_version");
    // Exactly the grammar: one spelling per version, no leading zeros, no sign, no space.
    for (const char* tag :
         {"DLSM/01", "DLSM/001", "DLSM/+1", "DLSM/ 1", "DLSM/1 ", "dlsm/1", "DLSM/1x"}) {
        INFO(tag);
        expect_error(c, {tag, "ping", ok_header}, "malformed");
    }
    check_serving(c);
    CHECK(snapshot() == before);
}

TEST_CASE("oversized header or frame: header_too_large, frame_too_large, or the connection dropped",
          "[bad]") {
    const Snapshot before = snapshot();
    RawClient c(fx().daemon->endpoint());
    expect_error(c, {"DLSM/1", "ping", "{\"pad\":\"" + std::string(70 * 1024, 'x') + "\"}"},
                 "header_too_large");
    expect_error(c,
                 {"DLSM/1", "upload_chunk",
                  R"({"req":1,"job":"0123456789ab","path":"a","offset":0})",
                  std::string(3 << 20, 'x')},
                 "frame_too_large");
    check_serving(c);
    // Beyond ZMQ_MAXMSGSIZE the frame never arrives: libzmq drops that connection; everyone
    // else is served.
    RawClient huge(fx().daemon->endpoint());
    huge.send_frames({"DLSM/1", "ping", ok_header, std::string(9 << 20, 'x')});
    CHECK(!huge.receive(milliseconds(500)));
    check_serving(c);
    CHECK(snapshot() == before);
}

TEST_CASE("too many frames: too_many_frames", "[bad]") {
    const Snapshot before = snapshot();
    RawClient c(fx().daemon->endpoint());
    expect_error(c, {"DLSM/1", "ping", ok_header, "1", "2", "3", "4", "5", "6"}, "too_many_frames");
    std::vector<std::string> many{"DLSM/1", "ping", ok_header};
    for (int i = 0; i < 5000; ++i)
        many.push_back("x");
    expect_error(c, many, "too_many_frames");
    check_serving(c);
    CHECK(snapshot() == before);
}

TEST_CASE(
    "invalid model: invalid_model after the upload, the job rejected; the client refuses it first",
    "[bad]") {
    const Snapshot before = snapshot();
    RawClient c(fx().daemon->endpoint());
    const std::string model = "{\"format\": \"not a model\"}";
    const auto r =
        c.call(Type::Submit,
               submit_header(model_files(dlsm::sha256_hex(model), std::int64_t(model.size())),
                             "bad-model"));
    REQUIRE(r.type == Type::Submitted);
    const std::string job = r.header["job"];
    const auto verdict = serve_upload(c, job, {{"model.json", model}, {"particles.h5", "junk"}});
    REQUIRE(verdict);
    CHECK(verdict->type == Type::Error);
    CHECK(verdict->header["code"] == "invalid_model");
    CHECK(verdict->header["job"] == job);
    const auto st = c.call(Type::Status, {{"job", job}});
    CHECK(st.header["job"]["state"] == "rejected");
    CHECK(st.header["job"]["message"].get<std::string>().find("invalid model") !=
          std::string::npos);
    c.call(Type::Close, {{"client", "t"}, {"key", "close-bad"}, {"job", job}});

    // The client validates before it uploads anything: exit 2, no job.
    make_bar(fx().tmp.path / "broken", 100, 1);
    {
        std::ofstream(fx().tmp.path / "broken" / "model.json")
            << "{\"format\": \"dlsm-model\", \"version\": 1}";
    }
    const auto cl = run_client(
        {"submit", (fx().tmp.path / "broken").string(), "--server", fx().daemon->endpoint()},
        fx().tmp.path);
    CHECK(cl.status == 2);
    CHECK(cl.err.find("dlsm: error:") != std::string::npos);
    check_serving(c);
    CHECK(snapshot() == before);
}

TEST_CASE("scheduler options to a local-mpirun daemon: refused by the client before the upload, "
          "naming --backend slurm; a bad one refused before the daemon is asked",
          "[bad]") {
    const Snapshot before = snapshot();
    const auto r =
        run_client({"submit", (fx().tmp.path / "model").string(), "--ranks", "2", "--nodes", "2",
                    "--partition", "debug", "--server", fx().daemon->endpoint()},
                   fx().tmp.path);
    CHECK(r.status == 2);
    CHECK(r.err.find("backend local-mpirun") != std::string::npos);
    CHECK(r.err.find("--backend slurm") != std::string::npos);
    const auto bad = run_client({"submit", (fx().tmp.path / "model").string(), "--ranks", "2",
                                 "--time", "1-24", "--server", fx().daemon->endpoint()},
                                fx().tmp.path);
    CHECK(bad.status == 2);
    CHECK(bad.err.find("--time: \"1-24\" has hours 24") != std::string::npos);
    RawClient c(fx().daemon->endpoint());
    check_serving(c);
    CHECK(snapshot() == before); // no job appeared
}

TEST_CASE("unknown job id: unknown_job; a malformed id: invalid_field", "[bad]") {
    const Snapshot before = snapshot();
    RawClient c(fx().daemon->endpoint());
    call_error(c, Type::Status, {{"job", "0123456789ab"}}, "unknown_job");
    call_error(c, Type::Events, {{"job", "0123456789ab"}, {"after", 0}}, "unknown_job");
    call_error(c, Type::Manifest, {{"job", "0123456789ab"}}, "unknown_job");
    call_error(c, Type::Status, {{"job", "../../../etc"}}, "invalid_field");
    call_error(c, Type::Cancel, {{"client", "t"}, {"key", "k-unknown"}, {"job", "ffffffffffff"}},
               "unknown_job");
    const auto cl =
        run_client({"status", "0123456789ab", "--server", fx().daemon->endpoint()}, fx().tmp.path);
    CHECK(cl.status == 2);
    CHECK(cl.err.find("unknown_job") != std::string::npos);
    check_serving(c);
    CHECK(snapshot() == before);
}

TEST_CASE("path traversal, absolute paths, control characters in upload names: invalid_name",
          "[bad]") {
    const Snapshot before = snapshot();
    RawClient c(fx().daemon->endpoint());
    const std::string sha = dlsm::sha256_hex("x");
    int n = 0;
    for (const std::string& name :
         {std::string("../escape.json"), std::string("/etc/passwd"),
          std::string("sub/../../escape"),
          std::string("a\x01"
                      "b"),
          std::string("tab\tname"), std::string("nul\0byte", 8), std::string("a//b"),
          std::string("./model.json"), std::string("evil.part"), std::string("back\\slash"),
          std::string(2000, 'n')}) {
        INFO(name);
        json files = model_files(sha, 1);
        files.push_back({{"path", name}, {"size", 1}, {"sha256", sha}});
        call_error(c, Type::Submit, submit_header(files, "names-" + std::to_string(n++)),
                   "invalid_name");
    }
    CHECK(!fs::exists(fx().state() / "escape.json"));
    CHECK(!fs::exists(fx().state() / "jobs" / "escape"));
    check_serving(c);
    CHECK(snapshot() == before); // no job was created
}

TEST_CASE("upload beyond the quota: quota_exceeded; beyond the free space: no_space", "[bad]") {
    const Snapshot before = snapshot();
    RawClient c(fx().daemon->endpoint());
    // More than the disk has.
    const std::int64_t huge = std::int64_t(1) << 49;
    call_error(c, Type::Submit, submit_header(model_files(dlsm::sha256_hex("x"), huge), "space"),
               "no_space");
    // A daemon with a 1 kB quota and a real model.
    TempDir q("quota");
    Daemon small(q.path / "state", {"--quota", "1K"});
    const auto r = run_client(
        {"submit", (fx().tmp.path / "model").string(), "--server", small.endpoint()}, q.path);
    CHECK(r.status == 2);
    CHECK(r.err.find("quota_exceeded") != std::string::npos);
    CHECK(fs::is_empty(q.path / "state" / "jobs"));
    check_serving(c);
    CHECK(snapshot() == before);
}

TEST_CASE("duplicate submit: the same job again, never a second one; another request on the key: "
          "key_conflict",
          "[bad]") {
    RawClient c(fx().daemon->endpoint());
    const std::string model = "{}";
    const json h = submit_header(model_files(dlsm::sha256_hex(model), 2), "dup-key");
    const auto first = c.call(Type::Submit, h);
    REQUIRE(first.type == Type::Submitted);
    CHECK(first.header["duplicate"] == false);
    const Snapshot before = snapshot();
    RawClient other(fx().daemon->endpoint()); // a retry from a new connection
    const auto second = other.call(Type::Submit, h);
    REQUIRE(second.type == Type::Submitted);
    CHECK(second.header["job"] == first.header["job"]);
    CHECK(second.header["duplicate"] == true);
    CHECK(snapshot().jobs == before.jobs); // no second job
    call_error(other, Type::Submit,
               submit_header(model_files(dlsm::sha256_hex(model), 2), "dup-key", 2),
               "key_conflict");
    // Keyed cancel: the same key twice acts once and answers the same.
    const json ck{{"client", "test@host"}, {"key", "cancel-dup"}, {"job", first.header["job"]}};
    const auto c1 = c.call(Type::Cancel, ck);
    const auto c2 = other.call(Type::Cancel, ck);
    CHECK(c1.header["state"] == "cancelled");
    CHECK(c2.header["state"] == "cancelled");
    CHECK(c2.header["duplicate"] == true);
    c.call(Type::Close,
           {{"client", "test@host"}, {"key", "close-dup"}, {"job", first.header["job"]}});
    check_serving(c);
    CHECK(snapshot().record == before.record);
}

TEST_CASE("fetch of a file that does not exist: no_such_file; of a changed file: file_changed",
          "[bad]") {
    const Snapshot before = snapshot();
    RawClient c(fx().daemon->endpoint());
    const json base{
        {"job", fx().job}, {"offset", 0}, {"length", 10}, {"sha256", std::string(64, 'a')}};
    json h = base;
    h["path"] = "frames/frame_999999.rank_0000.h5";
    call_error(c, Type::ChunkGet, h, "no_such_file");
    h["path"] = "checkpoint/latest.json"; // exists on disk, but is not a result
    call_error(c, Type::ChunkGet, h, "no_such_file");
    h["path"] = "../job.json";
    call_error(c, Type::ChunkGet, h, "invalid_name");
    h["path"] = "run.json"; // a result, but not the version asked for
    call_error(c, Type::ChunkGet, h, "file_changed");
    check_serving(c);
    CHECK(snapshot() == before);
}

TEST_CASE("cancel of a finished job: invalid_state, the job unchanged", "[bad]") {
    const Snapshot before = snapshot();
    RawClient c(fx().daemon->endpoint());
    const auto h =
        call_error(c, Type::Cancel, {{"client", "t"}, {"key", "cancel-done"}, {"job", fx().job}},
                   "invalid_state");
    CHECK(h["message"].get<std::string>().find("completed") != std::string::npos);
    call_error(c, Type::Restart, {{"client", "t"}, {"key", "restart-done"}, {"job", fx().job}},
               "invalid_state");
    const auto cl =
        run_client({"cancel", fx().job, "--server", fx().daemon->endpoint()}, fx().tmp.path);
    CHECK(cl.status == 2);
    CHECK(cl.err.find("invalid_state") != std::string::npos);
    check_serving(c);
    CHECK(snapshot() == before);
}

TEST_CASE("events: an `after` beyond the journal is named, and no request stalls the long-polls",
          "[bad]") {
    const Snapshot before = snapshot();
    RawClient c(fx().daemon->endpoint());
    const std::int64_t huge = std::numeric_limits<std::int64_t>::max();
    // At once (wait_ms 0) and as a long-poll: both refused by name, neither parked.
    for (const std::int64_t wait : {0, 20000}) {
        const auto h =
            call_error(c, Type::Events, {{"job", fx().job}, {"after", huge}, {"wait_ms", wait}},
                       "invalid_field");
        CHECK(h.value("field", std::string()) == "header.after");
        CHECK(h.value("message", std::string()).find(std::to_string(huge)) != std::string::npos);
    }
    // Everyone else's long-poll is still answered: from the start, and at the end (by its
    // deadline).
    const auto all = c.call(Type::Events, {{"job", fx().job}, {"after", 0}, {"wait_ms", 1000}});
    REQUIRE(all.type == Type::EventList);
    const std::int64_t last = all.header["last"].get<std::int64_t>();
    CHECK(last > 0);
    RawClient other(fx().daemon->endpoint());
    const auto tail =
        other.call(Type::Events, {{"job", fx().job}, {"after", last}, {"wait_ms", 300}});
    REQUIRE(tail.type == Type::EventList);
    CHECK(tail.header["events"].empty());
    call_error(c, Type::Events, {{"job", fx().job}, {"after", last + 1}}, "invalid_field");
    check_serving(c);
    CHECK(snapshot() == before);
}

// A particles.h5 found by tests/fuzz on which libhdf5 1.10.8 itself spins (docs/FUZZING.md)
// (reading the `format` attribute): the validator's deadline, scaled to the model's size, ends it;
// the job is rejected saying so, and the next upload is checked as usual.
TEST_CASE(
    "a model that hangs libhdf5: rejected at the validator's deadline, the next model checked",
    "[bad]") {
    TempDir tmp{"hang"};
    make_bar(tmp.path / "model", 100, 1, 1.0);
    Daemon d(tmp.path / "state", {"--validate-timeout", "1s"});
    RawClient c(d.endpoint());
    const std::string model = file_bytes(tmp.path / "model" / "model.json");
    const std::string good = file_bytes(tmp.path / "model" / "particles.h5");
    const std::string hang = file_bytes(fs::path(DLSM_LIBHDF5_DEFECTS) / "h5hg-read-loop.h5");
    REQUIRE(hang.size() > 1000);
    const auto submit = [&](const std::string& particles, const std::string& key) {
        json files = json::array(
            {{{"path", "model.json"}, {"size", model.size()}, {"sha256", dlsm::sha256_hex(model)}},
             {{"path", "particles.h5"},
              {"size", particles.size()},
              {"sha256", dlsm::sha256_hex(particles)}}});
        const auto r = c.call(Type::Submit, submit_header(files, key));
        REQUIRE(r.type == Type::Submitted);
        return r.header["job"].get<std::string>();
    };
    const std::string bad = submit(hang, "hang");
    const auto verdict =
        serve_upload(c, bad, {{"model.json", model}, {"particles.h5", hang}}, seconds(20));
    REQUIRE(verdict);
    CHECK(verdict->header.value("code", std::string()) == "invalid_model");
    const auto st = c.call(Type::Status, {{"job", bad}});
    CHECK(st.header["job"]["state"] == "rejected");
    CHECK(st.header["job"]["message"].get<std::string>().find("took more than 1 s") !=
          std::string::npos);
    // The helper was replaced: a good model is accepted.
    const std::string ok = submit(good, "good");
    const auto next =
        serve_upload(c, ok, {{"model.json", model}, {"particles.h5", good}}, seconds(20));
    REQUIRE(next);
    CHECK(next->type == Type::UploadDone);
    const auto st2 = c.call(Type::Status, {{"job", ok}});
    CHECK(st2.header["job"]["state"] != "rejected");
    REQUIRE(d.alive());
}
