// Fuzz target: the message layer the daemon applies to every incoming multipart message, in the
// order of Server::handle_frames (server/src/server.cpp): the request id read from frame 2 for
// the error reply, protocol::decode(), then the strict header reading of the request type (the
// fields and ranges of server/src/server_requests.cpp, without the job store), then the error
// reply of whatever was refused, encoded as the daemon sends it.
//
// Input: the frames of one message separated by kFrameSeparator (fuzz_support.hpp); frames
// beyond kMaxFrames + 1 are dropped as the daemon's receiver drops them.
//
// Properties checked beyond "no crash": a decoded message encodes and decodes back to itself;
// every refusal is a ProtocolError whose error reply encodes (fits kMaxHeaderBytes), so that
// the peer always gets an answer.
#include <cstdint>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "dlsm/protocol/protocol.hpp"
#include "dlsm/protocol/protocol_job.hpp"
#include "dlsm/protocol/protocol_names.hpp"
#include "dlsm/protocol/protocol_transfer.hpp"
#include "fuzz_support.hpp"

namespace {

using namespace dlsm::protocol;
using nlohmann::json;

constexpr std::int64_t kMaxReq = std::int64_t(1) << 53;

// The header reading of each request (server_requests.cpp), the job lookup left out: a job id
// is checked for its form only.
void read_request(const Message& m) {
    HeaderReader r(m.header);
    const auto job = [&r] {
        const std::string id = r.string("job", 0, 64);
        check_job_id(id, r.path_of("job"));
    };
    switch (m.type) {
    case Type::Ping:
        r.opt_integer("req", 0, kMaxReq);
        break;
    case Type::Submit: {
        HeaderReader(m.header).integer("req", 0, kMaxReq);
        const SubmitRequest q = parse_submit(m.header);
        (void)fingerprint(q);
        (void)to_json(q);
        return;
    }
    case Type::UploadChunk: {
        r.opt_integer("req", 0, kMaxReq);
        job();
        const std::string path = r.string("path", 0, kMaxHeaderBytes);
        check_upload_name(path, r.path_of("path"));
        r.integer("offset", 0, kMaxFileBytes);
        break;
    }
    case Type::List:
        r.integer("req", 0, kMaxReq);
        r.opt_string("after", 0, 64);
        break;
    case Type::Status:
    case Type::Close:
        r.integer("req", 0, kMaxReq);
        job();
        break;
    case Type::Events:
        r.integer("req", 0, kMaxReq);
        job();
        r.integer("after", 0, INT64_MAX);
        r.opt_integer("max", 1, kMaxEventsPerReply);
        r.opt_integer("wait_ms", 0, kMaxWaitMs);
        break;
    case Type::Cancel:
    case Type::Restart: {
        r.integer("req", 0, kMaxReq);
        const std::string client = r.string("client", 1, kMaxKeyBytes);
        check_key(client, r.path_of("client"));
        const std::string key = r.string("key", 1, kMaxKeyBytes);
        check_key(key, r.path_of("key"));
        job();
        break;
    }
    case Type::Manifest:
        r.integer("req", 0, kMaxReq);
        job();
        r.opt_string("after", 0, kMaxNameBytes);
        break;
    case Type::ChunkGet: {
        r.integer("req", 0, kMaxReq);
        job();
        const std::string path = r.string("path", 0, kMaxHeaderBytes);
        check_upload_name(path, r.path_of("path"));
        r.integer("offset", 0, kMaxFileBytes);
        r.integer("length", 1, std::int64_t(kMaxChunkBytes));
        r.string("sha256", 64, 64);
        break;
    }
    case Type::LogRead: {
        r.integer("req", 0, kMaxReq);
        job();
        r.string("stream", 1, 16);
        r.opt_integer("attempt", 1, 1000);
        r.integer("offset", 0, INT64_MAX);
        r.opt_integer("max", 1, std::int64_t(kMaxChunkBytes));
        break;
    }
    case Type::Shutdown:
        r.integer("req", 0, kMaxReq);
        break;
    default:
        throw ProtocolError(Code::UnknownType,
                            std::string("\"") + to_string(m.type) + "\" is not a request");
    }
    r.finish();
}

// The daemon's send_error(): the reply must encode, whatever was refused.
void reply_error(const ProtocolError& e, std::optional<std::uint64_t> req) {
    try {
        (void)encode(Message(Type::Error, error_header(e, req)));
    } catch (const ProtocolError& bad) {
        FUZZ_CHECK(false, std::string("the error reply does not encode: ") + bad.what() +
                              " (refusal: " + to_string(e.code()) + ", " +
                              std::to_string(std::string_view(e.what()).size()) +
                              " bytes of message, " + std::to_string(e.field().size()) +
                              " bytes of field)");
    }
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const Frames frames = dlsm::fuzz::split_frames(dlsm::fuzz::as_text(data, size), kMaxFrames + 1);
    std::optional<std::uint64_t> req;
    if (frames.size() >= 3 && frames[2].size() <= kMaxHeaderBytes) {
        req = request_id_of(json::parse(frames[2], nullptr, false));
    }
    try {
        const Message m = decode(frames);
        // Round trip: what decode() accepted, encode() reproduces (when it fits: a header
        // re-serialised may grow, "1e9" → "1000000000.0").
        std::optional<Frames> again;
        try {
            again = encode(m);
        } catch (const ProtocolError& e) {
            FUZZ_CHECK(e.code() == Code::Internal, e.what());
        }
        if (again) {
            const Message back = decode(*again);
            FUZZ_CHECK(back.type == m.type && back.header == m.header && back.payload == m.payload,
                       "decode(encode(m)) != m");
        }
        read_request(m);
    } catch (const ProtocolError& e) {
        FUZZ_CHECK(std::string_view(e.what()).size() <= dlsm::fuzz::kMaxErrorMessageBytes,
                   std::string(to_string(e.code())) + " message of " +
                       std::to_string(std::string_view(e.what()).size()) + " bytes");
        reply_error(e, req);
    }
    return 0;
}
