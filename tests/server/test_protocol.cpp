// The message layer of the protocol (common/protocol*.hpp): grammar, limits and their error
// codes in the documented order, header reading, upload names, manifests, the receiver's
// window, the job state table and the solver command.
#include <catch2/catch.hpp>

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
