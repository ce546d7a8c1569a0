// Limits that protect dlsmd from its clients (docs/PROTOCOL.md, "Limits that protect the daemon"),
// each against a real daemon on tcp://127.0.0.1:*:
//   [reply-window]  a client that asks for chunks and never reads them is refused (`busy`) once
//                   the replies the daemon holds for it (per connection, per user) reach the
//                   limit; the daemon's memory stays bounded; normal clients are served after;
//   [job-limits]    jobs per user (in total, waiting) are limited (`quota_exceeded`);
//   [fd]            idle jobs hold no file descriptor: a daemon whose RLIMIT_NOFILE is lowered
//                   below the number of jobs keeps creating and listing them;
//   [revoke]        a key removed from authorized_clients is refused on its open connection.
#include <sys/resource.h>

#include <set>

#include <catch2/catch.hpp>

#include "dlsm/base/hash.hpp"
#include "dlsm/protocol/curve_keys.hpp"
#include "support.hpp"

using namespace dlsm::itest;
using dlsm::protocol::Message;
using dlsm::protocol::Type;

namespace {

json submit_header(const std::string& key) {
    const std::string model = "{}";
    return {{"client", "test@host"},
            {"key", key},
            {"name", "t"},
            {"spec", {{"ranks", 1}, {"threads", 1}}},
            {"files",
             json::array(
                 {{{"path", "model.json"}, {"size", 2}, {"sha256", dlsm::sha256_hex(model)}},
                  {{"path", "particles.h5"}, {"size", 4}, {"sha256", dlsm::sha256_hex("junk")}}})}};
}

json keyed(const std::string& key, const std::string& job) {
    return {{"client", "test@host"}, {"key", key}, {"job", job}};
}

// VmRSS of `pid` in bytes.
std::int64_t rss_of(pid_t pid) {
    std::ifstream in("/proc/" + std::to_string(pid) + "/status");
    std::string line;
    while (std::getline(in, line)) {
        if (line.rfind("VmRSS:", 0) == 0)
            return std::stoll(line.substr(6)) * 1024;
    }
    return -1;
}

std::size_t open_fds(pid_t pid) {
    std::size_t n = 0;
    for ([[maybe_unused]] const auto& e :
         fs::directory_iterator("/proc/" + std::to_string(pid) + "/fd"))
        ++n;
    return n;
}

// A raw client that reads nothing: ZeroMQ keeps one message for it, the kernel a small buffer,
// so the replies pile up in the daemon.
RawClient non_reader(const std::string& endpoint) {
    return RawClient(endpoint, [](zmq::socket_t& s) {
        s.set(zmq::sockopt::rcvhwm, 1);
        s.set(zmq::sockopt::rcvbuf, 64 * 1024);
    });
}

struct Drained {
    int chunks = 0;
    std::vector<json> busy;
    bool done = false; // the final cancel was answered
};

// Reads everything `c` has been sent until the reply to `last_req`.
Drained drain(RawClient& c, std::uint64_t last_req) {
    Drained d;
    while (true) {
        const auto m = c.receive(seconds(20));
        REQUIRE(m);
        if (m->type == Type::Chunk)
            ++d.chunks;
        if (m->type == Type::Error) {
            INFO(m->header.dump());
            REQUIRE(m->header.value("code", std::string()) == "busy");
            d.busy.push_back(m->header);
        }
        if (dlsm::protocol::request_id_of(m->header) == last_req) {
            d.done = m->type == Type::Done;
            return d;
        }
    }
}

} // namespace

// A non-reading connection asks for `count` chunks (`get`), then cancels `job`; returns once
// the cancel is done (seen on `b`: every request before it was handled) with the cancel's req.
std::uint64_t flood(RawClient& c, RawClient& b, const json& get, int count, const std::string& job,
                    const std::string& key) {
    for (int i = 0; i < count; ++i) {
        json h = get;
        h["req"] = c.next_req();
        c.send_frames(dlsm::protocol::encode(Message(Type::ChunkGet, h)));
    }
    json cancel = keyed(key, job);
    const std::uint64_t last = c.next_req();
    cancel["req"] = last;
    c.send_frames(dlsm::protocol::encode(Message(Type::Cancel, cancel)));
    REQUIRE(wait_until(
        [&] {
            return b.call(Type::Status, {{"job", job}}).header["job"]["state"] == "cancelled";
        },
        seconds(60)));
    return last;
}

TEST_CASE("unread chunk replies are bounded per connection and per user; normal clients are served",
          "[reply-window]") {
    TempDir tmp("window");
    // 8192 particles: frame files of several hundred KiB.
    make_bar(tmp.path / "model", 200, 2, 1.0, {16, 16, 32});
    const fs::path state = tmp.path / "state";
    constexpr std::int64_t kConnLimit = 6 << 20, kUserLimit = 8 << 20;
    auto d = std::make_unique<Daemon>(
        state, std::vector<std::string>{"--max-unread-per-connection", std::to_string(kConnLimit),
                                        "--max-unread-per-user", std::to_string(kUserLimit)});
    const auto s = run_client(
        {"submit", (tmp.path / "model").string(), "--ranks", "1", "--server", d->endpoint()},
        tmp.path);
    REQUIRE(s.status == 0);
    const std::string job = s.out.substr(0, s.out.find('\n'));
    REQUIRE(run_client({"watch", job, "--server", d->endpoint()}, tmp.path).status == 0);

    // The largest complete result file.
    auto b = std::make_unique<RawClient>(d->endpoint());
    const auto man = b->call(Type::Manifest, {{"job", job}});
    json file;
    for (const auto& f : man.header["files"]) {
        if (f["complete"] == true && (file.is_null() || f["size"] > file["size"]))
            file = f;
    }
    REQUIRE(!file.is_null());
    const std::int64_t size = std::min(file["size"].get<std::int64_t>(), std::int64_t(1) << 20);
    // ~128 MiB asked for: far beyond the limits and what the kernel buffers, in fewer requests
    // than the daemon's send high-water mark (so that no refusal is dropped).
    const int n = int((std::int64_t(128) << 20) / size);
    REQUIRE(n <= 600);
    const json get{{"job", job},
                   {"path", file["path"]},
                   {"offset", 0},
                   {"length", size},
                   {"sha256", file["sha256"]}};
    INFO("file " << file["path"] << ", " << size << " bytes per chunk, " << n << " requests");
    // Jobs to cancel (flood()'s marker).
    const std::string j1 = b->call(Type::Submit, submit_header("w1")).header["job"];

    // Connection a asks for n chunks and reads none of them: refused at the per-connection
    // limit; the daemon's memory stays bounded.
    const std::int64_t rss0 = rss_of(d->pid());
    RawClient a = non_reader(d->endpoint());
    const std::uint64_t a_last = flood(a, *b, get, n, j1, "wc1");
    const std::int64_t rss1 = rss_of(d->pid());
    INFO("daemon RSS " << rss0 << " -> " << rss1 << " with a's replies unread");
    CHECK(rss1 - rss0 < (std::int64_t(40) << 20)); // unbounded, it would hold ~128 MiB
    const Drained da = drain(a, a_last);
    INFO("a: " << da.chunks << " chunks, " << da.busy.size() << " refused");
    CHECK(da.done);
    REQUIRE(!da.busy.empty());
    CHECK(std::int64_t(da.chunks) * size < (std::int64_t(32) << 20));
    CHECK(da.chunks + int(da.busy.size()) == n);
    const std::string ma = da.busy.front()["message"];
    CHECK(ma.find("--max-unread-per-connection") != std::string::npos);
    CHECK(ma.find(std::to_string(kConnLimit)) != std::string::npos);

    // Served again once read; a normal fetch is never refused.
    CHECK(a.call(Type::ChunkGet, get).type == Type::Chunk);
    CHECK(b->call(Type::ChunkGet, get).type == Type::Chunk);
    const auto f = run_client(
        {"fetch", job, "-o", (tmp.path / "out").string(), "--server", d->endpoint()}, tmp.path);
    INFO(f.err);
    CHECK(f.status == 0);
    CHECK(dlsm::sha256_file(tmp.path / "out" / file["path"].get<std::string>()) == file["sha256"]);
    CHECK(d->alive());

    // The per-user limit, below the per-connection one: one connection meets it first.
    constexpr std::int64_t kLowUser = 2 << 20;
    b.reset();
    d.reset();
    d = std::make_unique<Daemon>(
        state, std::vector<std::string>{"--max-unread-per-connection", std::to_string(kConnLimit),
                                        "--max-unread-per-user", std::to_string(kLowUser)});
    b = std::make_unique<RawClient>(d->endpoint());
    const std::string j2 = b->call(Type::Submit, submit_header("w2")).header["job"];
    RawClient c = non_reader(d->endpoint());
    const std::uint64_t c_last = flood(c, *b, get, n / 4, j2, "wc2");
    const Drained dc = drain(c, c_last);
    INFO("c: " << dc.chunks << " chunks, " << dc.busy.size() << " refused");
    CHECK(dc.done);
    REQUIRE(!dc.busy.empty());
    const std::string mc = dc.busy.front()["message"];
    CHECK(mc.find("--max-unread-per-user") != std::string::npos);
    CHECK(mc.find(std::to_string(kLowUser)) != std::string::npos);
    CHECK(c.call(Type::ChunkGet, get).type == Type::Chunk);
    CHECK(d->alive());
}

TEST_CASE("jobs per user are limited in total and waiting: quota_exceeded naming the limit, "
          "earlier jobs intact",
          "[job-limits]") {
    TempDir tmp("joblimit");
    Daemon d(tmp.path / "state", {"--max-user-jobs", "3", "--max-user-queued", "2"});
    RawClient c(d.endpoint());
    std::vector<std::string> jobs;
    for (const char* k : {"k1", "k2"}) {
        const auto r = c.call(Type::Submit, submit_header(k));
        REQUIRE(r.type == Type::Submitted);
        jobs.push_back(r.header["job"]);
    }
    // Two jobs wait (uploading): a third is refused.
    auto r = c.call(Type::Submit, submit_header("k3"));
    REQUIRE(r.type == Type::Error);
    CHECK(r.header["code"] == "quota_exceeded");
    std::string msg = r.header["message"];
    CHECK(msg.find("--max-user-queued") != std::string::npos);
    CHECK(msg.find('2') != std::string::npos);
    // One cancelled: it no longer waits, a third job fits.
    REQUIRE(c.call(Type::Cancel, keyed("c1", jobs[0])).type == Type::Done);
    r = c.call(Type::Submit, submit_header("k3"));
    INFO(r.header.dump());
    REQUIRE(r.type == Type::Submitted);
    jobs.push_back(r.header["job"]);
    // Three jobs in total: a fourth is refused until one is closed.
    r = c.call(Type::Submit, submit_header("k4"));
    REQUIRE(r.type == Type::Error);
    CHECK(r.header["code"] == "quota_exceeded");
    msg = r.header["message"];
    CHECK(msg.find("--max-user-jobs") != std::string::npos);
    CHECK(msg.find('3') != std::string::npos);
    // A restart of the cancelled job would make three wait.
    r = c.call(Type::Restart, keyed("r1", jobs[0]));
    REQUIRE(r.type == Type::Error);
    CHECK(r.header["code"] == "quota_exceeded");
    CHECK(r.header["message"].get<std::string>().find("--max-user-queued") != std::string::npos);
    // Nothing was lost.
    const auto l = c.call(Type::List, json::object());
    CHECK(l.header["jobs"].size() == 3);
    for (const auto& j : jobs)
        CHECK(c.call(Type::Status, {{"job", j}}).type == Type::JobStatus);
    // One closed and one cancelled: a job fits again (2 jobs in total, 1 waiting).
    REQUIRE(c.call(Type::Close, keyed("x1", jobs[0])).type == Type::Done);
    REQUIRE(c.call(Type::Cancel, keyed("c2", jobs[1])).type == Type::Done);
    r = c.call(Type::Submit, submit_header("k4"));
    CHECK(r.type == Type::Submitted);
    CHECK(d.alive());
}

TEST_CASE("idle jobs hold no descriptor: more jobs than RLIMIT_NOFILE are created and listed",
          "[fd]") {
    TempDir tmp("fds");
    Daemon d(tmp.path / "state");
    RawClient c(d.endpoint());
    REQUIRE(c.call(Type::Ping, json::object()).type == Type::Pong);
    const std::size_t fds0 = open_fds(d.pid());
    // The daemon may open 40 descriptors more than it has now.
    const rlimit low{fds0 + 40, fds0 + 40};
    REQUIRE(::prlimit(d.pid(), RLIMIT_NOFILE, &low, nullptr) == 0);
    constexpr int kJobs = 100;
    std::set<std::string> made;
    for (int i = 0; i < kJobs; ++i) {
        const auto r = c.call(Type::Submit, submit_header("fd" + std::to_string(i)));
        INFO("submit " << i << ": " << r.header.dump());
        REQUIRE(r.type == Type::Submitted);
        const std::string job = r.header["job"];
        made.insert(job);
        REQUIRE(c.call(Type::Cancel, keyed("fdc" + std::to_string(i), job)).type == Type::Done);
    }
    std::set<std::string> listed;
    std::string after;
    while (true) {
        const auto l = c.call(Type::List, {{"after", after}});
        REQUIRE(l.type == Type::JobList);
        for (const auto& j : l.header["jobs"])
            listed.insert(j["id"].get<std::string>());
        if (!l.header["more"].get<bool>())
            break;
        after = l.header["jobs"].back()["id"];
    }
    CHECK(listed == made);
    const std::size_t fds1 = open_fds(d.pid());
    INFO("open descriptors: " << fds0 << " before, " << fds1 << " with " << kJobs
                              << " idle jobs more");
    CHECK(fds1 <= fds0 + 4);
    // A fresh connection is accepted and served.
    RawClient other(d.endpoint());
    CHECK(other.call(Type::Ping, json::object()).type == Type::Pong);
    CHECK(d.alive());
}

TEST_CASE("a key removed from authorized_clients is refused on its open connection", "[revoke]") {
    TempDir tmp("revoke");
    const fs::path state = tmp.path / "state";
    fs::create_directories(state);
    const auto alice = dlsm::make_curve_key_pair(), bob = dlsm::make_curve_key_pair();
    dlsm::append_key_list(state / "authorized_clients", {alice.public_key, "alice"});
    dlsm::append_key_list(state / "authorized_clients", {bob.public_key, "bob"});
    Daemon d(state, {}, true);
    std::ifstream in(state / "endpoint");
    std::string line, server_key;
    while (std::getline(in, line)) {
        if (line.rfind("curve ", 0) == 0)
            server_key = line.substr(6);
    }
    REQUIRE(dlsm::is_z85_key(server_key));
    const auto curve = [&](const dlsm::CurveKeyPair& k) {
        return [&server_key, k](zmq::socket_t& s) {
            s.set(zmq::sockopt::curve_serverkey, server_key);
            s.set(zmq::sockopt::curve_publickey, k.public_key);
            s.set(zmq::sockopt::curve_secretkey, k.secret_key);
        };
    };
    RawClient a(d.endpoint(), curve(alice)), b(d.endpoint(), curve(bob));
    auto pong = a.call(Type::Ping, json::object());
    REQUIRE(pong.type == Type::Pong);
    CHECK(pong.header["user"] == "alice");
    const auto sub = a.call(Type::Submit, submit_header("rv1"));
    REQUIRE(sub.type == Type::Submitted);
    const std::string job = sub.header["job"];
    REQUIRE(b.call(Type::Ping, json::object()).type == Type::Pong);

    // alice's key removed (the file replaced, as an editor or `sed -i` does).
    const fs::path tmpfile = state / "authorized_clients.new";
    dlsm::append_key_list(tmpfile, {bob.public_key, "bob"});
    fs::rename(tmpfile, state / "authorized_clients");

    for (const auto& [type, header] :
         std::vector<std::pair<Type, json>>{{Type::Ping, json::object()},
                                            {Type::Status, {{"job", job}}},
                                            {Type::List, json::object()}}) {
        const auto r = a.call(type, header);
        INFO(r.header.dump());
        REQUIRE(r.type == Type::Error);
        CHECK(r.header["code"] == "unauthorized");
        const std::string m = r.header["message"];
        CHECK(m.find(alice.public_key) != std::string::npos);
        CHECK(m.find("authorized_clients") != std::string::npos);
    }
    // bob, still listed, is served on his open connection; alice cannot connect again.
    CHECK(b.call(Type::Ping, json::object()).type == Type::Pong);
    RawClient again(d.endpoint(), curve(alice));
    CHECK_THROWS(again.call(Type::Ping, json::object(), {}, milliseconds(1500)));
    // Her key back: served again (on the same connection), her job intact.
    dlsm::append_key_list(state / "authorized_clients", {alice.public_key, "alice"});
    const auto st = a.call(Type::Status, {{"job", job}});
    REQUIRE(st.type == Type::JobStatus);
    CHECK(st.header["job"]["owner"] == "alice");
    CHECK(d.alive());
}
