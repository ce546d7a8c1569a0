// The unread replies of each connection and user (reply_ledger.hpp).
#include "reply_ledger.hpp"

namespace dlsm::server {

namespace {

// One frame's buffer and the counters it is charged to; freed by libzmq through release().
struct Held {
    std::shared_ptr<ReplyLedger::Counter> conn, user;
    std::string text;            // a copied frame, or
    std::unique_ptr<char[]> raw; // a payload read in place
    std::size_t size = 0;
};

// libzmq's free function (any thread).
void release(void*, void* hint) {
    auto* h = static_cast<Held*>(hint);
    h->conn->bytes.fetch_sub(std::int64_t(h->size), std::memory_order_relaxed);
    if (h->user)
        h->user->bytes.fetch_sub(std::int64_t(h->size), std::memory_order_relaxed);
    delete h;
}

} // namespace

ReplyLedger::Conn& ReplyLedger::conn(const std::string& routing) {
    Conn& c = conns_[routing];
    if (!c.user) {
        // A push to a connection never bound (or forgotten): charged to no user but itself.
        c.user = std::make_shared<Counter>();
    }
    return c;
}

void ReplyLedger::bind(const std::string& routing, const std::string& user, std::int64_t now_ms) {
    auto& u = users_[user];
    if (!u)
        u = std::make_shared<Counter>();
    Conn& c = conns_[routing];
    if (c.user != u) {
        // Bytes already charged stay with the counter they were charged to.
        c.user = u;
    }
    c.last_ms = now_ms;
}

zmq::message_t ReplyLedger::make(const std::string& routing, std::string text,
                                 std::unique_ptr<char[]> raw, std::size_t size, char** out) {
    Conn& c = conn(routing);
    auto* h = new Held{c.bytes, c.user, std::move(text), std::move(raw), size};
    // Never a null buffer: libzmq would make an empty message and never call release().
    char* data = h->raw ? h->raw.get() : h->text.data();
    c.bytes->bytes.fetch_add(std::int64_t(size), std::memory_order_relaxed);
    c.user->bytes.fetch_add(std::int64_t(size), std::memory_order_relaxed);
    if (out)
        *out = data;
    try {
        return zmq::message_t(data, size, &release, h);
    } catch (...) {
        release(data, h);
        throw;
    }
}

zmq::message_t ReplyLedger::frame(const std::string& routing, std::string_view data) {
    return make(routing, std::string(data), nullptr, data.size(), nullptr);
}

zmq::message_t ReplyLedger::frame(const std::string& routing, std::size_t size, char** out) {
    return make(routing, {}, std::unique_ptr<char[]>(new char[size ? size : 1]), size, out);
}

std::int64_t ReplyLedger::connection_bytes(const std::string& routing) const {
    const auto it = conns_.find(routing);
    return it == conns_.end() ? 0 : it->second.bytes->bytes.load(std::memory_order_relaxed);
}

std::int64_t ReplyLedger::user_bytes(const std::string& user) const {
    const auto it = users_.find(user);
    return it == users_.end() ? 0 : it->second->bytes.load(std::memory_order_relaxed);
}

void ReplyLedger::forget_idle(std::int64_t now_ms, std::int64_t idle_ms) {
    for (auto it = conns_.begin(); it != conns_.end();) {
        if (now_ms - it->second.last_ms > idle_ms && it->second.bytes->bytes.load() == 0) {
            it = conns_.erase(it);
        } else {
            ++it;
        }
    }
}

} // namespace dlsm::server
