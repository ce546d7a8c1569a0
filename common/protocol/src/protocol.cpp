// The message layer of the wire protocol (protocol.hpp, docs/PROTOCOL.md).
#include "dlsm/protocol/protocol.hpp"

#include <algorithm>
#include <array>
#include <limits>
#include <utility>

#include "dlsm/base/untrusted_text.hpp"

namespace dlsm::protocol {

namespace {

using nlohmann::json;

constexpr std::array<std::pair<Code, const char*>, 21> kCodes{{
    {Code::Malformed, "malformed"},
    {Code::UnsupportedVersion, "unsupported_version"},
    {Code::UnknownType, "unknown_type"},
    {Code::HeaderTooLarge, "header_too_large"},
    {Code::FrameTooLarge, "frame_too_large"},
    {Code::TooManyFrames, "too_many_frames"},
    {Code::InvalidField, "invalid_field"},
    {Code::InvalidName, "invalid_name"},
    {Code::InvalidModel, "invalid_model"},
    {Code::ChecksumMismatch, "checksum_mismatch"},
    {Code::QuotaExceeded, "quota_exceeded"},
    {Code::NoSpace, "no_space"},
    {Code::ExceedsLimits, "exceeds_limits"},
    {Code::UnknownJob, "unknown_job"},
    {Code::InvalidState, "invalid_state"},
    {Code::KeyConflict, "key_conflict"},
    {Code::NoSuchFile, "no_such_file"},
    {Code::FileChanged, "file_changed"},
    {Code::Busy, "busy"},
    {Code::Unauthorized, "unauthorized"},
    {Code::Internal, "internal"},
}};

struct TypeName {
    Type type;
    const char* name;
    bool request;
};
constexpr std::array<TypeName, 25> kTypes{{
    {Type::Ping, "ping", true},
    {Type::Submit, "submit", true},
    {Type::UploadChunk, "upload_chunk", true},
    {Type::List, "list", true},
    {Type::Status, "status", true},
    {Type::Events, "events", true},
    {Type::Cancel, "cancel", true},
    {Type::Restart, "restart", true},
    {Type::Close, "close", true},
    {Type::Manifest, "manifest", true},
    {Type::ChunkGet, "chunk_get", true},
    {Type::LogRead, "log_read", true},
    {Type::Shutdown, "shutdown", true},
    {Type::Pong, "pong", false},
    {Type::Submitted, "submitted", false},
    {Type::UploadGet, "upload_get", false},
    {Type::UploadDone, "upload_done", false},
    {Type::JobList, "job_list", false},
    {Type::JobStatus, "job_status", false},
    {Type::EventList, "event_list", false},
    {Type::Done, "done", false},
    {Type::FileList, "file_list", false},
    {Type::Chunk, "chunk", false},
    {Type::LogData, "log_data", false},
    {Type::Error, "error", false},
}};

bool is_type_token(std::string_view s) {
    if (s.empty() || s.size() > 32)
        return false;
    return std::all_of(s.begin(), s.end(),
                       [](char c) { return (c >= 'a' && c <= 'z') || c == '_'; });
}

// Printable rendering of untrusted bytes (a frame, a tag) for an error message: 40 bytes at
// most, everything but printable ASCII as \xNN.
std::string show_bytes(std::string_view s) {
    return text::quoted(s, 40, text::Escape::NonPrintable);
}

const char* kind_of(const json& v) {
    switch (v.type()) {
    case json::value_t::null:
        return "null";
    case json::value_t::boolean:
        return "a boolean";
    case json::value_t::string:
        return "a string";
    case json::value_t::array:
        return "an array";
    case json::value_t::object:
        return "an object";
    case json::value_t::number_float:
        return "a non-integer number";
    default:
        return "a number";
    }
}

} // namespace

const char* to_string(Code code) {
    for (const auto& [c, name] : kCodes) {
        if (c == code)
            return name;
    }
    return "internal";
}

std::optional<Code> code_from_string(std::string_view text) {
    for (const auto& [c, name] : kCodes) {
        if (text == name)
            return c;
    }
    return std::nullopt;
}

const char* to_string(Type type) {
    for (const auto& t : kTypes) {
        if (t.type == type)
            return t.name;
    }
    return "error";
}

std::optional<Type> type_from_string(std::string_view text) {
    for (const auto& t : kTypes) {
        if (text == t.name)
            return t.type;
    }
    return std::nullopt;
}

bool is_request(Type type) {
    for (const auto& t : kTypes) {
        if (t.type == type)
            return t.request;
    }
    return false;
}

Frames encode(const Message& message) {
    Frames frames;
    frames.reserve(3 + message.payload.size());
    frames.push_back(std::string(kTagPrefix) + std::to_string(kVersion));
    frames.emplace_back(to_string(message.type));
    if (!message.header.is_object()) {
        throw ProtocolError(Code::Internal, "encode: the header is not a JSON object");
    }
    frames.push_back(message.header.dump(-1, ' ', false, json::error_handler_t::replace));
    if (frames.back().size() > kMaxHeaderBytes) {
        throw ProtocolError(Code::Internal,
                            "encode: header of " + std::to_string(frames.back().size()) +
                                " bytes exceeds " + std::to_string(kMaxHeaderBytes));
    }
    for (const auto& p : message.payload) {
        if (p.size() > kMaxFrameBytes) {
            throw ProtocolError(Code::Internal, "encode: payload frame of " +
                                                    std::to_string(p.size()) + " bytes exceeds " +
                                                    std::to_string(kMaxFrameBytes));
        }
        frames.push_back(p);
    }
    if (frames.size() > kMaxFrames) {
        throw ProtocolError(Code::Internal,
                            "encode: more than " + std::to_string(kMaxFrames) + " frames");
    }
    return frames;
}

Message decode(const Frames& frames) {
    std::vector<std::string_view> views(frames.begin(), frames.end());
    return decode(views, true);
}

Message decode(const std::vector<std::string_view>& frames, bool copy_payload) {
    if (frames.size() < 3) {
        throw ProtocolError(
            Code::Malformed,
            "a message has at least 3 frames (protocol tag, type, JSON header); got " +
                std::to_string(frames.size()));
    }
    if (frames.size() > kMaxFrames) {
        throw ProtocolError(
            Code::TooManyFrames,
            "a message has at most " + std::to_string(kMaxFrames) + " frames; got " +
                (frames.size() > kMaxFrames + 1 ? "more" : std::to_string(frames.size())));
    }
    // Frame 0: "DLSM/" version, version = "0" / %x31-39 0*8DIGIT (no leading zeros: exactly
    // one spelling per version, so "DLSM/01" is not version 1).
    const std::string tag(frames[0]);
    const std::string_view prefix = kTagPrefix;
    const bool digits = tag.size() > prefix.size() && tag.size() <= prefix.size() + 9 &&
                        std::all_of(tag.begin() + std::ptrdiff_t(prefix.size()), tag.end(),
                                    [](char c) { return c >= '0' && c <= '9'; }) &&
                        (tag[prefix.size()] != '0' || tag.size() == prefix.size() + 1);
    if (tag.compare(0, prefix.size(), prefix) != 0 || !digits) {
        throw ProtocolError(Code::Malformed, "frame 0 must be the protocol tag \"DLSM/" +
                                                 std::to_string(kVersion) + "\"; got " +
                                                 show_bytes(tag));
    }
    if (std::stol(tag.substr(prefix.size())) != kVersion) {
        throw ProtocolError(Code::UnsupportedVersion,
                            "protocol version " + tag.substr(prefix.size()) +
                                " is not supported; this daemon speaks version " +
                                std::to_string(kVersion));
    }
    // Frame 1: the type.
    if (!is_type_token(frames[1])) {
        throw ProtocolError(Code::Malformed,
                            "frame 1 must be a message type ([a-z_], 1 to 32 characters); got " +
                                show_bytes(frames[1]));
    }
    const auto type = type_from_string(frames[1]);
    if (!type) {
        throw ProtocolError(Code::UnknownType,
                            "unknown message type \"" + std::string(frames[1]) + "\"");
    }
    // Sizes before parsing anything large.
    if (frames[2].size() > kMaxHeaderBytes) {
        throw ProtocolError(Code::HeaderTooLarge,
                            "the header has " + std::to_string(frames[2].size()) +
                                " bytes; the limit is " + std::to_string(kMaxHeaderBytes));
    }
    for (std::size_t i = 3; i < frames.size(); ++i) {
        if (frames[i].size() > kMaxFrameBytes) {
            throw ProtocolError(Code::FrameTooLarge, "frame " + std::to_string(i) + " has " +
                                                         std::to_string(frames[i].size()) +
                                                         " bytes; the limit is " +
                                                         std::to_string(kMaxFrameBytes));
        }
    }
    // Frame 2: one JSON object, nesting bounded.
    bool too_deep = false;
    json header;
    try {
        header = json::parse(
            frames[2],
            [&too_deep](int depth, json::parse_event_t, json&) {
                if (depth > kMaxJsonDepth)
                    too_deep = true;
                return !too_deep;
            },
            true);
    } catch (const json::exception& e) {
        throw ProtocolError(Code::Malformed,
                            "the header is not valid JSON: " + text::json_error_text(e.what()));
    }
    if (too_deep) {
        throw ProtocolError(Code::Malformed, "the header nests deeper than " +
                                                 std::to_string(kMaxJsonDepth) + " levels");
    }
    if (!header.is_object()) {
        throw ProtocolError(Code::Malformed, std::string("the header must be a JSON object; got ") +
                                                 kind_of(header));
    }
    Message m;
    m.type = *type;
    m.header = std::move(header);
    if (copy_payload) {
        for (std::size_t i = 3; i < frames.size(); ++i)
            m.payload.emplace_back(frames[i]);
    }
    return m;
}

nlohmann::json error_header(const ProtocolError& error, std::optional<std::uint64_t> req) {
    json h{{"code", to_string(error.code())}, {"message", error.what()}};
    if (req)
        h["req"] = *req;
    if (!error.field().empty())
        h["field"] = error.field();
    if (error.code() == Code::UnsupportedVersion)
        h["supported"] = json::array({kVersion});
    return h;
}

std::optional<std::uint64_t> request_id_of(const nlohmann::json& header) {
    if (!header.is_object())
        return std::nullopt;
    const auto it = header.find("req");
    if (it == header.end() || !it->is_number_integer())
        return std::nullopt;
    if (it->is_number_unsigned()) {
        const auto v = it->get<std::uint64_t>();
        if (v <= (std::uint64_t(1) << 53))
            return v;
        return std::nullopt;
    }
    const auto v = it->get<std::int64_t>();
    if (v < 0 || v > (std::int64_t(1) << 53))
        return std::nullopt;
    return std::uint64_t(v);
}

// ---------------------------------------------------------------------------------------------
// HeaderReader

HeaderReader::HeaderReader(const json& object, std::string path, bool allow_unknown)
    : object_(object), path_(std::move(path)), allow_unknown_(allow_unknown) {
    if (!object_.is_object()) {
        throw ProtocolError(Code::InvalidField,
                            path_ + ": must be an object; got " + kind_of(object_), path_);
    }
}

bool HeaderReader::has(const char* key) const {
    seen_.emplace_back(key);
    const auto it = object_.find(key);
    return it != object_.end() && !it->is_null();
}

std::string HeaderReader::path_of(const char* key) const {
    return path_ + "." + text::shortened(key, text::kShownKeyBytes);
}

const json& HeaderReader::get(const char* key) const {
    seen_.emplace_back(key);
    const auto it = object_.find(key);
    if (it == object_.end() || it->is_null()) {
        throw ProtocolError(Code::InvalidField, path_of(key) + ": missing", path_of(key));
    }
    return *it;
}

std::int64_t HeaderReader::integer(const char* key, std::int64_t lo, std::int64_t hi) const {
    const json& v = get(key);
    const auto range = [&] {
        return path_of(key) + ": must be an integer in [" + std::to_string(lo) + ", " +
               std::to_string(hi) + "]";
    };
    if (!v.is_number_integer()) {
        throw ProtocolError(Code::InvalidField, range() + "; got " + kind_of(v), path_of(key));
    }
    if (v.is_number_unsigned() &&
        v.get<std::uint64_t>() > std::uint64_t(std::numeric_limits<std::int64_t>::max())) {
        throw ProtocolError(Code::InvalidField, range() + "; got " + v.dump(), path_of(key));
    }
    const auto x = v.get<std::int64_t>();
    if (x < lo || x > hi) {
        throw ProtocolError(Code::InvalidField, range() + "; got " + std::to_string(x),
                            path_of(key));
    }
    return x;
}

std::optional<std::int64_t> HeaderReader::opt_integer(const char* key, std::int64_t lo,
                                                      std::int64_t hi) const {
    if (!has(key))
        return std::nullopt;
    return integer(key, lo, hi);
}

double HeaderReader::number(const char* key) const {
    const json& v = get(key);
    if (!v.is_number()) {
        throw ProtocolError(Code::InvalidField,
                            path_of(key) + ": must be a number; got " + kind_of(v), path_of(key));
    }
    return v.get<double>();
}

bool HeaderReader::boolean(const char* key) const {
    const json& v = get(key);
    if (!v.is_boolean()) {
        throw ProtocolError(Code::InvalidField,
                            path_of(key) + ": must be true or false; got " + kind_of(v),
                            path_of(key));
    }
    return v.get<bool>();
}

std::optional<bool> HeaderReader::opt_boolean(const char* key) const {
    if (!has(key))
        return std::nullopt;
    return boolean(key);
}

std::string HeaderReader::string(const char* key, std::size_t min_bytes,
                                 std::size_t max_bytes) const {
    const json& v = get(key);
    if (!v.is_string()) {
        throw ProtocolError(Code::InvalidField,
                            path_of(key) + ": must be a string; got " + kind_of(v), path_of(key));
    }
    const auto& s = v.get_ref<const std::string&>();
    if (s.size() < min_bytes || s.size() > max_bytes) {
        throw ProtocolError(Code::InvalidField,
                            path_of(key) + ": must have " + std::to_string(min_bytes) + " to " +
                                std::to_string(max_bytes) + " bytes; got " +
                                std::to_string(s.size()),
                            path_of(key));
    }
    return s;
}

std::optional<std::string> HeaderReader::opt_string(const char* key, std::size_t min_bytes,
                                                    std::size_t max_bytes) const {
    if (!has(key))
        return std::nullopt;
    return string(key, min_bytes, max_bytes);
}

const json& HeaderReader::array(const char* key, std::size_t max_items) const {
    const json& v = get(key);
    if (!v.is_array()) {
        throw ProtocolError(Code::InvalidField,
                            path_of(key) + ": must be an array; got " + kind_of(v), path_of(key));
    }
    if (v.size() > max_items) {
        throw ProtocolError(Code::InvalidField,
                            path_of(key) + ": at most " + std::to_string(max_items) +
                                " items; got " + std::to_string(v.size()),
                            path_of(key));
    }
    return v;
}

const json& HeaderReader::object(const char* key) const {
    const json& v = get(key);
    if (!v.is_object()) {
        throw ProtocolError(Code::InvalidField,
                            path_of(key) + ": must be an object; got " + kind_of(v), path_of(key));
    }
    return v;
}

const json& HeaderReader::any(const char* key) const {
    return get(key);
}

void HeaderReader::finish() const {
    if (allow_unknown_)
        return;
    for (const auto& [key, value] : object_.items()) {
        if (std::find(seen_.begin(), seen_.end(), key) == seen_.end()) {
            // The key is the peer's: shown shortened, or the error reply would not fit.
            const std::string at = path_ + "." + text::shortened(key, text::kShownKeyBytes);
            throw ProtocolError(Code::InvalidField, at + ": unknown field", at);
        }
    }
}

} // namespace dlsm::protocol
