#pragma once
// The bytes of replies dlsmd holds for its clients that they have not read yet, per connection
// (routing id) and per user (docs/PROTOCOL.md, "Limits that protect the daemon").
//
// Every frame the daemon sends is made here: a ZeroMQ message whose buffer the ledger owns and
// counts from the moment it is made (in the outbox) until libzmq releases it (written to the
// kernel, dropped at a full queue, or dropped with its connection). libzmq calls the release
// from its I/O thread: the counters are atomic; everything else is the loop's thread only.
//
// A client reads what it asked for before asking for more (the chunk window, §8): the sum of its
// unread replies is then at most window × chunk. A client that does not read makes the sum grow;
// the daemon refuses its requests for large replies beyond the limits (Server::admit, `busy`).

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <string_view>

#include <zmq.hpp>

namespace dlsm::server {

class ReplyLedger {
public:
    // Records that requests of connection `routing` are executed as `user` (each request).
    void bind(const std::string& routing, const std::string& user, std::int64_t now_ms);
    // A frame holding a copy of `data`, counted against `routing` (and its user).
    zmq::message_t frame(const std::string& routing, std::string_view data);
    // A frame of `size` uninitialised bytes, counted likewise; `*out` is its buffer.
    zmq::message_t frame(const std::string& routing, std::size_t size, char** out);
    // Unread bytes of one connection / of every connection of one user.
    std::int64_t connection_bytes(const std::string& routing) const;
    std::int64_t user_bytes(const std::string& user) const;
    // Forgets connections with nothing unread and no request for `idle_ms`.
    void forget_idle(std::int64_t now_ms, std::int64_t idle_ms);
    std::size_t connections() const { return conns_.size(); }

    struct Counter {
        std::atomic<std::int64_t> bytes{0};
    };

private:
    struct Conn {
        std::shared_ptr<Counter> bytes = std::make_shared<Counter>();
        std::shared_ptr<Counter> user;
        std::int64_t last_ms = 0;
    };
    Conn& conn(const std::string& routing);
    zmq::message_t make(const std::string& routing, std::string text, std::unique_ptr<char[]> raw,
                        std::size_t size, char** out);

    std::map<std::string, Conn> conns_;
    std::map<std::string, std::shared_ptr<Counter>> users_;
};

} // namespace dlsm::server
