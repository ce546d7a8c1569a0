#pragma once
// The client's configuration folder: CURVE key pair, pinned daemon keys and saved server
// profiles (docs/PROTOCOL.md, "Authentication and authorisation"):
//   CONFIG_DIR/client.key      the client's key pair (`dlsm keys init`), 0600
//   CONFIG_DIR/known_daemons   `<daemon public key> <server address>` lines: pinned on first use
//   CONFIG_DIR/servers.json    {"NAME": {"server": "ssh://…", "ssh_key": …, "known_hosts": …,
//                               "remote_dlsmd": …, "server_key": …}}: `--server NAME`

#include <filesystem>
#include <optional>
#include <string>

#include "dlsm/protocol/curve_keys.hpp"

namespace CLI {
class App;
}

namespace dlsm::client {

struct ServerOptions;

// $DLSM_CONFIG_DIR, else $XDG_CONFIG_HOME/dlsm, else ~/.config/dlsm.
std::filesystem::path config_dir();
std::filesystem::path client_key_path();
// The client's key pair; throws UsageError saying to run `dlsm keys init` when there is none.
CurveKeyPair client_key_pair();
// The daemon key pinned for `server`, if any.
std::optional<std::string> pinned_daemon_key(const std::string& server);
// Throws UsageError (with both keys) when another key than `key` is pinned for `server`: the
// daemon changed its key or someone is impersonating it. Writes nothing.
void check_daemon_key(const std::string& server, const std::string& key);
// Pins `key` for `server` on first use (check_daemon_key first). Callers pin only a key the
// daemon has proved it holds: a reply received over CURVE with it, or a key learned over an
// authenticated SSH session. A wrong key given by hand must never be pinned.
void pin_daemon_key(const std::string& server, const std::string& key);
// `--server NAME` (no "://"): fills `o` from the profile NAME (command-line values win).
// Throws UsageError naming the profile and the field.
void apply_profile(ServerOptions& o);

// `dlsm keys init|show` (job_keys.cpp).
void add_keys_commands(CLI::App& app);

} // namespace dlsm::client
