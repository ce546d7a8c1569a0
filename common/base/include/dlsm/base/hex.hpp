#pragma once
// Lower-case hexadecimal (dlsm_base): digests, random ids and the \xNN escapes of messages.

#include <cstddef>
#include <string>
#include <string_view>

namespace dlsm {

// Appends the two lower-case hex digits of `byte` to `out`.
void append_hex(std::string& out, unsigned char byte);

// 2n lower-case hex digits of the n bytes at `data`.
std::string to_hex(const void* data, std::size_t size);
inline std::string to_hex(std::string_view bytes) {
    return to_hex(bytes.data(), bytes.size());
}

// `n_bytes` random bytes (getrandom, the kernel's CSPRNG) as 2n lower-case hex digits. Throws
// Error(Io) "getrandom: <reason>" when the kernel refuses.
std::string random_hex(std::size_t n_bytes);

} // namespace dlsm
