// `dlsm keys`, pinned daemon keys and server profiles (job_keys.hpp).
#include "job_keys.hpp"

#include <cstdlib>
#include <fstream>
#include <iostream>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "cli_support.hpp"
#include "commands.hpp"
#include "job_connection.hpp"

namespace dlsm::client {

namespace fs = std::filesystem;
using nlohmann::json;

fs::path config_dir() {
    if (const char* d = std::getenv("DLSM_CONFIG_DIR"); d && *d)
        return d;
    if (const char* x = std::getenv("XDG_CONFIG_HOME"); x && *x)
        return fs::path(x) / "dlsm";
    const char* home = std::getenv("HOME");
    return fs::path(home && *home ? home : "/tmp") / ".config" / "dlsm";
}

fs::path client_key_path() {
    return config_dir() / "client.key";
}

CurveKeyPair client_key_pair() {
    const auto p = load_key_pair(client_key_path());
    if (!p) {
        throw UsageError(
            "no client key in " + client_key_path().string() +
            ": make one with `dlsm keys init` and ask the daemon's administrator to add its public "
            "key to the daemon's authorized_clients file");
    }
    return *p;
}

std::optional<std::string> pinned_daemon_key(const std::string& server) {
    for (const auto& e : load_key_list(config_dir() / "known_daemons")) {
        if (e.name == server)
            return e.key;
    }
    return std::nullopt;
}

void check_daemon_key(const std::string& server, const std::string& key) {
    if (!is_z85_key(key))
        throw UsageError(server + ": the daemon's public key \"" + key +
                         "\" is not 40 Z85 characters");
    if (const auto pinned = pinned_daemon_key(server); pinned && *pinned != key) {
        throw UsageError(server + ": the daemon's CURVE key has CHANGED: pinned " + *pinned +
                         ", now " + key +
                         "; refusing to connect. If the daemon's key was replaced on purpose, "
                         "remove the line of " +
                         server + " from " + (config_dir() / "known_daemons").string());
    }
}

void pin_daemon_key(const std::string& server, const std::string& key) {
    check_daemon_key(server, key);
    if (!pinned_daemon_key(server))
        append_key_list(config_dir() / "known_daemons", {key, server});
}

void apply_profile(ServerOptions& o) {
    if (o.server.empty() || o.server.find("://") != std::string::npos)
        return;
    const fs::path file = config_dir() / "servers.json";
    std::ifstream in(file);
    if (!in) {
        throw UsageError("--server " + o.server +
                         ": not an address (tcp://, ipc://, ssh://) and there is no " +
                         file.string() + " with profiles");
    }
    const json all = json::parse(in, nullptr, false);
    if (!all.is_object())
        throw UsageError(file.string() + ": not a JSON object");
    if (!all.contains(o.server)) {
        throw UsageError("--server " + o.server + ": no profile of that name in " + file.string());
    }
    const json& p = all.at(o.server);
    const std::string where = file.string() + ": " + o.server;
    const auto text = [&](const char* field) -> std::optional<std::string> {
        if (!p.contains(field))
            return std::nullopt;
        if (!p.at(field).is_string())
            throw UsageError(where + "." + field + ": must be a string");
        return p.at(field).get<std::string>();
    };
    for (const auto& [k, v] : p.items()) {
        if (k != "server" && k != "ssh_key" && k != "ssh_key_passphrase_file" &&
            k != "known_hosts" && k != "remote_dlsmd" && k != "server_key" && k != "ssh_config" &&
            k != "ssh_jump") {
            throw UsageError(
                where + "." + k +
                ": unknown field (server, ssh_key, ssh_key_passphrase_file, known_hosts, "
                "remote_dlsmd, server_key, ssh_config, ssh_jump)");
        }
    }
    const auto server = text("server");
    if (!server || server->find("://") == std::string::npos) {
        throw UsageError(where + ".server: required, an address such as ssh://user@head-node");
    }
    o.server = *server;
    if (auto v = text("ssh_key"); v && o.ssh.identity.empty())
        o.ssh.identity = *v;
    if (auto v = text("ssh_key_passphrase_file"); v && o.ssh.passphrase_file.empty())
        o.ssh.passphrase_file = *v;
    if (auto v = text("known_hosts"); v && o.ssh.known_hosts.empty())
        o.ssh.known_hosts = *v;
    if (auto v = text("remote_dlsmd"); v && o.ssh.remote_dlsmd.empty())
        o.ssh.remote_dlsmd = *v;
    if (auto v = text("server_key"); v && o.server_key.empty())
        o.server_key = *v;
    if (auto v = text("ssh_config"); v && o.ssh.ssh_config.empty())
        o.ssh.ssh_config = *v;
    if (auto v = text("ssh_jump"); v && o.ssh.jump.empty())
        o.ssh.jump = *v;
}

void add_keys_commands(CLI::App& app) {
    auto* group =
        app.add_subcommand("keys", "the client's CURVE key pair (for tcp:// and ssh:// daemons)");
    group->require_subcommand(1);
    auto* init = group->add_subcommand(
        "init", "make the client's key pair (never replaces one); print the public key");
    init->callback([] {
        const fs::path path = client_key_path();
        if (load_key_pair(path)) {
            throw UsageError(
                path.string() +
                " already exists (a key pair is never replaced; `dlsm keys show` prints it)");
        }
        const CurveKeyPair p = make_curve_key_pair();
        save_key_pair(path, p);
        std::cerr
            << "dlsm: wrote " << path.string()
            << "; give the public key below to the daemon's administrator (authorized_clients)\n";
        std::cout << p.public_key << std::endl;
    });
    auto* show = group->add_subcommand("show", "print the client's public key");
    show->callback([] { std::cout << client_key_pair().public_key << std::endl; });
}

} // namespace dlsm::client
