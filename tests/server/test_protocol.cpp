// The message layer of the protocol (common/protocol*.hpp): grammar, limits and their error
// codes in the documented order, header reading, upload names, manifests, the receiver's
// window, the job state table and the solver command.
#include <algorithm>

#include <catch2/catch.hpp>

#include "dlsm/base/hash.hpp"
#include "dlsm/protocol/protocol.hpp"
#include "dlsm/protocol/protocol_job.hpp"
#include "dlsm/protocol/protocol_names.hpp"
#include "dlsm/protocol/protocol_transfer.hpp"

using namespace dlsm::protocol;
using nlohmann::json;

namespace {

Code code_of(const std::function<void()>& f) {
    try {
        f();
    } catch (const ProtocolError& e) {
        return e.code();
    }
    FAIL("no ProtocolError");
    return Code::Internal;
}

Frames frames(std::string tag, std::string type, std::string header,
              std::vector<std::string> payload = {}) {
    Frames f{std::move(tag), std::move(type), std::move(header)};
    for (auto& p : payload)
        f.push_back(std::move(p));
    return f;
}

json submit_header() {
    return {{"req", 1},
            {"client", "me@host"},
            {"key", "k1"},
            {"name", "bar"},
            {"spec", {{"ranks", 2}, {"threads", 1}}},
            {"files",
             {{{"path", "model.json"}, {"size", 10}, {"sha256", std::string(64, 'a')}},
              {{"path", "particles.h5"}, {"size", 20}, {"sha256", std::string(64, 'b')}}}}};
}

} // namespace

TEST_CASE("encode and decode round-trip a message with a payload", "[protocol]") {
    Message m(Type::Chunk, {{"req", 7}, {"path", "frames/a.h5"}}, {std::string("\0\1\2binary", 9)});
    const Frames f = encode(m);
    REQUIRE(f.size() == 4);
    CHECK(f[0] == "DLSM/1");
    CHECK(f[1] == "chunk");
    const Message d = decode(f);
    CHECK(d.type == Type::Chunk);
    CHECK(d.header["path"] == "frames/a.h5");
    REQUIRE(d.payload.size() == 1);
    CHECK(d.payload[0] == m.payload[0]);
    CHECK(request_id_of(d.header) == 7u);
}

TEST_CASE("decode refuses what breaks the grammar, with the documented codes", "[protocol]") {
    const std::string ok = R"({"req":1})";
    CHECK(code_of([&] { decode({"DLSM/1", "ping"}); }) == Code::Malformed);
    CHECK(code_of([&] { decode(frames("HTTP/1.1", "ping", ok)); }) == Code::Malformed);
    CHECK(code_of([&] { decode(frames("DLSM/", "ping", ok)); }) == Code::Malformed);
    CHECK(code_of([&] { decode(frames("DLSM/2", "ping", ok)); }) == Code::UnsupportedVersion);
    CHECK(code_of([&] { decode(frames("DLSM/1", "Ping!", ok)); }) == Code::Malformed);
    CHECK(code_of([&] { decode(frames("DLSM/1", "frobnicate", ok)); }) == Code::UnknownType);
    CHECK(code_of([&] { decode(frames("DLSM/1", "ping", "{not json")); }) == Code::Malformed);
    CHECK(code_of([&] { decode(frames("DLSM/1", "ping", "[1,2]")); }) == Code::Malformed);
    CHECK(code_of([&] { decode(frames("DLSM/1", "ping", "{\"a\":\"\xff\xfe\"}")); }) ==
          Code::Malformed);
    CHECK(code_of([&] {
              decode(frames("DLSM/1", "ping", std::string(kMaxHeaderBytes + 1, ' ')));
          }) == Code::HeaderTooLarge);
    CHECK(code_of([&] {
              decode(frames("DLSM/1", "ping", ok, {std::string(kMaxFrameBytes + 1, 'x')}));
          }) == Code::FrameTooLarge);
    CHECK(code_of([&] {
              decode(frames("DLSM/1", "ping", ok, std::vector<std::string>(6, "x")));
          }) == Code::TooManyFrames);
    CHECK_NOTHROW(decode(frames("DLSM/1", "ping", ok, std::vector<std::string>(5, "x"))));
    // Nesting beyond the limit.
    std::string deep = "{\"a\":" + std::string(20, '[') + std::string(20, ']') + "}";
    CHECK(code_of([&] { decode(frames("DLSM/1", "ping", deep)); }) == Code::Malformed);
    // The order is the documented one: frame count before the version.
    CHECK(code_of([&] {
              decode(frames("DLSM/2", "ping", ok, std::vector<std::string>(9, "x")));
          }) == Code::TooManyFrames);
    // The error header names the supported versions.
    try {
        decode(frames("DLSM/2", "ping", ok));
    } catch (const ProtocolError& e) {
        const json h = error_header(e, 3);
        CHECK(h["code"] == "unsupported_version");
        CHECK(h["supported"] == json::array({1}));
        CHECK(h["req"] == 3);
    }
}

TEST_CASE("encode refuses to build a message beyond the limits", "[protocol]") {
    CHECK(code_of([] {
              encode(Message(Type::Ping, {{"x", std::string(kMaxHeaderBytes, 'a')}}));
          }) == Code::Internal);
    CHECK(code_of([] {
              encode(Message(Type::Chunk, json::object(), {std::string(kMaxFrameBytes + 1, 'a')}));
          }) == Code::Internal);
}

TEST_CASE("every code and type has a stable name", "[protocol]") {
    for (const char* c :
         {"malformed",       "unsupported_version", "unknown_type",   "header_too_large",
          "frame_too_large", "too_many_frames",     "invalid_field",  "invalid_name",
          "invalid_model",   "checksum_mismatch",   "quota_exceeded", "no_space",
          "exceeds_limits",  "unknown_job",         "invalid_state",  "key_conflict",
          "no_such_file",    "file_changed",        "busy",           "unauthorized",
          "internal"}) {
        const auto code = code_from_string(c);
        REQUIRE(code);
        CHECK(std::string(to_string(*code)) == c);
    }
    CHECK(is_request(Type::Submit));
    CHECK_FALSE(is_request(Type::Pong));
    CHECK(type_from_string("chunk_get") == Type::ChunkGet);
}

TEST_CASE("HeaderReader checks presence, types, ranges and unknown fields", "[protocol]") {
    const json h{{"n", 5}, {"s", "abc"}, {"b", true}, {"f", 1.5}, {"extra", 1}};
    HeaderReader r(h);
    CHECK(r.integer("n", 0, 10) == 5);
    CHECK(r.string("s", 1, 3) == "abc");
    CHECK(r.boolean("b"));
    CHECK(code_of([&] { r.integer("n", 6, 10); }) == Code::InvalidField);
    CHECK(code_of([&] { r.integer("f", 0, 10); }) == Code::InvalidField);
    CHECK(code_of([&] { r.string("s", 4, 10); }) == Code::InvalidField);
    CHECK(code_of([&] { r.integer("missing", 0, 1); }) == Code::InvalidField);
    try {
        r.finish();
        FAIL("unknown field accepted");
    } catch (const ProtocolError& e) {
        CHECK(e.code() == Code::InvalidField);
        CHECK(e.field() == "header.extra");
    }
    CHECK_NOTHROW(HeaderReader(h, "header", true).finish());
}

TEST_CASE("upload names: relative UTF-8 paths without tricks", "[protocol][names]") {
    for (const char* good :
         {"model.json", "particles.h5", "sub/dir/file.txt", "ünïcode/файл", "a..b", ".hidden"}) {
        INFO(good);
        CHECK_NOTHROW(check_upload_name(good, "f"));
    }
    const std::vector<std::string> bad{
        "",
        "/etc/passwd",
        "../x",
        "a/../b",
        "a/./b",
        ".",
        "..",
        "a//b",
        "a/",
        "a\\b",
        "a\001b",
        std::string("a\0b", 3),
        "bad\x7f",
        "\xc3\x28",
        "\xed\xa0\x80",
        "x.part",
        "d/y.part",
        std::string(1025, 'a'),
        std::string(256, 'b'),
        "\xc2\x85next-line",
    };
    for (const auto& b : bad) {
        INFO(b);
        CHECK(code_of([&] { check_upload_name(b, "files[0].path"); }) == Code::InvalidName);
    }
    std::string deep;
    for (int i = 0; i < 33; ++i)
        deep += "d/";
    deep += "f";
    CHECK(code_of([&] { check_upload_name(deep, "f"); }) == Code::InvalidName);
    CHECK(is_job_id("0123456789ab"));
    CHECK_FALSE(is_job_id("0123456789AB"));
    CHECK_FALSE(is_job_id("../../../etc"));
    CHECK(code_of([] { check_key("a key", "key"); }) == Code::InvalidField);
    CHECK_NOTHROW(check_key("user@host:1.2_x-y", "key"));
    CHECK(code_of([] { check_job_name("tab\there", "name"); }) == Code::InvalidField);
}

TEST_CASE("manifests: names checked, duplicates and file/folder clashes refused",
          "[protocol][transfer]") {
    const std::string h(64, 'c');
    const json ok = json::array({{{"path", "a/b"}, {"size", 3}, {"sha256", h}},
                                 {{"path", "c"}, {"size", 0}, {"sha256", h}}});
    CHECK(parse_manifest(ok, "files", 10, true).size() == 2);
    CHECK(code_of([&] {
              parse_manifest(json::array({{{"path", "../a"}, {"size", 1}, {"sha256", h}}}), "files",
                             10, true);
          }) == Code::InvalidName);
    CHECK(code_of([&] {
              parse_manifest(json::array({{{"path", "a"}, {"size", 1}, {"sha256", h}},
                                          {{"path", "a"}, {"size", 1}, {"sha256", h}}}),
                             "files", 10, true);
          }) == Code::InvalidName);
    CHECK(code_of([&] {
              parse_manifest(json::array({{{"path", "a"}, {"size", 1}, {"sha256", h}},
                                          {{"path", "a/b"}, {"size", 1}, {"sha256", h}}}),
                             "files", 10, true);
          }) == Code::InvalidName);
    CHECK(code_of([&] {
              parse_manifest(json::array({{{"path", "a"}, {"size", -1}, {"sha256", h}}}), "files",
                             10, true);
          }) == Code::InvalidField);
    CHECK(code_of([&] {
              parse_manifest(json::array({{{"path", "a"}, {"size", 1}, {"sha256", "xyz"}}}),
                             "files", 10, true);
          }) == Code::InvalidField);
    CHECK(code_of([&] { parse_manifest(ok, "files", 1, true); }) == Code::InvalidField);
}

TEST_CASE("the receiver's window: bounded, in order, resumable, gap-safe", "[protocol][transfer]") {
    TransferWindow w(3, 10);
    const auto f0 = w.add("a", 25, 0);
    const auto f1 = w.add("b", 12, 5); // resumed: 5 bytes held
    std::vector<TransferWindow::Request> sent;
    while (auto r = w.next())
        sent.push_back(*r);
    REQUIRE(sent.size() == 3); // the window is full
    CHECK(sent[0].offset == 0);
    CHECK(sent[1].offset == 10);
    CHECK(sent[2].offset == 20);
    CHECK(sent[2].length == 5);
    CHECK(w.accept(f0, 0, 10) == TransferWindow::Accept::Ok);
    CHECK(w.accept(f0, 0, 10) == TransferWindow::Accept::Unexpected); // duplicate
    auto r = w.next();
    REQUIRE(r);
    CHECK(r->file == f1);
    CHECK(r->offset == 5); // resumed from what is held
    CHECK(r->length == 7);
    // A gap: chunk 20 arrives, 10 never did: dropped and asked again from 10.
    CHECK(w.accept(f0, 20, 5) == TransferWindow::Accept::Gap);
    CHECK(w.received(f0) == 10);
    r = w.next();
    REQUIRE(r);
    CHECK(r->file == f0);
    CHECK(r->offset == 10);
    CHECK(w.accept(f0, 10, 9) == TransferWindow::Accept::Unexpected); // wrong length
    w.reset_in_flight();
    CHECK(w.in_flight() == 0);
    // Drain everything.
    while (!w.all_done()) {
        auto q = w.next();
        REQUIRE(q);
        CHECK(w.accept(q->file, q->offset, q->length) == TransferWindow::Accept::Ok);
    }
    CHECK(w.bytes_received() == 37);
    CHECK(w.file_done(f1));
    // Abandon: a refused file no longer holds the window.
    TransferWindow v(2, 4);
    const auto g = v.add("x", 100);
    v.add("y", 4);
    v.next();
    v.next();
    v.abandon(g);
    CHECK(v.in_flight() == 0);
    auto q = v.next();
    REQUIRE(q);
    CHECK(v.path(q->file) == "y");
}

TEST_CASE("job states: the transition table, terminal states final", "[protocol][jobs]") {
    using S = JobState;
    const S all[] = {S::Uploading, S::Queued, S::Starting,  S::Running, S::Cancelling,
                     S::Completed, S::Failed, S::Cancelled, S::Rejected};
    for (S from : all) {
        REQUIRE(job_state_from_string(to_string(from)) == from);
        for (S to : all) {
            if (is_terminal(from))
                CHECK_FALSE(can_transition(from, to));
        }
    }
    CHECK(can_transition(S::Uploading, S::Queued));
    CHECK(can_transition(S::Running, S::Cancelling));
    CHECK(can_transition(S::Cancelling, S::Cancelled));
    CHECK_FALSE(can_transition(S::Queued, S::Running)); // always through starting
    CHECK_FALSE(can_transition(S::Cancelling, S::Running));
    CHECK(can_restart(S::Failed));
    CHECK(can_restart(S::Cancelled));
    CHECK_FALSE(can_restart(S::Completed));
    CHECK_FALSE(can_restart(S::Running));
    CHECK(holds_cores(S::Cancelling));
    CHECK_FALSE(holds_cores(S::Queued));
}

TEST_CASE("submit requests are read strictly and fingerprinted without the key",
          "[protocol][jobs]") {
    const SubmitRequest q = parse_submit(submit_header());
    CHECK(q.spec.ranks == 2);
    CHECK(q.files.size() == 2);
    json other = submit_header();
    other["key"] = "k2";
    CHECK(fingerprint(parse_submit(other)) == fingerprint(q));
    other["spec"]["ranks"] = 3;
    CHECK(fingerprint(parse_submit(other)) != fingerprint(q));
    json h = submit_header();
    h["spec"]["decomp"] = {1, 1, 3};
    CHECK(code_of([&] { parse_submit(h); }) == Code::InvalidField); // 3 subdomains, 2 ranks
    h = submit_header();
    h["files"].erase(1);
    CHECK(code_of([&] { parse_submit(h); }) == Code::InvalidField); // particles.h5 missing
    h = submit_header();
    h["files"][0]["path"] = "/etc/passwd";
    CHECK(code_of([&] { parse_submit(h); }) == Code::InvalidName);
    h = submit_header();
    h["surprise"] = 1;
    CHECK(code_of([&] { parse_submit(h); }) == Code::InvalidField);
    h = submit_header();
    h["spec"]["ranks"] = 0;
    CHECK(code_of([&] { parse_submit(h); }) == Code::InvalidField);
}

TEST_CASE("the solver command is an argv vector with the job's ranks, threads and grid",
          "[protocol][jobs]") {
    SolverCommand c{"/usr/bin/mpirun", "/opt/dlsm-solve", {"--mca", "btl", "self,vader"}};
    JobSpec s;
    s.ranks = 4;
    s.threads = 2;
    s.decomposition = std::array<int, 3>{2, 2, 1};
    const auto argv = solver_argv(c, s, "/in dir", "/out", true, true);
    const std::vector<std::string> want{"/usr/bin/mpirun",
                                        "-np",
                                        "4",
                                        "--oversubscribe",
                                        "--bind-to",
                                        "none",
                                        "--mca",
                                        "btl",
                                        "self,vader",
                                        "/opt/dlsm-solve",
                                        "/in dir",
                                        "-o",
                                        "/out",
                                        "--threads",
                                        "2",
                                        "--decomp",
                                        "2x2x1",
                                        "--restart",
                                        "-q"};
    CHECK(argv == want);
}

// Found by tests/fuzz (fuzz_protocol, fuzz_header): a refusal quoting an untrusted key or
// token in full made an error reply larger than kMaxHeaderBytes, which encode() refuses, so
// the daemon sent no answer at all. Untrusted text in messages is shortened.
namespace {

// The refusal of `f`, which must be a ProtocolError whose error reply encodes.
ProtocolError refusal_of(const std::function<void()>& f) {
    try {
        f();
    } catch (const ProtocolError& e) {
        CHECK_NOTHROW(encode(Message(Type::Error, error_header(e, 7))));
        return e;
    }
    FAIL("no ProtocolError");
    return ProtocolError(Code::Internal, "");
}

} // namespace

TEST_CASE("an unknown field with a huge name is refused with a short message that encodes",
          "[protocol][fuzz]") {
    const std::string key(40000, 'k');
    const json h{{"req", 1}, {key, 1}};
    const ProtocolError e = refusal_of([&] {
        HeaderReader r(h);
        r.integer("req", 0, 10);
        r.finish();
    });
    CHECK(e.code() == Code::InvalidField);
    CHECK(std::string(e.what()).size() < 300);
    CHECK(e.field().size() < 300);
    CHECK(e.field().rfind("header.kkkk", 0) == 0);
    CHECK_THAT(e.what(), Catch::Matchers::Contains("unknown field"));
    // Short names are still shown in full.
    const ProtocolError small = refusal_of([&] { HeaderReader(json{{"extra", 1}}).finish(); });
    CHECK(small.field() == "header.extra");
    CHECK(std::string(small.what()) == "header.extra: unknown field");
}

TEST_CASE("an accessor asked for a huge key names it shortened", "[protocol][fuzz]") {
    // Found by fuzz_header (tests/fuzz/regressions/header/long-key-in-field-path): the field path
    // of a type or range error quoted the whole key.
    const std::string key(2000, 'k');
    const json h{{key, "text"}};
    const ProtocolError e = refusal_of([&] { HeaderReader(h).integer(key.c_str(), 0, 10); });
    CHECK(e.code() == Code::InvalidField);
    CHECK(std::string(e.what()).size() < 300);
    CHECK(e.field().size() < 300);
    CHECK(e.field().rfind("header.kkkk", 0) == 0);
    // The reader's own short keys are shown whole.
    const ProtocolError small = refusal_of([&] {
        HeaderReader(json{{"req", "x"}}).integer("req", 0, 10);
    });
    CHECK(small.field() == "header.req");
}

TEST_CASE("a header that is not JSON is refused with a short message even when a token is long",
          "[protocol][fuzz]") {
    // An unterminated string token of 65,000 bytes: nlohmann quotes the whole token.
    const std::string header = "{\"" + std::string(65000, 'k') + "\x01\"}";
    REQUIRE(header.size() <= kMaxHeaderBytes);
    const ProtocolError e = refusal_of([&] { decode(frames("DLSM/1", "ping", header)); });
    CHECK(e.code() == Code::Malformed);
    CHECK(std::string(e.what()).size() < 1000);
    CHECK_THAT(e.what(), Catch::Matchers::Contains("the header is not valid JSON"));
}

// The scheduler part of a job's spec (SchedulerSpec, issue 22): each field's forms, refusals
// that name the field and quote the value, and specs without it serialised as before.
namespace {

json spec_with(const json& extra) {
    json j{{"ranks", 4}, {"threads", 2}};
    for (const auto& [k, v] : extra.items())
        j[k] = v;
    return j;
}

// The refusal of job_spec_from_json(spec_with(extra)): InvalidField naming `field` (the path),
// its message containing `field` and each of `contains`.
void refused(const json& extra, const std::string& field,
             const std::vector<std::string>& contains = {}) {
    INFO(extra.dump());
    const ProtocolError e = refusal_of([&] { job_spec_from_json(spec_with(extra), "spec", true); });
    CHECK(e.code() == Code::InvalidField);
    CHECK(e.field() == field);
    CHECK_THAT(e.what(), Catch::Matchers::StartsWith(field + ": "));
    for (const auto& c : contains)
        CHECK_THAT(e.what(), Catch::Matchers::Contains(c));
    CHECK(std::string(e.what()).size() < 400);
}

SchedulerSpec scheduler_of(const json& extra) {
    return job_spec_from_json(spec_with(extra), "spec", true).scheduler;
}

} // namespace

TEST_CASE("wall times: Slurm's six formats, every part range-checked", "[protocol][scheduler]") {
    const std::vector<std::pair<std::string, std::int64_t>> good{
        {"30", 30 * 60},
        {"90", 90 * 60}, // minutes alone may exceed 59
        {"5:30", 5 * 60 + 30},
        {"120:00", 120 * 60},
        {"1:30:00", 5400},
        {"48:00:00", 48 * 3600}, // a leading hour part may exceed 23
        {"0:00:01", 1},
        {"2-0", 2 * 86400},
        {"1-12", 86400 + 12 * 3600},
        {"1-12:30", 86400 + 12 * 3600 + 30 * 60},
        {"1-12:30:15", 86400 + 12 * 3600 + 30 * 60 + 15},
        {"0-0:0:1", 1},
        {"366-0", kMaxWallTimeS},
        {"0527040", kMaxWallTimeS}, // leading zeros; minutes
    };
    for (const auto& [t, s] : good) {
        INFO(t);
        CHECK(parse_wall_time(t, "spec.time") == s);
    }
    const std::vector<std::pair<std::string, std::string>> bad{
        {"", "is not a wall time"},
        {"0", "out of range"},
        {"0:0:0", "out of range"},
        {"366-0:0:1", "out of range"},
        {"527041", "out of range"},
        {"5:60", "seconds 60"},
        {"1:60:00", "minutes 60"},
        {"1:00:60", "seconds 60"},
        {"1-24", "hours 24"},
        {"1-0:60", "minutes 60"},
        {"1-0:0:60", "seconds 60"},
        {"1:2:3:4", "is not a wall time"},
        {"1-2-3", "is not a wall time"},
        {"-1", "is not a wall time"},
        {"1-", "is not a wall time"},
        {":30", "is not a wall time"},
        {"1::0", "is not a wall time"},
        {"+5", "is not a wall time"},
        {" 5", "is not a wall time"},
        {"5m", "is not a wall time"},
        {"1.5", "is not a wall time"},
        {"INFINITE", "is not a wall time"},
        {"UNLIMITED", "is not a wall time"},
        {"1000000000", "is not a wall time"}, // more than 9 digits in a part
        {"99999999999999999999:0", "is not a wall time"},
    };
    for (const auto& [t, why] : bad) {
        INFO(t);
        try {
            parse_wall_time(t, "--time");
            FAIL("accepted");
        } catch (const ProtocolError& e) {
            CHECK(e.code() == Code::InvalidField);
            CHECK(e.field() == "--time");
            CHECK_THAT(e.what(), Catch::Matchers::StartsWith("--time: \"" + t + "\" "));
            CHECK_THAT(e.what(), Catch::Matchers::Contains(why));
        }
    }
    CHECK(format_wall_time(1) == "0:00:01");
    CHECK(format_wall_time(1800) == "0:30:00");
    CHECK(format_wall_time(86400 + 3 * 3600 + 4 * 60 + 5) == "1-03:04:05");
    CHECK(format_wall_time(kMaxWallTimeS) == "366-00:00:00");
}

TEST_CASE("scheduler fields: accepted forms", "[protocol][scheduler]") {
    CHECK(scheduler_of(json::object()).empty());
    CHECK(scheduler_of({{"nodes", 1}}).nodes == 1);
    CHECK(scheduler_of({{"nodes", 4}}).nodes == 4); // = ranks
    const SchedulerSpec t = scheduler_of({{"time", "1-00:30"}});
    CHECK(t.time == "1-00:30");
    CHECK(t.time_s == 86400 + 1800);
    for (const char* name : {"debug", "a", "gpu.v100_x-1", "debug,batch", "A9"}) {
        INFO(name);
        CHECK(scheduler_of({{"partition", name}}).partition == name);
        CHECK(scheduler_of({{"account", name}}).account == name);
        CHECK(scheduler_of({{"qos", name}}).qos == name);
    }
    CHECK(scheduler_of({{"partition", std::string(64, 'p')}}).partition.size() == 64);
    for (const char* mem : {"0", "2048", "4G", "512M", "1T", "100K", "123456789G"}) {
        INFO(mem);
        CHECK(scheduler_of({{"mem_per_cpu", mem}}).mem_per_cpu == mem);
    }
    CHECK(scheduler_of({{"continue", 0}}).continues == 0);
    CHECK(scheduler_of({{"continue", kMaxContinues}}).continues == kMaxContinues);
    const SchedulerSpec o = scheduler_of(
        {{"sbatch", {{"exclusive", ""}, {"constraint", "ib&avx2"}, {"gres", "gpu:1"}}}});
    CHECK(o.options == std::map<std::string, std::string>{
                           {"exclusive", ""}, {"constraint", "ib&avx2"}, {"gres", "gpu:1"}});
    CHECK(scheduler_of({{"sbatch", json::object()}}).options.empty());
}

TEST_CASE("scheduler fields: refused forms name the field and quote the value",
          "[protocol][scheduler]") {
    refused({{"nodes", 0}}, "spec.nodes", {"[1, 4096]"});
    refused({{"nodes", 5}}, "spec.nodes", {"5 nodes for 4 ranks"});
    refused({{"nodes", "2"}}, "spec.nodes", {"integer"});
    refused({{"time", "25:61"}}, "spec.time", {"\"25:61\"", "seconds 61"});
    refused({{"time", "1-25"}}, "spec.time", {"\"1-25\"", "hours 25"});
    refused({{"time", 30}}, "spec.time", {"must be a string"});
    for (const char* key : {"partition", "account", "qos"}) {
        const std::string f = std::string("spec.") + key;
        refused({{key, ""}}, f, {"\"\"", "is not a Slurm name"});
        refused({{key, "-debug"}}, f, {"\"-debug\"", "not starting with '-'"});
        refused({{key, "de bug"}}, f, {"\"de bug\""});
        refused({{key, "debug;rm -rf /"}}, f, {"\"debug;rm -rf /\""});
        refused({{key, "d\u00e9bug"}}, f, {"\"d\\xc3\\xa9bug\""});
        refused({{key, "a\nb"}}, f, {"\"a\\x0ab\""});
        refused({{key, std::string(65, 'p')}}, f, {"1 to 64"});
        refused({{key, 1}}, f, {"must be a string"});
    }
    for (const char* mem : {"", "G", "4GB", "4g", "-1", "1.5G", "1234567890", "4 G", "0x10"})
        refused({{"mem_per_cpu", mem}}, "spec.mem_per_cpu",
                {"\"" + std::string(mem) + "\"", "is not a memory size"});
    refused({{"continue", -1}}, "spec.continue", {"[0, 100]"});
    refused({{"continue", kMaxContinues + 1}}, "spec.continue", {"[0, 100]"});
    refused({{"sbatch", "--exclusive"}}, "spec.sbatch", {"must be an object"});
    refused({{"sbatch", {{"--exclusive", ""}}}}, "spec.sbatch", {"\"--exclusive\"", "without"});
    refused({{"sbatch", {{"Exclusive", ""}}}}, "spec.sbatch", {"\"Exclusive\""});
    refused({{"sbatch", {{"1x", ""}}}}, "spec.sbatch", {"\"1x\""});
    refused({{"sbatch", {{"gres=gpu", ""}}}}, "spec.sbatch", {"\"gres=gpu\""});
    refused({{"sbatch", {{"", ""}}}}, "spec.sbatch", {"\"\""});
    refused({{"sbatch", {{std::string(33, 'a'), ""}}}}, "spec.sbatch", {"1 to 32"});
    refused({{"sbatch", {{"time", "1:00"}}}}, "spec.sbatch", {"\"time\"", "--time"});
    refused({{"sbatch", {{"ntasks", "8"}}}}, "spec.sbatch", {"\"ntasks\"", "--ranks"});
    refused({{"sbatch", {{"cpus-per-task", "8"}}}}, "spec.sbatch", {"--threads"});
    refused({{"sbatch", {{"output", "/etc/x"}}}}, "spec.sbatch", {"\"output\"", "daemon"});
    refused({{"sbatch", {{"constraint", "a\nb"}}}}, "spec.sbatch.constraint", {"\"a\\x0ab\""});
    refused({{"sbatch", {{"constraint", std::string(257, 'c')}}}}, "spec.sbatch.constraint",
            {"0 to 256"});
    refused({{"sbatch", {{"exclusive", true}}}}, "spec.sbatch.exclusive", {"must be a string"});
    json many = json::object();
    for (int i = 0; i < int(kMaxSbatchOptions) + 1; ++i)
        many["opt" + std::to_string(i)] = "";
    refused({{"sbatch", many}}, "spec.sbatch", {"at most 32"});
    // Unknown keys: refused strictly (requests), ignored leniently (a newer daemon's job.json).
    refused({{"node", 2}}, "spec.node", {"unknown field"});
    CHECK(job_spec_from_json(spec_with({{"node", 2}}), "job.spec", false).scheduler.empty());
}

TEST_CASE("a spec without scheduler fields serialises exactly as before them; with them it "
          "round-trips",
          "[protocol][scheduler]") {
    // The JSON and fingerprint of a spec from before issue 22 (stored job.json files and the
    // idempotency of retried submits depend on both).
    JobSpec old;
    old.ranks = 2;
    CHECK(to_json(old).dump() == R"({"ranks":2,"threads":1})");
    old.decomposition = std::array<int, 3>{1, 1, 2};
    CHECK(to_json(old).dump() == R"({"decomp":[1,1,2],"ranks":2,"threads":1})");
    const SubmitRequest q = parse_submit(submit_header());
    CHECK(fingerprint(q) ==
          dlsm::sha256_hex(R"({"files":[{"path":"model.json","sha256":")" + std::string(64, 'a') +
                           R"(","size":10},{"path":"particles.h5","sha256":")" +
                           std::string(64, 'b') +
                           R"(","size":20}],"name":"bar","spec":{"ranks":2,"threads":1}})"));

    JobSpec s;
    s.ranks = 8;
    s.threads = 2;
    s.scheduler.nodes = 2;
    s.scheduler.time = "0:30:00";
    s.scheduler.partition = "debug";
    s.scheduler.account = "proj-1";
    s.scheduler.qos = "normal";
    s.scheduler.mem_per_cpu = "2G";
    s.scheduler.continues = 3;
    s.scheduler.options = {{"exclusive", ""}, {"constraint", "ib"}};
    const json j = to_json(s);
    CHECK(j == json::parse(R"({"ranks":8,"threads":2,"nodes":2,"time":"0:30:00",
        "partition":"debug","account":"proj-1","qos":"normal","mem_per_cpu":"2G","continue":3,
        "sbatch":{"exclusive":"","constraint":"ib"}})"));
    const JobSpec back = job_spec_from_json(j, "spec", true);
    CHECK(back.ranks == 8);
    CHECK(back.threads == 2);
    CHECK(back.scheduler.nodes == 2);
    CHECK(back.scheduler.time == "0:30:00");
    CHECK(back.scheduler.time_s == 1800); // derived
    CHECK(back.scheduler.partition == "debug");
    CHECK(back.scheduler.account == "proj-1");
    CHECK(back.scheduler.qos == "normal");
    CHECK(back.scheduler.mem_per_cpu == "2G");
    CHECK(back.scheduler.continues == 3);
    CHECK(back.scheduler.options == s.scheduler.options);
    CHECK(to_json(back) == j);
    CHECK_FALSE(j.contains("time_s")); // derived, never sent
    // Each field alone appears alone, and changes the fingerprint.
    json h = submit_header();
    h["spec"]["partition"] = "debug";
    const SubmitRequest with = parse_submit(h);
    CHECK(to_json(with.spec).dump() == R"({"partition":"debug","ranks":2,"threads":1})");
    CHECK(fingerprint(with) != fingerprint(q));
    // "continue": 0 is the default: read, and not written back.
    h = submit_header();
    h["spec"]["continue"] = 0;
    CHECK(fingerprint(parse_submit(h)) == fingerprint(q));
}

TEST_CASE("scheduler fields: long and odd strings are refused with short messages, no crash",
          "[protocol][scheduler][fuzz]") {
    const std::vector<std::string> odd{
        std::string(60000, '1'),
        std::string(60000, 'p'),
        std::string(1000, '-'),
        std::string("deb\0ug", 6),
        "\xff\xfe",
        "\xc3",
        std::string(30000, ':'),
        std::string(30000, '1') + "-1",
        "1-" + std::string(30000, '1'),
        "\x1b[31mred",
        "$(reboot)",
        "`id`",
    };
    for (const auto& s : odd) {
        INFO(s.substr(0, 20));
        json spec = spec_with(json::object());
        for (const char* key : {"time", "partition", "account", "qos", "mem_per_cpu"}) {
            json one = spec;
            one[key] = s; // nlohmann keeps invalid UTF-8 until dump()
            const ProtocolError e = refusal_of([&] { job_spec_from_json(one, "spec", true); });
            CHECK(e.code() == Code::InvalidField);
            CHECK(e.field() == std::string("spec.") + key);
            CHECK(std::string(e.what()).size() < 400);
        }
        json name = spec;
        name["sbatch"] = {{s, ""}};
        const ProtocolError en = refusal_of([&] { job_spec_from_json(name, "spec", true); });
        CHECK(std::string(en.what()).size() < 400);
        CHECK(en.field().size() < 100);
        json value = spec;
        value["sbatch"] = {{"constraint", s}};
        if (s.size() <= kMaxSbatchValueBytes &&
            std::all_of(s.begin(), s.end(), [](char c) { return c >= 0x20 && c < 0x7f; })) {
            CHECK(scheduler_of({{"sbatch", {{"constraint", s}}}}).options.at("constraint") == s);
        } else {
            const ProtocolError ev = refusal_of([&] { job_spec_from_json(value, "spec", true); });
            CHECK(ev.field() == "spec.sbatch.constraint");
            CHECK(std::string(ev.what()).size() < 400);
        }
    }
}
