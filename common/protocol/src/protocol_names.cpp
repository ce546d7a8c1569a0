// Checks of names that arrive from the network (protocol_names.hpp).
#include "dlsm/protocol/protocol_names.hpp"

#include <cstdint>

#include "dlsm/base/untrusted_text.hpp"
#include "dlsm/protocol/protocol.hpp"

namespace dlsm::protocol {

namespace {

// Decodes one UTF-8 sequence at text[i]; returns the code point and advances i, or -1 for an
// ill-formed sequence.
std::int32_t next_code_point(std::string_view text, std::size_t& i) {
    const auto b0 = static_cast<unsigned char>(text[i]);
    int len = 0;
    std::int32_t cp = 0;
    std::int32_t min = 0;
    if (b0 < 0x80) {
        ++i;
        return b0;
    } else if ((b0 & 0xe0) == 0xc0) {
        len = 2, cp = b0 & 0x1f, min = 0x80;
    } else if ((b0 & 0xf0) == 0xe0) {
        len = 3, cp = b0 & 0x0f, min = 0x800;
    } else if ((b0 & 0xf8) == 0xf0) {
        len = 4, cp = b0 & 0x07, min = 0x10000;
    } else {
        return -1;
    }
    if (i + std::size_t(len) > text.size())
        return -1;
    for (int k = 1; k < len; ++k) {
        const auto b = static_cast<unsigned char>(text[i + std::size_t(k)]);
        if ((b & 0xc0) != 0x80)
            return -1;
        cp = (cp << 6) | (b & 0x3f);
    }
    if (cp < min || cp > 0x10ffff || (cp >= 0xd800 && cp <= 0xdfff))
        return -1;
    i += std::size_t(len);
    return cp;
}

bool is_control(std::int32_t cp) {
    return cp < 0x20 || cp == 0x7f || (cp >= 0x80 && cp <= 0x9f);
}

// Printable form of an untrusted name for messages: 80 bytes at most, control bytes as \xNN
// (UTF-8 stays readable).
std::string shown(std::string_view s) {
    return text::quoted(s, 80, text::Escape::Controls);
}

[[noreturn]] void bad_name(const std::string& what, std::string_view name,
                           const std::string& rule) {
    throw ProtocolError(Code::InvalidName, what + " " + shown(name) + ": " + rule, what);
}

} // namespace

void check_upload_name(std::string_view name, const std::string& what) {
    if (name.empty())
        bad_name(what, name, "a name must not be empty");
    if (name.size() > kMaxNameBytes) {
        bad_name(what, name, "longer than " + std::to_string(kMaxNameBytes) + " bytes");
    }
    for (std::size_t i = 0; i < name.size();) {
        const std::int32_t cp = next_code_point(name, i);
        if (cp < 0)
            bad_name(what, name, "not valid UTF-8");
        if (cp == 0)
            bad_name(what, name, "contains a NUL character");
        if (is_control(cp))
            bad_name(what, name, "contains a control character");
        if (cp == '\\')
            bad_name(what, name, "contains a backslash (use '/' between folders)");
    }
    if (name.front() == '/')
        bad_name(what, name,
                 "an absolute path is not allowed (give a path relative to the model folder)");
    std::size_t components = 0;
    std::size_t start = 0;
    while (true) {
        const std::size_t end = name.find('/', start);
        const std::string_view part = name.substr(
            start, end == std::string_view::npos ? std::string_view::npos : end - start);
        if (part.empty())
            bad_name(what, name, "empty path component (\"//\" or a trailing '/')");
        if (part == "." || part == "..")
            bad_name(what, name, "\".\" and \"..\" components are not allowed");
        if (part.size() > kMaxComponentBytes) {
            bad_name(what, name,
                     "a component is longer than " + std::to_string(kMaxComponentBytes) + " bytes");
        }
        if (++components > kMaxComponents) {
            bad_name(what, name, "more than " + std::to_string(kMaxComponents) + " components");
        }
        if (end == std::string_view::npos) {
            if (part.size() >= kPartSuffix.size() &&
                part.substr(part.size() - kPartSuffix.size()) == kPartSuffix) {
                bad_name(what, name,
                         "names ending in \".part\" are reserved for partial transfers");
            }
            break;
        }
        start = end + 1;
    }
}

bool is_job_id(std::string_view id) {
    if (id.size() != kJobIdLength)
        return false;
    for (char c : id) {
        if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f')))
            return false;
    }
    return true;
}

void check_job_id(std::string_view id, const std::string& what) {
    if (!is_job_id(id)) {
        throw ProtocolError(Code::InvalidField,
                            what + ": " + shown(id) + " is not a job id (" +
                                std::to_string(kJobIdLength) + " lower-case hex digits)",
                            what);
    }
}

void check_key(std::string_view key, const std::string& what) {
    bool ok = !key.empty() && key.size() <= kMaxKeyBytes;
    for (char c : key) {
        ok = ok && ((c >= '0' && c <= '9') || (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') ||
                    c == '.' || c == '_' || c == ':' || c == '@' || c == '-');
    }
    if (!ok) {
        throw ProtocolError(Code::InvalidField,
                            what + ": " + shown(key) + " must be 1 to " +
                                std::to_string(kMaxKeyBytes) +
                                " characters of A-Z a-z 0-9 . _ : @ -",
                            what);
    }
}

void check_job_name(std::string_view name, const std::string& what) {
    if (name.size() > kMaxJobNameBytes) {
        throw ProtocolError(Code::InvalidField,
                            what + ": longer than " + std::to_string(kMaxJobNameBytes) + " bytes",
                            what);
    }
    for (std::size_t i = 0; i < name.size();) {
        const std::int32_t cp = next_code_point(name, i);
        if (cp < 0 || is_control(cp)) {
            throw ProtocolError(
                Code::InvalidField,
                what + ": " + shown(name) + " must be UTF-8 without control characters", what);
        }
    }
}

} // namespace dlsm::protocol
