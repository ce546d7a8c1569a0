#include "dlsm/base/untrusted_text.hpp"

#include "dlsm/base/hex.hpp"

namespace dlsm::text {

std::string shortened(std::string_view text, std::size_t max_bytes) {
    if (text.size() <= max_bytes)
        return std::string(text);
    std::size_t n = max_bytes;
    while (n > 0 && (static_cast<unsigned char>(text[n]) & 0xc0) == 0x80)
        --n;
    return std::string(text.substr(0, n)) + "…";
}

std::string json_error_text(std::string_view what) {
    constexpr std::string_view mark = "last read: '";
    const std::size_t open = what.find(mark);
    const std::size_t close = what.rfind('\'');
    if (open == std::string_view::npos || close < open + mark.size())
        return shortened(what, 400);
    const std::size_t start = open + mark.size();
    const std::string text = std::string(what.substr(0, start)) +
                             shortened(what.substr(start, close - start), 40) +
                             std::string(what.substr(close));
    return shortened(text, 400);
}

std::string quoted(std::string_view text, std::size_t max_bytes, Escape escape) {
    std::string out = "\"";
    for (std::size_t i = 0; i < text.size() && i < max_bytes; ++i) {
        const auto c = static_cast<unsigned char>(text[i]);
        const bool plain = escape == Escape::Controls
                               ? c >= 0x20 && c != 0x7f
                               : c >= 0x20 && c < 0x7f && c != '"' && c != '\\';
        if (plain) {
            out += static_cast<char>(c);
        } else {
            out += "\\x";
            append_hex(out, c);
        }
    }
    if (text.size() > max_bytes)
        out += "…";
    return out + "\"";
}

} // namespace dlsm::text
