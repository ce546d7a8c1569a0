#pragma once
// The dlsm wire protocol (docs/PROTOCOL.md): message types, error codes, limits, and the
// encoding of a message as a vector of frames (byte strings). No sockets here: the daemon
// (server/) and the client (client/) move the frames over ZeroMQ; this layer only builds and
// checks them, so that every rule of the grammar is tested without a network.
//
// A message is the frames
//   0  protocol tag   "DLSM/<version>"            (ASCII; this code speaks version 1)
//   1  message type  e.g. "submit"               (ASCII, [a-z_]{1,32})
//   2  header        one JSON object, UTF-8      (<= kMaxHeaderBytes, depth <= kMaxJsonDepth)
//   3… payload       binary frames               (file bytes are never JSON-encoded)
// at most kMaxFrames frames, each <= kMaxFrameBytes. A ROUTER prepends the peer's routing id;
// that frame is not part of the message and is stripped before decode().

#include <cstddef>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

namespace dlsm::protocol {

inline constexpr int kVersion = 1;
inline constexpr std::string_view kTagPrefix = "DLSM/";

// Limits (docs/PROTOCOL.md, "Limits").
inline constexpr std::size_t kMaxHeaderBytes = 64 * 1024;      // frame 2
inline constexpr std::size_t kMaxFrameBytes = 2 * 1024 * 1024; // any frame, checked by decode()
inline constexpr std::size_t kMaxFrames = 8;                   // frames of one message
inline constexpr int kMaxJsonDepth = 8;                        // nesting of the header
// ZMQ_MAXMSGSIZE of both sockets: a frame above it makes libzmq drop the connection (no reply
// is possible: the frame is never delivered). Frames between kMaxFrameBytes and this get the
// error frame_too_large.
inline constexpr std::int64_t kTransportMaxFrameBytes = 8 * 1024 * 1024;
inline constexpr std::size_t kMaxChunkBytes = 1024 * 1024; // length of one chunk request
inline constexpr std::size_t kDefaultChunkBytes = 1024 * 1024;
inline constexpr int kDefaultWindow = 8; // chunk requests in flight
inline constexpr int kMaxWindow = 64;
inline constexpr int kMaxEventsPerReply = 1000;
inline constexpr std::int64_t kMaxWaitMs = 30000; // events long-poll
// ZMTP heartbeats (ZMQ_HEARTBEAT_IVL / _TIMEOUT / _TTL), both ends.
inline constexpr int kHeartbeatIvlMs = 2000;
inline constexpr int kHeartbeatTimeoutMs = 10000;

// Error codes carried by `error` messages (header field `code`). Stable strings for scripts.
enum class Code {
    Malformed,          // frames missing or not in the grammar, header not a JSON object
    UnsupportedVersion, // protocol tag names another version (header `supported`)
    UnknownType,        // message type not known, or not a request
    HeaderTooLarge,     // header frame above kMaxHeaderBytes
    FrameTooLarge,      // a frame above kMaxFrameBytes
    TooManyFrames,      // more than kMaxFrames frames
    InvalidField,       // header field missing, unknown, of the wrong type or out of range
    InvalidName,        // an upload name breaks the naming rules
    InvalidModel,       // the uploaded model is refused by the validator (load_model)
    ChecksumMismatch,   // an uploaded file does not have its announced SHA-256
    QuotaExceeded,      // a per-user limit: upload quota, jobs in total, jobs waiting
    NoSpace,            // the upload would leave less than the daemon's reserve free
    ExceedsLimits,      // the job asks for more cores than the daemon may ever run
    UnknownJob,         // no such job (or not the caller's)
    InvalidState,       // the request is not allowed in the job's state
    KeyConflict,        // idempotency key reused with a different request
    NoSuchFile,         // the file is not (or not yet) a complete result of the job
    FileChanged,        // the file's content changed since the manifest the client used
    Busy,               // the daemon holds too many unread replies for this connection or user
    Unauthorized,       // the connection's CURVE key is no longer in authorized_clients
    Internal,           // the daemon failed (I/O); nothing was changed
};
const char* to_string(Code code);
std::optional<Code> code_from_string(std::string_view text);

// A protocol violation or a refused request: `code` goes to the peer with `what()` as the
// message; `field` is the JSON path of the offending header field ("" when none).
class ProtocolError : public std::runtime_error {
public:
    ProtocolError(Code code, const std::string& message, std::string field = {})
        : std::runtime_error(message), code_(code), field_(std::move(field)) {}
    Code code() const { return code_; }
    const std::string& field() const { return field_; }

private:
    Code code_;
    std::string field_;
};

// Message types. Requests go client → daemon; replies and pushes daemon → client
// (upload_get is the daemon asking the client for bytes: the receiver drives a transfer).
enum class Type {
    // requests
    Ping,
    Submit,
    UploadChunk,
    List,
    Status,
    Events,
    Cancel,
    Restart,
    Close,
    Manifest,
    ChunkGet,
    LogRead,
    Shutdown,
    // replies and daemon-initiated messages
    Pong,
    Submitted,
    UploadGet,
    UploadDone,
    JobList,
    JobStatus,
    EventList,
    Done,
    FileList,
    Chunk,
    LogData,
    Error,
};
const char* to_string(Type type);
std::optional<Type> type_from_string(std::string_view text);
bool is_request(Type type);

using Frames = std::vector<std::string>;

struct Message {
    Type type = Type::Ping;
    nlohmann::json header = nlohmann::json::object();
    std::vector<std::string> payload; // frames 3…

    Message() = default;
    Message(Type t, nlohmann::json h, std::vector<std::string> p = {})
        : type(t), header(std::move(h)), payload(std::move(p)) {}
};

// The frames of `message` (tag of kVersion). Throws ProtocolError(Internal) when the result
// would break a limit (header too large, too many frames, a frame too large): a bug of the
// sender, never sent.
Frames encode(const Message& message);

// Checks `frames` against the grammar, in this order: frame count (Malformed below 3,
// TooManyFrames above kMaxFrames), tag (Malformed if not "DLSM/<digits>", UnsupportedVersion for
// another version), type (UnknownType), header size (HeaderTooLarge), payload frame sizes
// (FrameTooLarge), header JSON (Malformed: not UTF-8 JSON, not an object, deeper than
// kMaxJsonDepth). A receiver may stop storing frames after kMaxFrames + 1 of them (and drain
// the rest): the message is refused as TooManyFrames all the same.
Message decode(const Frames& frames);
// The same checks on frames held elsewhere (e.g. in ZeroMQ messages); the payload is copied
// into the Message only when `copy_payload` (a receiver of large chunks keeps its own frames
// and reads the payload from them, without a copy).
Message decode(const std::vector<std::string_view>& frames, bool copy_payload);

// The header of an `error` reply: {"code", "message", "req"?, "field"?}.
nlohmann::json error_header(const ProtocolError& error, std::optional<std::uint64_t> req);

// Strict reader of a header object, used for every request the daemon accepts and every reply
// the client reads. Each accessor checks presence, type and range and throws
// ProtocolError(InvalidField, "<path>: <what>", path). finish() refuses keys that were never
// asked for (strict requests); replies are read with `allow_unknown` so newer daemons may add
// fields.
class HeaderReader {
public:
    explicit HeaderReader(const nlohmann::json& object, std::string path = "header",
                          bool allow_unknown = false);

    bool has(const char* key) const;
    std::int64_t integer(const char* key, std::int64_t lo, std::int64_t hi) const;
    std::optional<std::int64_t> opt_integer(const char* key, std::int64_t lo,
                                            std::int64_t hi) const;
    double number(const char* key) const;
    bool boolean(const char* key) const;
    std::optional<bool> opt_boolean(const char* key) const;
    // A UTF-8 string of max_bytes at most (min_bytes at least).
    std::string string(const char* key, std::size_t min_bytes, std::size_t max_bytes) const;
    std::optional<std::string> opt_string(const char* key, std::size_t min_bytes,
                                          std::size_t max_bytes) const;
    const nlohmann::json& array(const char* key, std::size_t max_items) const;
    const nlohmann::json& object(const char* key) const;
    const nlohmann::json& any(const char* key) const;
    // "<path>.<key>", the key shortened to text::kShownKeyBytes (the reader's own keys are
    // short; an untrusted one must not make an error outgrow its reply).
    std::string path_of(const char* key) const;
    const std::string& path() const { return path_; }
    // Refuses keys not asked for (unless allow_unknown).
    void finish() const;

private:
    const nlohmann::json& get(const char* key) const;
    const nlohmann::json& object_;
    std::string path_;
    bool allow_unknown_;
    mutable std::vector<std::string> seen_;
};

// Request id of a request header (field `req`, 0 … 2^53): nullopt if absent or not a valid
// number (for error replies to a request that could not be read).
std::optional<std::uint64_t> request_id_of(const nlohmann::json& header);

} // namespace dlsm::protocol
