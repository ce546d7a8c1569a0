#pragma once
// Authentication of dlsmd's TCP clients (docs/PROTOCOL.md, "Authentication and authorisation"):
// the ZAP handler of the CURVE endpoint. libzmq asks it about every CURVE handshake (on
// inproc://zeromq.zap.01); it accepts a client's public key only if STATE_DIR/authorized_clients
// lists it, and answers with the user the key belongs to as ZAP User-Id: the identity every
// request of that connection is executed as (server.cpp reads it from the message's
// "User-Id" property). The routing id is never an identity.
//
// Single-threaded: the daemon's loop polls socket() and calls handle_all(); the file is read
// again when it changes (size, mtime, inode), so keys are added without a restart. The ZAP reply
// also names the client's key (metadata property kKeyProperty of every message of the
// connection): the loop asks still_authorised() at every request, so a key removed from the
// file loses its open connections at their next request.

#include <sys/types.h>

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>

#include <zmq.hpp>

namespace dlsm::server {

class ZapHandler {
public:
    // Binds the ZAP endpoint in `ctx`: must happen before any CURVE socket of `ctx` binds.
    ZapHandler(zmq::context_t& ctx, std::filesystem::path authorized_file);
    zmq::socket_t& socket() { return sock_; }
    // Answers every pending ZAP request (non-blocking).
    void handle_all();
    // Does authorized_clients (read again if it changed) still list `key` (Z85) as `user`?
    bool still_authorised(const std::string& key, const std::string& user);

    // The ZAP metadata property that carries the client's Z85 public key.
    static constexpr const char* kKeyProperty = "X-Dlsm-Client-Key";

private:
    void reload_if_changed();

    zmq::socket_t sock_;
    std::filesystem::path file_;
    std::map<std::string, std::string> users_; // Z85 public key → user
    std::int64_t mtime_ns_ = -1, size_ = -1;
    ino_t ino_ = 0;
};

// A user name from authorized_clients: 1 … 64 of A-Z a-z 0-9 . _ @ - (it names job owners).
bool is_user_name(const std::string& name);

} // namespace dlsm::server
