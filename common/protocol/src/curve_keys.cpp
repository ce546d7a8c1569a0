// CURVE key files (curve_keys.hpp).
#include "dlsm/protocol/curve_keys.hpp"

#include <sys/stat.h>

#include <fstream>
#include <sstream>

#include <zmq.h>

#include "dlsm/base/atomic_file.hpp"
#include "dlsm/base/error.hpp"

namespace dlsm {

namespace fs = std::filesystem;

namespace {

// A file only its owner can read (0600), written whole or not at all; with `exclusive` an
// existing file is never replaced (a key pair, once made, stays).
void write_private(const fs::path& path, const std::string& text, bool exclusive) {
    std::error_code ec;
    if (!path.parent_path().empty())
        fs::create_directories(path.parent_path(), ec);
    write_file_atomic(path, text, {.mode = 0600, .replace = !exclusive});
}

std::optional<std::string> read_text(const fs::path& path) {
    std::ifstream in(path);
    if (!in)
        return std::nullopt;
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
}

} // namespace

bool is_z85_key(const std::string& key) {
    static const std::string alphabet =
        "0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ.-:+=^!/*?&<>()[]{}@%$#";
    return key.size() == 40 && key.find_first_not_of(alphabet) == std::string::npos;
}

CurveKeyPair make_curve_key_pair() {
    char pub[41] = {}, sec[41] = {};
    if (zmq_curve_keypair(pub, sec) != 0) {
        throw Error(ErrorCode::Internal, std::string("zmq_curve_keypair: ") +
                                             zmq_strerror(zmq_errno()) +
                                             " (libzmq without CURVE?)");
    }
    return {pub, sec};
}

void save_key_pair(const fs::path& path, const CurveKeyPair& pair) {
    write_private(path,
                  "# dlsm CURVE key pair: keep this file secret (mode 0600); share only the public "
                  "line\npublic " +
                      pair.public_key + "\nsecret " + pair.secret_key + "\n",
                  true);
}

std::optional<CurveKeyPair> load_key_pair(const fs::path& path) {
    const auto text = read_text(path);
    if (!text)
        return std::nullopt;
    struct stat st {};
    if (::stat(path.c_str(), &st) == 0 && (st.st_mode & 077) != 0) {
        throw Error(ErrorCode::Io,
                    path.string() +
                        ": a secret key file must be readable by its owner only (chmod 600)");
    }
    CurveKeyPair p;
    std::istringstream in(*text);
    std::string line;
    int n = 0;
    while (std::getline(in, line)) {
        ++n;
        if (line.empty() || line[0] == '#')
            continue;
        std::istringstream words(line);
        std::string field, value;
        words >> field >> value;
        if ((field != "public" && field != "secret") || !is_z85_key(value)) {
            throw Error(ErrorCode::InvalidConfig,
                        path.string() + ":" + std::to_string(n) +
                            ": expected `public KEY` or `secret KEY` (40 Z85 characters)");
        }
        (field == "public" ? p.public_key : p.secret_key) = value;
    }
    if (p.public_key.empty() || p.secret_key.empty()) {
        throw Error(ErrorCode::InvalidConfig,
                    path.string() + ": needs both a `public` and a `secret` line");
    }
    char derived[41] = {};
    if (zmq_curve_public(derived, p.secret_key.c_str()) != 0 || p.public_key != derived) {
        throw Error(ErrorCode::InvalidConfig,
                    path.string() + ": the public key does not belong to the secret key");
    }
    return p;
}

CurveKeyPair load_or_make_key_pair(const fs::path& path) {
    if (auto p = load_key_pair(path))
        return *p;
    CurveKeyPair p = make_curve_key_pair();
    try {
        save_key_pair(path, p);
    } catch (const Error&) {
        if (auto q = load_key_pair(path))
            return *q; // made by someone else meanwhile
        throw;
    }
    return p;
}

std::vector<KeyEntry> load_key_list(const fs::path& path) {
    std::vector<KeyEntry> out;
    const auto text = read_text(path);
    if (!text)
        return out;
    std::istringstream in(*text);
    std::string line;
    int n = 0;
    while (std::getline(in, line)) {
        ++n;
        const auto first = line.find_first_not_of(" \t");
        if (first == std::string::npos || line[first] == '#')
            continue;
        std::istringstream words(line);
        KeyEntry e;
        words >> e.key >> e.name;
        std::string extra;
        if (!is_z85_key(e.key)) {
            throw Error(ErrorCode::InvalidConfig, path.string() + ":" + std::to_string(n) + ": \"" +
                                                      e.key +
                                                      "\" is not a public key (40 Z85 characters)");
        }
        if (e.name.empty() || (words >> extra)) {
            throw Error(ErrorCode::InvalidConfig,
                        path.string() + ":" + std::to_string(n) +
                            ": expected `KEY NAME` (one name, no spaces)");
        }
        out.push_back(e);
    }
    return out;
}

void append_key_list(const fs::path& path, const KeyEntry& entry) {
    std::string text = read_text(path).value_or("");
    if (!text.empty() && text.back() != '\n')
        text += '\n';
    text += entry.key + " " + entry.name + "\n";
    write_private(path, text, false);
}

} // namespace dlsm
