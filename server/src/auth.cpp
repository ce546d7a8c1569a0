// The ZAP handler (auth.hpp).
#include "auth.hpp"

#include <sys/stat.h>

#include <vector>

#include <spdlog/spdlog.h>
#include <zmq_addon.hpp>

#include "dlsm/base/error.hpp"
#include "dlsm/protocol/curve_keys.hpp"

namespace dlsm::server {

bool is_user_name(const std::string& name) {
    if (name.empty() || name.size() > 64)
        return false;
    for (char c : name) {
        const bool ok = (c >= '0' && c <= '9') || (c >= 'a' && c <= 'z') ||
                        (c >= 'A' && c <= 'Z') || c == '.' || c == '_' || c == '@' || c == '-';
        if (!ok)
            return false;
    }
    return true;
}

ZapHandler::ZapHandler(zmq::context_t& ctx, std::filesystem::path authorized_file)
    : sock_(ctx, zmq::socket_type::rep), file_(std::move(authorized_file)) {
    sock_.set(zmq::sockopt::linger, 0);
    sock_.bind("inproc://zeromq.zap.01");
    reload_if_changed();
}

void ZapHandler::reload_if_changed() {
    struct stat st {};
    if (::stat(file_.c_str(), &st) != 0) {
        if (size_ != -2)
            spdlog::warn("{} does not exist: no CURVE client is accepted", file_.string());
        users_.clear();
        size_ = -2;
        return;
    }
    const std::int64_t mtime = std::int64_t(st.st_mtim.tv_sec) * 1000000000 + st.st_mtim.tv_nsec;
    if (mtime == mtime_ns_ && std::int64_t(st.st_size) == size_ && st.st_ino == ino_)
        return;
    mtime_ns_ = mtime;
    size_ = std::int64_t(st.st_size);
    ino_ = st.st_ino;
    try {
        std::map<std::string, std::string> users;
        for (const auto& e : load_key_list(file_)) {
            if (!is_user_name(e.name)) {
                throw Error(ErrorCode::InvalidConfig,
                            file_.string() + ": user \"" + e.name +
                                "\" is not 1 … 64 of A-Z a-z 0-9 . _ @ -");
            }
            users[e.key] = e.name;
        }
        users_ = std::move(users);
        spdlog::info("{}: {} authorised client key(s)", file_.string(), users_.size());
    } catch (const std::exception& e) {
        // A broken file authorises nobody (fail closed) until it is fixed.
        users_.clear();
        spdlog::error("{} (no CURVE client is accepted until it is fixed)", e.what());
    }
}

void ZapHandler::handle_all() {
    while (true) {
        std::vector<zmq::message_t> req;
        if (!zmq::recv_multipart(sock_, std::back_inserter(req), zmq::recv_flags::dontwait))
            return;
        // version, request id, domain, address, identity, mechanism, credentials…
        std::string status = "400", text = "refused", user, metadata;
        if (req.size() >= 6 && req[0].to_string() == "1.0") {
            const std::string mechanism = req[5].to_string();
            if (mechanism == "CURVE" && req.size() >= 7 && req[6].size() == 32) {
                reload_if_changed();
                char z85[41] = {};
                zmq_z85_encode(z85, static_cast<const std::uint8_t*>(req[6].data()), 32);
                if (auto it = users_.find(z85); it != users_.end()) {
                    status = "200";
                    text = "OK";
                    user = it->second;
                    // ZMTP metadata: name length (1 byte), name, value length (4 bytes, big
                    // endian), value.
                    const std::string name = kKeyProperty, value = z85;
                    metadata.push_back(char(name.size()));
                    metadata += name;
                    for (int shift : {24, 16, 8, 0})
                        metadata.push_back(char((value.size() >> shift) & 0xff));
                    metadata += value;
                } else {
                    text = "client key not authorised";
                    spdlog::warn("refused a CURVE client from {}: key {} is not in {}",
                                 req[3].to_string(), z85, file_.string());
                }
            } else {
                text = "mechanism " + mechanism + " not accepted";
                spdlog::warn("refused a client from {}: mechanism {}", req[3].to_string(),
                             mechanism);
            }
        }
        const std::string request_id = req.size() >= 2 ? req[1].to_string() : std::string();
        const std::vector<std::string> reply{"1.0", request_id, status, text, user, metadata};
        for (std::size_t i = 0; i < reply.size(); ++i) {
            sock_.send(zmq::buffer(reply[i]),
                       i + 1 < reply.size() ? zmq::send_flags::sndmore : zmq::send_flags::none);
        }
    }
}

bool ZapHandler::still_authorised(const std::string& key, const std::string& user) {
    reload_if_changed();
    const auto it = users_.find(key);
    return it != users_.end() && it->second == user;
}

} // namespace dlsm::server
