#pragma once
// Names that arrive from the network and end up as file names or keys: upload paths, job ids,
// idempotency keys, client ids and job names (docs/PROTOCOL.md, "Names"). Every check throws
// ProtocolError with a message that names the rule broken; none of them touches the disk.

#include <cstddef>
#include <string>
#include <string_view>

namespace dlsm::protocol {

inline constexpr std::size_t kMaxNameBytes = 1024;     // an upload path, all components
inline constexpr std::size_t kMaxComponentBytes = 255; // one component (NAME_MAX)
inline constexpr std::size_t kMaxComponents = 32;
inline constexpr std::size_t kMaxKeyBytes = 128; // idempotency keys, client ids
inline constexpr std::size_t kMaxJobNameBytes = 128;
inline constexpr std::size_t kJobIdLength = 12;          // lower-case hex digits
inline constexpr std::string_view kPartSuffix = ".part"; // reserved: receivers write name.part

// An upload (or result) path relative to the job's folder: 1…kMaxNameBytes bytes of UTF-8, no
// NUL, C0/C1 control character or DEL, no backslash; '/'-separated components, none empty
// (no leading '/', so no absolute path; no "//", no trailing '/'), none "." or "..", each at
// most kMaxComponentBytes, at most kMaxComponents of them; the last does not end in ".part".
// Throws ProtocolError(InvalidName, "<what> \"<name>\": <rule>") naming `what` (e.g. the JSON
// path of the field).
void check_upload_name(std::string_view name, const std::string& what);

// kJobIdLength lower-case hex digits. Throws ProtocolError(InvalidField) naming `what`.
void check_job_id(std::string_view id, const std::string& what);
bool is_job_id(std::string_view id);

// Idempotency keys and client ids: 1…kMaxKeyBytes of [A-Za-z0-9._:@-].
// Throws ProtocolError(InvalidField) naming `what`.
void check_key(std::string_view key, const std::string& what);

// A job's display name: 0…kMaxJobNameBytes of UTF-8 without control characters.
// Throws ProtocolError(InvalidField) naming `what`.
void check_job_name(std::string_view name, const std::string& what);

} // namespace dlsm::protocol
