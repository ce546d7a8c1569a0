// A live dlsmd (CURVE on tcp://127.0.0.1:*) fed a few thousand random and damaged multipart
// messages from a seeded generator: random bytes, truncated valid requests, the valid tag with
// garbage JSON, huge integers, wrong types, too many frames, oversized and deeply nested
// headers. Then the daemon must still be alive, a normal client (`dlsm list`, `dlsm status`)
// must get correct answers, and a job stored before must be unchanged.
//
// Two identities: "owner" submits the job with the real client; "fuzzer" sends the frames, so
// that no generated request (cancel, close, shutdown, …) may touch the owner's job or stop the
// daemon (shutdown is for the daemon's own user only). Every reply the fuzzer receives must be
// a well-formed message; every error reply must carry a known code.
#include <pwd.h>

#include <catch2/catch.hpp>

#include <random>

#include "dlsm/base/hash.hpp"
#include "dlsm/protocol/curve_keys.hpp"
#include "support.hpp"

using namespace dlsm::itest;
namespace protocol = dlsm::protocol;
using protocol::Type;

namespace {

constexpr std::uint64_t kSeed = 20261218; // change to explore; failures print it
constexpr int kMessages = 3000;
constexpr auto kBudget = seconds(8); // the sending loop stops after this, whatever was sent

std::string public_key_of_daemon(const fs::path& state) {
    std::ifstream in(state / "server.key");
    std::string line;
    while (std::getline(in, line)) {
        if (line.rfind("public ", 0) == 0)
            return line.substr(7);
    }
    return {};
}

// A DEALER with a CURVE key pair, speaking raw frames.
class CurvePeer {
public:
    CurvePeer(const std::string& endpoint, const std::string& server_key,
              const dlsm::CurveKeyPair& keys)
        : sock_(ctx_, zmq::socket_type::dealer) {
        sock_.set(zmq::sockopt::linger, 0);
        sock_.set(zmq::sockopt::curve_serverkey, server_key);
        sock_.set(zmq::sockopt::curve_publickey, keys.public_key);
        sock_.set(zmq::sockopt::curve_secretkey, keys.secret_key);
        sock_.set(zmq::sockopt::sndtimeo, 2000);
        sock_.connect(endpoint);
    }
    // False when the frames could not be queued within the send timeout.
    bool send(const std::vector<std::string>& frames) {
        for (std::size_t i = 0; i < frames.size(); ++i) {
            const auto flags =
                i + 1 < frames.size() ? zmq::send_flags::sndmore : zmq::send_flags::none;
            if (!sock_.send(zmq::buffer(frames[i]), flags))
                return false;
        }
        return true;
    }
    std::optional<protocol::Frames> receive(milliseconds timeout) {
        zmq::pollitem_t item{sock_.handle(), 0, ZMQ_POLLIN, 0};
        zmq::poll(&item, 1, timeout);
        if (!(item.revents & ZMQ_POLLIN))
            return std::nullopt;
        std::vector<zmq::message_t> parts;
        if (!zmq::recv_multipart(sock_, std::back_inserter(parts)))
            return std::nullopt;
        protocol::Frames f;
        for (auto& p : parts)
            f.push_back(p.to_string());
        return f;
    }
    // A request answered within `timeout` (other messages are skipped).
    std::optional<protocol::Message> call(Type type, json header, milliseconds timeout) {
        header["req"] = ++req_ + 1000000;
        if (!send(protocol::encode(protocol::Message(type, header))))
            return std::nullopt;
        const auto end = Clock::now() + timeout;
        while (Clock::now() < end) {
            const auto f = receive(std::chrono::duration_cast<milliseconds>(end - Clock::now()));
            if (!f)
                break;
            const auto m = protocol::decode(*f);
            if (protocol::request_id_of(m.header) == header["req"].get<std::uint64_t>())
                return m;
        }
        return std::nullopt;
    }

private:
    zmq::context_t ctx_{1};
    zmq::socket_t sock_;
    std::uint64_t req_ = 0;
};

// The seeded generator of damaged messages.
class Garbage {
public:
    explicit Garbage(std::uint64_t seed) : rng_(seed) {}

    std::vector<std::string> next() {
        switch (pick(10)) {
        case 0:
            return random_frames();
        case 1:
            return truncated();
        case 2:
            return garbage_json();
        case 3:
            return with_field(huge_integer());
        case 4:
            return with_field(wrong_type());
        case 5:
            return too_many_frames();
        case 6:
            return bad_tag_or_type();
        case 7:
            return deep_or_large();
        case 8:
            return mutated();
        default:
            return valid_request(); // keeps the rest honest: mostly refused, some served
        }
    }

private:
    std::size_t pick(std::size_t n) {
        return std::uniform_int_distribution<std::size_t>(0, n - 1)(rng_);
    }
    std::string bytes(std::size_t max) {
        std::string s(pick(max + 1), '\0');
        for (auto& c : s)
            c = char(pick(256));
        return s;
    }
    std::string job_id() {
        // Never an id of the owner's job: the fuzzer's requests are refused as unknown_job at
        // worst, and the fuzzer owns no job of that id.
        static const char* hex = "0123456789abcdef";
        std::string s(12, '0');
        for (auto& c : s)
            c = hex[pick(16)];
        return s;
    }
    json request_header(Type t) {
        json h{{"req", pick(100)}};
        switch (t) {
        case Type::Submit:
            h.update({{"client", "fuzz@host"},
                      {"key", "k" + std::to_string(pick(50))},
                      {"name", "f"},
                      {"spec", {{"ranks", 1}, {"threads", 1}}},
                      {"files", json::array({{{"path", "model.json"},
                                              {"size", 4},
                                              {"sha256", dlsm::sha256_hex("junk")}},
                                             {{"path", "particles.h5"},
                                              {"size", 4},
                                              {"sha256", dlsm::sha256_hex("junk")}}})}});
            break;
        case Type::UploadChunk:
            h.update({{"job", job_id()}, {"path", "model.json"}, {"offset", 0}});
            break;
        case Type::Status:
        case Type::Close:
            h["job"] = job_id();
            break;
        case Type::Events:
            h.update({{"job", job_id()}, {"after", 0}, {"max", 10}});
            break;
        case Type::Cancel:
        case Type::Restart:
            h.update({{"client", "fuzz@host"}, {"key", "c"}, {"job", job_id()}});
            break;
        case Type::Manifest:
            h["job"] = job_id();
            break;
        case Type::ChunkGet:
            h.update({{"job", job_id()},
                      {"path", "run.json"},
                      {"offset", 0},
                      {"length", 16},
                      {"sha256", dlsm::sha256_hex("x")}});
            break;
        case Type::LogRead:
            h.update({{"job", job_id()}, {"stream", "stdout"}, {"offset", 0}});
            break;
        default:
            break;
        }
        return h;
    }
    Type request_type() {
        static const Type kTypes[] = {
            Type::Ping,     Type::Submit,   Type::UploadChunk, Type::List,
            Type::Status,   Type::Events,   Type::Cancel,      Type::Restart,
            Type::Close,    Type::Manifest, Type::ChunkGet,    Type::LogRead,
            Type::Shutdown, Type::Pong,     Type::Error,       Type::Chunk};
        return kTypes[pick(std::size(kTypes))];
    }
    std::vector<std::string> valid_request() {
        const Type t = request_type();
        std::vector<std::string> payload;
        if (t == Type::UploadChunk)
            payload.push_back(bytes(64));
        return protocol::encode(protocol::Message(t, request_header(t), payload));
    }
    std::vector<std::string> random_frames() {
        std::vector<std::string> f(1 + pick(10));
        for (auto& s : f)
            s = bytes(48);
        return f;
    }
    std::vector<std::string> truncated() {
        auto f = valid_request();
        if (pick(2) == 0) {
            f.resize(pick(f.size()));
            if (f.empty())
                f.emplace_back();
        } else {
            auto& s = f[pick(f.size())];
            s.resize(pick(s.size() + 1));
        }
        return f;
    }
    std::vector<std::string> garbage_json() {
        static const char* kBits[] = {"{",       "}",    "[",        "]", ",",    ":",    "\"",
                                      "\"req\"", "1",    "-",        "e", "null", "true", "\\u",
                                      "\\ud800", "\xff", "\xc3\x28", " ", "0x1",  "NaN"};
        std::string h;
        for (std::size_t n = pick(24); n > 0; --n)
            h += kBits[pick(std::size(kBits))];
        return {"DLSM/1", protocol::to_string(request_type()), h};
    }
    json huge_integer() {
        static const char* kNumbers[] = {"18446744073709551616",
                                         "18446744073709551615",
                                         "9223372036854775808",
                                         "-9223372036854775809",
                                         "9007199254740993",
                                         "1e400",
                                         "-1e400",
                                         "1e308",
                                         "4.9e-324",
                                         "-0",
                                         "99999999999999999999999999999"};
        return json::parse(kNumbers[pick(std::size(kNumbers))], nullptr, false);
    }
    json wrong_type() {
        static const json kValues[] = {
            nullptr,    true, "12", json::array(),        json::array({1, 2}), json::object(),
            {{"x", 1}}, 1.5,  -1,   std::string(200, 'a')};
        return kValues[pick(std::size(kValues))];
    }
    // A valid request with one field (existing or new) replaced by `value`, written as text
    // (the JSON library refuses to hold 1e400: the text is spliced).
    std::vector<std::string> with_field(const json& value) {
        const Type t = request_type();
        json h = request_header(t);
        std::vector<std::string> keys;
        for (const auto& [k, v] : h.items())
            keys.push_back(k);
        const std::string key = pick(4) == 0 ? "extra" : keys[pick(keys.size())];
        h[key] = "@@";
        std::string text = h.dump();
        const std::string literal = value.is_discarded() ? std::string("1e400") : value.dump();
        text.replace(text.find("\"@@\""), 4, literal);
        return {"DLSM/1", protocol::to_string(t), text};
    }
    std::vector<std::string> too_many_frames() {
        auto f = valid_request();
        for (std::size_t n = 6 + pick(40); n > 0; --n)
            f.push_back(bytes(8));
        return f;
    }
    std::vector<std::string> bad_tag_or_type() {
        static const char* kTags[] = {"DLSM/2",          "DLSM/",          "DLSM/1x",
                                      "dlsm/1",          "DLSM/999999999", "DLSM/0",
                                      "DLSM/4294967297", "DLSM/-1",        "DLSM/ 1"};
        static const char* kTypes[] = {"PING", "ping ", "", "a_very_long_type_name_over_thirty_two",
                                       "x",    "pong"};
        auto f = valid_request();
        if (pick(2) == 0) {
            f[0] = kTags[pick(std::size(kTags))];
        } else {
            f[1] = kTypes[pick(std::size(kTypes))];
        }
        return f;
    }
    std::vector<std::string> deep_or_large() {
        switch (pick(4)) {
        case 0:
            return {"DLSM/1", "ping", std::string(5000, '[') + std::string(5000, ']')};
        case 1:
            return {"DLSM/1", "list",
                    "{\"req\":1,\"a\":" + std::string(20, '{') + std::string(20, '}') + "}"};
        case 2:
            return {"DLSM/1", "list", "{\"req\":1,\"" + std::string(70000, 'k') + "\":1}"};
        default:
            return {"DLSM/1", "ping", "{\"req\":1,\"" + std::string(30000, 'k') + "\":1}"};
        }
    }
    std::vector<std::string> mutated() {
        auto f = valid_request();
        auto& s = f[std::min<std::size_t>(2, f.size() - 1)];
        for (std::size_t n = 1 + pick(4); n > 0 && !s.empty(); --n)
            s[pick(s.size())] = char(pick(256));
        return f;
    }

    std::mt19937_64 rng_;
};

bool known_code(const json& header) {
    return header.contains("code") && header["code"].is_string() &&
           protocol::code_from_string(header["code"].get<std::string>()).has_value();
}

} // namespace

TEST_CASE("random and truncated frames: the daemon stays up and a normal client is served",
          "[frames]") {
    TempDir tmp("frames");
    const fs::path state = tmp.path / "state";
    Daemon d(state, {}, true);
    const std::string server_key = public_key_of_daemon(state);
    REQUIRE(dlsm::is_z85_key(server_key));

    // The owner: a client configuration folder with its key pair; the fuzzer: a key pair.
    const fs::path owner_dir = tmp.path / "owner";
    fs::create_directories(owner_dir);
    const dlsm::CurveKeyPair owner = dlsm::make_curve_key_pair();
    dlsm::save_key_pair(owner_dir / "client.key", owner);
    const dlsm::CurveKeyPair fuzzer = dlsm::make_curve_key_pair();
    const std::string self = ::getpwuid(::geteuid())->pw_name;
    REQUIRE(self != "fuzzer");
    const std::vector<std::pair<std::string, std::string>> users{{"owner", owner.public_key},
                                                                 {"fuzzer", fuzzer.public_key}};
    for (const auto& [user, key] : users) {
        Proc a({kDaemon, "authorize", "--state-dir", state.string(), "--", user, key},
               tmp.path / "authorize.err");
        REQUIRE(a.wait_exit(seconds(30)) == 0);
    }
    const std::vector<std::string> server{"--server", d.endpoint(), "--server-key", server_key};
    const std::vector<std::string> owner_env{"DLSM_CONFIG_DIR=" + owner_dir.string()};
    const auto as_owner = [&](std::vector<std::string> args) {
        args.insert(args.end(), server.begin(), server.end());
        return run_client(args, tmp.path, owner_env, seconds(60));
    };

    // A completed job of the owner, whose stored files must not change.
    make_bar(tmp.path / "model", 300, 1, 1.0);
    const auto s = as_owner({"submit", (tmp.path / "model").string(), "--ranks", "1"});
    INFO(s.err);
    REQUIRE(s.status == 0);
    const std::string job = s.out.substr(0, s.out.find('\n'));
    REQUIRE(protocol::is_job_id(job));
    const auto w = as_owner({"watch", job});
    INFO(w.err);
    REQUIRE(w.status == 0);
    const fs::path job_dir = state / "jobs" / job;
    const std::string record = dlsm::sha256_file(job_dir / "job.json");
    const std::string events = dlsm::sha256_file(job_dir / "events.jsonl");

    // The frames, over a few connections (one more now and then), replies drained as they
    // come so that the daemon's queue to us never fills.
    INFO("seed " << kSeed);
    Garbage garbage(kSeed);
    std::vector<std::unique_ptr<CurvePeer>> peers;
    peers.reserve(3);
    for (int i = 0; i < 3; ++i)
        peers.push_back(std::make_unique<CurvePeer>(d.endpoint(), server_key, fuzzer));
    REQUIRE(peers[0]->call(Type::Ping, json::object(), seconds(10)));
    int sent = 0, replies = 0, errors = 0, unknown_codes = 0, undecodable = 0;
    const auto drain = [&](CurvePeer& p, milliseconds timeout) {
        while (const auto f = p.receive(timeout)) {
            ++replies;
            try {
                const auto m = protocol::decode(*f);
                if (m.type == Type::Error) {
                    ++errors;
                    if (!known_code(m.header))
                        ++unknown_codes;
                }
            } catch (const protocol::ProtocolError&) {
                ++undecodable;
            }
            timeout = milliseconds(0);
        }
    };
    const auto end = Clock::now() + kBudget;
    for (; sent < kMessages && Clock::now() < end; ++sent) {
        CurvePeer& p = *peers[std::size_t(sent) % peers.size()];
        REQUIRE(p.send(garbage.next()));
        drain(p, milliseconds(0));
        // A new connection now and then; none is closed before its replies are in (the daemon
        // may be hundreds of messages behind: a closed peer's replies are lost, not counted).
        if (sent % 500 == 499)
            peers.push_back(std::make_unique<CurvePeer>(d.endpoint(), server_key, fuzzer));
        REQUIRE(d.alive());
    }
    // One frame above the transport limit: libzmq drops that connection, nothing else.
    {
        CurvePeer big(d.endpoint(), server_key, fuzzer);
        big.send({"DLSM/1", "ping", "{}",
                  std::string(std::size_t(protocol::kTransportMaxFrameBytes) + 1, 'x')});
        big.receive(milliseconds(200));
    }
    // The replies still on their way: drained until a quiet second (or a deadline).
    for (const auto quiet_end = Clock::now() + seconds(10); Clock::now() < quiet_end;) {
        const int before = replies;
        for (auto& p : peers)
            drain(*p, milliseconds(300));
        if (replies == before)
            break;
    }
    const auto count = [log = d.log()](const std::string& what) {
        std::size_t n = 0;
        for (std::size_t at = log.find(what); at != std::string::npos; at = log.find(what, at + 1))
            ++n;
        return n;
    };
    INFO("sent " << sent << ", replies " << replies << ", errors " << errors
                 << "; the daemon logged " << count("refused a message") << " refusals, "
                 << count("reply was dropped") << " dropped replies, " << count("request failed")
                 << " failed requests, " << count("[error]") << " errors");
    CHECK(sent >= 500);
    // Every message is answered but those parked (events with wait_ms) and those the daemon
    // may drop under load (logged): nearly all.
    CHECK(replies >= sent * 9 / 10);
    CHECK(undecodable == 0);
    CHECK(unknown_codes == 0);
    REQUIRE(d.alive());

    // The daemon still serves: the fuzzer on a fresh connection, the owner with the real client.
    CurvePeer fresh(d.endpoint(), server_key, fuzzer);
    const auto pong = fresh.call(Type::Ping, json::object(), seconds(10));
    REQUIRE(pong);
    CHECK(pong->type == Type::Pong);
    const auto listed = fresh.call(Type::List, json::object(), seconds(10));
    REQUIRE(listed);
    REQUIRE(listed->type == Type::JobList);
    for (const auto& j : listed->header["jobs"])
        CHECK(j.value("id", std::string()) != job);

    const auto l = as_owner({"list", "--json"});
    INFO(l.err);
    REQUIRE(l.status == 0);
    const json jobs = json::parse(l.out);
    REQUIRE(jobs.is_array());
    REQUIRE(jobs.size() == 1);
    const auto st = as_owner({"status", job, "--json"});
    INFO(st.err);
    REQUIRE(st.status == 0);
    const json status = json::parse(st.out);
    CHECK(status.value("state", std::string()) == "completed");
    CHECK(status.value("owner", std::string()) == "owner");
    CHECK(dlsm::sha256_file(job_dir / "job.json") == record);
    CHECK(dlsm::sha256_file(job_dir / "events.jsonl") == events);
    CHECK(d.alive());
}
