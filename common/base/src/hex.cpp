#include "dlsm/base/hex.hpp"

#include <sys/random.h>

#include <cerrno>
#include <cstring>

#include "dlsm/base/error.hpp"

namespace dlsm {

void append_hex(std::string& out, unsigned char byte) {
    static constexpr char kDigits[] = "0123456789abcdef";
    out += kDigits[byte >> 4];
    out += kDigits[byte & 15];
}

std::string to_hex(const void* data, std::size_t size) {
    const auto* bytes = static_cast<const unsigned char*>(data);
    std::string out;
    out.reserve(2 * size);
    for (std::size_t i = 0; i < size; ++i)
        append_hex(out, bytes[i]);
    return out;
}

std::string random_hex(std::size_t n_bytes) {
    std::string bytes(n_bytes, '\0');
    std::size_t got = 0;
    while (got < n_bytes) {
        const ssize_t n = ::getrandom(bytes.data() + got, n_bytes - got, 0);
        if (n < 0) {
            if (errno == EINTR)
                continue;
            throw Error(ErrorCode::Io, std::string("getrandom: ") + std::strerror(errno));
        }
        got += std::size_t(n);
    }
    return to_hex(bytes);
}

} // namespace dlsm
