#include "dlsm/protocol/endpoint.hpp"

#include <cstdlib>

namespace dlsm::protocol {

namespace fs = std::filesystem;

fs::path default_state_dir() {
    if (const char* d = std::getenv("DLSM_STATE_DIR"); d && *d)
        return d;
    if (const char* x = std::getenv("XDG_STATE_HOME"); x && *x)
        return fs::path(x) / "dlsm";
    const char* home = std::getenv("HOME");
    return fs::path(home && *home ? home : "/tmp") / ".local" / "state" / "dlsm";
}

bool is_loopback_endpoint(std::string_view ep) {
    if (ep.rfind("tcp://", 0) != 0)
        return false;
    const std::string_view hp = ep.substr(6);
    const std::string_view host = hp.substr(0, hp.rfind(':'));
    return host.rfind("127.", 0) == 0 || host == "[::1]" || host == "localhost";
}

} // namespace dlsm::protocol
