#pragma once
// Where client and daemon meet (dlsm_protocol): the local daemon's state folder, in which it
// publishes its endpoint, and which endpoints are on this machine only.

#include <filesystem>
#include <string_view>

namespace dlsm::protocol {

// The local daemon's state folder: $DLSM_STATE_DIR, else $XDG_STATE_HOME/dlsm, else
// ~/.local/state/dlsm (/tmp/.local/state/dlsm without $HOME).
std::filesystem::path default_state_dir();

// Is the host of tcp://HOST:PORT a loopback address (127.0.0.0/8, [::1], localhost)? false
// for every other transport.
bool is_loopback_endpoint(std::string_view endpoint);

} // namespace dlsm::protocol
