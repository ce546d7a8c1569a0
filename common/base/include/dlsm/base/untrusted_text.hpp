#pragma once
// Untrusted text quoted in error messages (dlsm_base; used by the parsers of dlsm_model and
// dlsm_protocol). An error names the field and shows the value, but a key or token from the network
// or a model.json can be megabytes: messages quote it shortened, so that every refusal fits an
// error reply (kMaxHeaderBytes) and a job's state message stays small.
#include <cstddef>
#include <string>
#include <string_view>

namespace dlsm::text {

// Bytes of an untrusted key shown in a message or a JSON path (longer keys are cut).
inline constexpr std::size_t kShownKeyBytes = 64;

// At most `max_bytes` bytes of `text`, cut at a UTF-8 character boundary, with "…" appended
// when cut.
std::string shortened(std::string_view text, std::size_t max_bytes);

// nlohmann's description of a parse error, whose "last read: '<token>'" quotes the whole
// token read so far: the token shortened to 40 bytes, the whole to 400.
std::string json_error_text(std::string_view what);

// Which bytes quoted() writes as \xNN.
enum class Escape {
    Controls,     // < 0x20 and 0x7f (UTF-8 text stays readable)
    NonPrintable, // everything but printable ASCII, and '"' and '\\' (any bytes, e.g. a wire tag)
};

// `text` in double quotes for a message: at most `max_bytes` bytes shown, "…" appended when
// cut, the bytes `escape` names as \xNN.
std::string quoted(std::string_view text, std::size_t max_bytes, Escape escape);

} // namespace dlsm::text
