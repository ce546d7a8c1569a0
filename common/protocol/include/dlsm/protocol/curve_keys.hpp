#pragma once
// CURVE keys of the daemon and the client (docs/PROTOCOL.md, "Authentication and
// authorisation"): Z85 text (40 characters per key), made with libzmq's zmq_curve_keypair.
//
// Files (all written atomically, secret ones 0600, never overwritten):
//   key pair      "# dlsm CURVE key pair …" comment lines, then `public <Z85>` and `secret <Z85>`
//   key list      one `<Z85 public key> <name>` per line, '#' comments: the daemon's authorised
//                 clients (name = the user the key acts as) and the client's pinned daemon keys
//                 (name = the server address)

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace dlsm {

struct CurveKeyPair {
    std::string public_key; // Z85, 40 characters
    std::string secret_key; // Z85, 40 characters
};

// A new key pair. Throws Error(Internal) if libzmq has no CURVE (built without libsodium).
CurveKeyPair make_curve_key_pair();
// 40 characters of the Z85 alphabet.
bool is_z85_key(const std::string& key);

// Writes `pair` to `path` (0600, temp name + rename); refuses to replace an existing file.
void save_key_pair(const std::filesystem::path& path, const CurveKeyPair& pair);
// The pair in `path`, nullopt if the file does not exist. Throws Error(InvalidConfig) naming the
// file and line when it is malformed, Error(Io) when it is readable by others than its owner.
std::optional<CurveKeyPair> load_key_pair(const std::filesystem::path& path);
// Loads the pair at `path`, making one first if the file does not exist.
CurveKeyPair load_or_make_key_pair(const std::filesystem::path& path);

struct KeyEntry {
    std::string key;  // Z85 public key
    std::string name; // user name (authorised clients) or server address (pinned keys)
};
// The entries of a key list; empty if the file does not exist. Throws Error(InvalidConfig)
// naming the file, the line number and the bad value.
std::vector<KeyEntry> load_key_list(const std::filesystem::path& path);
// Appends one entry (creating the file 0600 if needed).
void append_key_list(const std::filesystem::path& path, const KeyEntry& entry);

} // namespace dlsm
