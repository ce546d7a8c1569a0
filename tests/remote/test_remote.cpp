// Remote and secure access (issue 6): the client reaches dlsmd through a real OpenSSH sshd
// (started by each test on a loopback port with generated host and user keys), CURVE on TCP
// endpoints with a ZAP handler, and per-user isolation. Each test case is its own ctest test.
#include <sys/stat.h>

#include <catch2/catch.hpp>

#include "remote_support.hpp"

using namespace dlsm::rtest;

namespace {

constexpr auto kLong = seconds(120);

// A test's world: a scratch folder, an sshd, a client configuration, a known_hosts file that
// knows the sshd's host key.
struct Remote {
    TempDir tmp;
    SshServer sshd;
    ClientConfig client;
    fs::path known_hosts;
    explicit Remote(const std::string& tag)
        : tmp(tag), sshd(tmp.path / "ssh"), client(tmp.path / "config", tmp.path),
          known_hosts(tmp.path / "known_hosts") {
        std::ofstream(known_hosts) << sshd.known_line();
    }
    // --server ssh://… and how to reach it (the key file, no agent).
    std::vector<std::string> ssh_args(const fs::path& state, bool with_key = true) const {
        std::vector<std::string> a{"--server",           sshd.url(state),  "--known-hosts",
                                   known_hosts.string(), "--remote-dlsmd", kDaemon};
        if (with_key) {
            a.emplace_back("--ssh-key");
            a.push_back(sshd.user_key().string());
        }
        return a;
    }
    Result dlsm(std::vector<std::string> args, const std::vector<std::string>& more_args,
                std::vector<std::string> env = {"SSH_AUTH_SOCK="},
                const ClientConfig* who = nullptr) const {
        args.insert(args.end(), more_args.begin(), more_args.end());
        return run_client(args, tmp.path, (who ? *who : client).env(std::move(env)), kLong);
    }
    // `dlsm COMMAND… SERVER_ARGS…` started in the background (stderr to scratch/ERR_NAME).
    Proc start(std::vector<std::string> command, const std::vector<std::string>& server_args,
               const std::string& err_name,
               std::vector<std::string> env = {"SSH_AUTH_SOCK="}) const {
        std::vector<std::string> argv{kClient};
        argv.insert(argv.end(), command.begin(), command.end());
        argv.insert(argv.end(), server_args.begin(), server_args.end());
        auto penv = mpi_env();
        for (const auto& e : client.env(std::move(env)))
            penv.push_back(e);
        return Proc(argv, tmp.path / err_name, penv);
    }
};

std::string public_key_of_daemon(const fs::path& state) {
    std::istringstream in(slurp(state / "server.key"));
    std::string line;
    while (std::getline(in, line)) {
        if (line.rfind("public ", 0) == 0)
            return line.substr(7);
    }
    return {};
}

std::string job_of(const Result& r) {
    INFO(r.err);
    REQUIRE(r.status == 0);
    std::string id = r.out.substr(0, r.out.find('\n'));
    REQUIRE(dlsm::protocol::is_job_id(id));
    return id;
}

// Every result file fetched into `out` has the bytes of the daemon's copy.
void check_fetched(const fs::path& out, const fs::path& results) {
    int files = 0;
    for (const auto& e : fs::recursive_directory_iterator(out)) {
        if (!e.is_regular_file())
            continue;
        const std::string rel = fs::relative(e.path(), out).string();
        if (rel.rfind("merged", 0) == 0 || rel == ".dlsm-fetch.json")
            continue;
        INFO(rel);
        CHECK(e.path().extension() != ".part");
        CHECK(dlsm::sha256_file(e.path()) == dlsm::sha256_file(results / rel));
        ++files;
    }
    CHECK(files >= 3);
}

} // namespace

TEST_CASE(
    "through the SSH tunnel: submit, watch, fetch --follow and merge give the same bits as locally",
    "[ssh-flow]") {
    Remote r("sflow");
    make_bar(r.tmp.path / "model", 1500, 6, 12.0);
    const fs::path state = r.tmp.path / "state";
    Daemon d(state, {}, true); // CURVE on its loopback port
    // Authentication through the agent this time.
    Agent agent(r.tmp.path);
    agent.add(r.sshd.user_key());
    const auto args = r.ssh_args(state, false);

    const std::string job = job_of(
        r.dlsm({"submit", (r.tmp.path / "model").string(), "--ranks", "2"}, args, {agent.env()}));
    Proc fetch =
        r.start({"fetch", job, "--follow", "--json", "-o", (r.tmp.path / "fetched").string()}, args,
                "fetch.err", {agent.env()});
    Proc watch = r.start({"watch", job, "--json"}, args, "watch.err", {agent.env()});
    const auto wrc = watch.wait_exit(kLong);
    INFO(watch.err());
    REQUIRE(wrc == 0);
    CHECK(watch.out().find("\"state\":\"completed\"") != std::string::npos);
    const auto frc = fetch.wait_exit(kLong);
    INFO(fetch.err());
    REQUIRE(frc == 0);
    const auto done = json_lines(fetch.out()).back();
    REQUIRE(done.value("event", std::string()) == "done");
    CHECK(done.value("merged_frames", 0) == 7);

    const auto local = run_client({"run", (r.tmp.path / "model").string(), "--ranks", "2", "-o",
                                   (r.tmp.path / "local").string()},
                                  r.tmp.path);
    INFO(local.err);
    REQUIRE(local.status == 0);
    const auto a = h5_datasets(r.tmp.path / "fetched" / "merged" / "results.h5");
    const auto b = h5_datasets(r.tmp.path / "local" / "merged" / "results.h5");
    REQUIRE(a.size() > 10);
    REQUIRE(a.size() == b.size());
    for (const auto& [name, bytes] : a) {
        INFO(name);
        REQUIRE(b.count(name) == 1);
        CHECK(bytes == b.at(name));
    }
    // The daemon's CURVE key was learned over SSH and pinned; the client's key was authorised
    // as the SSH user on first use.
    const std::string pinned = slurp(r.client.dir / "known_daemons");
    CHECK(pinned.find(public_key_of_daemon(state)) != std::string::npos);
    CHECK(slurp(state / "authorized_clients").find(r.client.public_key + " root") !=
          std::string::npos);
}

TEST_CASE("host keys: an unknown key is refused unless accepted, a changed key always, with its "
          "fingerprint",
          "[ssh-hostkey]") {
    Remote r("shost");
    const fs::path state = r.tmp.path / "state";
    const std::string fp = r.sshd.fingerprint();
    REQUIRE(fp.rfind("SHA256:", 0) == 0);

    // Unknown (an empty known_hosts): refused, saying how to accept it.
    fs::remove(r.known_hosts);
    auto u = r.dlsm({"list"}, r.ssh_args(state));
    CHECK(u.status == 2);
    CHECK(u.err.find("unknown host key") != std::string::npos);
    CHECK(u.err.find(fp) != std::string::npos);
    CHECK(u.err.find("--accept-new-host-key") != std::string::npos);
    CHECK(!fs::exists(r.known_hosts));

    // Accepted explicitly: recorded; the session works (no daemon runs there: `server status`
    // says so, which it learned over SSH).
    auto args = r.ssh_args(state);
    args.emplace_back("--accept-new-host-key");
    auto a = r.dlsm({"server", "status"}, args);
    INFO(a.err);
    CHECK(a.status == 1);
    CHECK(a.out.find("no dlsmd is running on") != std::string::npos);
    CHECK(fs::exists(r.known_hosts));
    auto again = r.dlsm({"server", "status"}, r.ssh_args(state)); // known now, no flag needed
    CHECK(again.out.find("no dlsmd is running on") != std::string::npos);

    // Changed: another key recorded for [127.0.0.1]:port. Refused even with the flag.
    std::istringstream other(slurp(r.tmp.path / "ssh" / "other_key.pub"));
    std::string type, key;
    other >> type >> key;
    std::ofstream(r.known_hosts) << "[127.0.0.1]:" << r.sshd.port() << " " << type << " " << key
                                 << "\n";
    auto c = r.dlsm({"list"}, args);
    CHECK(c.status == 2);
    CHECK(c.err.find("CHANGED") != std::string::npos);
    CHECK(c.err.find(fp) != std::string::npos);
    CHECK(slurp(r.known_hosts)
              .find(r.sshd.known_line().substr(r.sshd.known_line().find(' ') + 1, 40)) ==
          std::string::npos); // the new key was not recorded
}

TEST_CASE("a wrong SSH key or no agent: a clear authentication error", "[ssh-auth]") {
    Remote r("sauth");
    const fs::path state = r.tmp.path / "state";
    auto base = r.ssh_args(state, false);

    // A key the server does not know, no agent.
    auto args = base;
    args.insert(args.end(), {"--ssh-key", r.sshd.other_key().string()});
    const auto w = r.dlsm({"list"}, args);
    CHECK(w.status == 2);
    CHECK(w.err.find("authentication failed for user root") != std::string::npos);
    CHECK(w.err.find(r.sshd.other_key().string() + " (refused)") != std::string::npos);
    CHECK(w.err.find("no agent (SSH_AUTH_SOCK is not set)") != std::string::npos);

    // An agent holding only the wrong key.
    Agent agent(r.tmp.path);
    agent.add(r.sshd.other_key());
    const auto g = r.dlsm({"list"}, base, {agent.env(), "HOME=" + r.tmp.path.string()});
    CHECK(g.status == 2);
    CHECK(g.err.find("authentication failed for user root") != std::string::npos);
    CHECK(g.err.find("the agent at SSH_AUTH_SOCK=") != std::string::npos);

    // A key file that cannot be read.
    args = base;
    args.insert(args.end(), {"--ssh-key", (r.tmp.path / "missing_key").string()});
    const auto m = r.dlsm({"list"}, args);
    CHECK(m.status == 2);
    CHECK(m.err.find("--ssh-key " + (r.tmp.path / "missing_key").string() +
                     ": cannot read the private key") != std::string::npos);
}

TEST_CASE(
    "a key file with a passphrase: read with --ssh-key-passphrase-file, refused clearly without it",
    "[ssh-passphrase]") {
    Remote r("spass");
    const fs::path state = r.tmp.path / "state";
    const fs::path key = r.tmp.path / "locked_key";
    must_run({"/usr/bin/ssh-keygen", "-q", "-t", "ed25519", "-N", "open sesame", "-C", "locked",
              "-f", key.string()},
             r.tmp.path);
    std::ofstream(r.tmp.path / "ssh" / "authorized_keys", std::ios::app)
        << slurp(key.string() + ".pub");
    auto args = r.ssh_args(state, false);
    args.insert(args.end(), {"--ssh-key", key.string()});
    auto with_file = [&](const fs::path& file) {
        auto a = args;
        a.insert(a.end(), {"--ssh-key-passphrase-file", file.string()});
        return r.dlsm({"server", "status"}, a);
    };
    auto pass_file = [&](const std::string& name, const std::string& text, fs::perms mode) {
        fs::path f = r.tmp.path / name;
        std::ofstream(f) << text;
        fs::permissions(f, mode);
        return f;
    };
    const auto owner_only = fs::perms::owner_read | fs::perms::owner_write;

    // No passphrase and no terminal: the key cannot be read, and the message says what to do.
    const auto none = r.dlsm({"server", "status"}, args);
    CHECK(none.status == 2);
    CHECK(none.err.find("--ssh-key " + key.string() + ": cannot read the private key") !=
          std::string::npos);
    CHECK(none.err.find("--ssh-key-passphrase-file") != std::string::npos);

    // The right passphrase (the first line, without its newline): the session works (no daemon
    // runs there: `server status` says so, which it learned over SSH).
    const auto ok = with_file(pass_file("pass", "open sesame\nignored second line\n", owner_only));
    INFO(ok.err);
    CHECK(ok.status == 1);
    CHECK(ok.out.find("no dlsmd is running on") != std::string::npos);

    // A wrong one: refused, naming both files.
    const fs::path wrong = pass_file("wrong", "open sesame!\n", owner_only);
    const auto bad = with_file(wrong);
    CHECK(bad.status == 2);
    CHECK(bad.err.find("--ssh-key " + key.string() +
                       ": cannot read the private key with the passphrase of " + wrong.string()) !=
          std::string::npos);

    // A passphrase file others may read is not used.
    const fs::path open = pass_file("open", "open sesame\n", owner_only | fs::perms::group_read);
    const auto shared = with_file(open);
    CHECK(shared.status == 2);
    CHECK(shared.err.find("--ssh-key-passphrase-file " + open.string() +
                          ": mode 0640 lets others read") != std::string::npos);

    // A missing passphrase file.
    const auto missing = with_file(r.tmp.path / "nowhere");
    CHECK(missing.status == 2);
    CHECK(missing.err.find("--ssh-key-passphrase-file " + (r.tmp.path / "nowhere").string() +
                           ": cannot read it") != std::string::npos);
}

TEST_CASE(
    "the SSH connection killed mid-fetch: the client reconnects and the fetch completes verified",
    "[ssh-reconnect]") {
    Remote r("srecon");
    make_bar(r.tmp.path / "model", 600, 2, 1.0);
    const fs::path state = r.tmp.path / "state";
    Daemon d(state, {}, true);
    const auto args = r.ssh_args(state);
    const std::string job =
        job_of(r.dlsm({"submit", (r.tmp.path / "model").string(), "--ranks", "2"}, args));
    const auto w = r.dlsm({"watch", job}, args);
    INFO(w.err);
    REQUIRE(w.status == 0);

    // A slow fetch (4 KiB chunks, one in flight, 32 KiB/s) through the tunnel.
    const fs::path out = r.tmp.path / "out";
    Proc fetch = r.start({"fetch", job, "-o", out.string(), "--json", "--chunk-size", "4096",
                          "--window", "1", "--limit-rate", "32768"},
                         args, "fetch.err");
    const bool mid_file = wait_until(
        [&] {
            std::error_code ec;
            for (const auto& e : fs::recursive_directory_iterator(out, ec)) {
                if (e.path().extension() == ".part" && e.file_size(ec) > 0)
                    return true;
            }
            return false;
        },
        kLong);
    REQUIRE(mid_file);
    REQUIRE(r.sshd.kill_sessions() > 0); // every SSH connection dropped at once
    const auto rc = fetch.wait_exit(kLong);
    INFO(fetch.err());
    REQUIRE(rc == 0);
    CHECK(fetch.err().find("reconnecting") != std::string::npos);
    check_fetched(out, state / "jobs" / job / "results");
}

TEST_CASE("the SSH connection killed during watch: watch reconnects through a new SSH session and "
          "follows the job to its end",
          "[ssh-watch-drop]") {
    Remote r("swatch");
    // Long enough that it is still running when the connection drops; cancelled at the end.
    make_bar(r.tmp.path / "model", 400000, 2, 1.0);
    const fs::path state = r.tmp.path / "state";
    Daemon d(state, {}, true);
    const auto args = r.ssh_args(state);
    const std::string job =
        job_of(r.dlsm({"submit", (r.tmp.path / "model").string(), "--ranks", "2"}, args));
    Proc watch = r.start({"watch", job, "--json"}, args, "watch.err");
    const auto progress = watch.line_where(
        [](const std::string& l) { return l.find("\"type\":\"progress\"") != std::string::npos; },
        kLong);
    REQUIRE(progress); // the job runs and watch is connected
    REQUIRE(r.sshd.kill_sessions() > 0);
    const bool back = wait_until(
        [&] { return watch.err().find("reconnected to dlsmd") != std::string::npos; }, kLong);
    INFO(watch.err());
    REQUIRE(back);
    CHECK(watch.err().find("lost the connection") != std::string::npos);
    // Still following: the job's end (a cancel) reaches it through the new session.
    const auto c = r.dlsm({"cancel", job}, args);
    INFO(c.err);
    REQUIRE(c.status == 0);
    const auto rc = watch.wait_exit(kLong);
    REQUIRE(rc == 3); // cancelled
    CHECK(watch.out().find("\"state\":\"cancelled\"") != std::string::npos);
}

TEST_CASE("a client key beginning with '-': authorised over SSH on first use and by dlsmd "
          "authorize, then served",
          "[odd-keys]") {
    Remote r("oddkeys");
    const fs::path state = r.tmp.path / "state";
    Daemon d(state, {}, true);
    // Over SSH: the client runs `dlsmd authorize -- USER KEY` itself on first use.
    const ClientConfig first(r.tmp.path / "first", '-');
    const auto l = r.dlsm({"list"}, r.ssh_args(state), {"SSH_AUTH_SOCK="}, &first);
    INFO(l.err);
    CHECK(l.status == 0);
    // By the administrator's command, then straight to the CURVE endpoint.
    const ClientConfig second(r.tmp.path / "second", '-');
    authorize(state, "root", second.public_key, r.tmp.path);
    const auto s =
        run_client({"list", "--server", d.endpoint(), "--server-key", public_key_of_daemon(state)},
                   r.tmp.path, second.env(), kLong);
    INFO(s.err);
    CHECK(s.status == 0);
    const std::string listed = slurp(state / "authorized_clients");
    CHECK(listed.find(first.public_key + " root\n") != std::string::npos);
    CHECK(listed.find(second.public_key + " root\n") != std::string::npos);
}

TEST_CASE("CURVE: an unauthorised key and a plain-text client are refused; the authorised client "
          "is served throughout",
          "[curve]") {
    TempDir tmp("curve");
    ClientConfig good(tmp.path / "good", tmp.path), bad(tmp.path / "bad", tmp.path);
    make_bar(tmp.path / "model", 3000, 2, 1.0);
    const fs::path state = tmp.path / "state";
    Daemon d(state, {}, true);
    authorize(state, "root", good.public_key, tmp.path);
    const std::string key = public_key_of_daemon(state);
    REQUIRE(dlsm::is_z85_key(key));
    const std::vector<std::string> server{"--server", d.endpoint(), "--server-key", key};
    const auto as = [&](const ClientConfig& c, std::vector<std::string> args,
                        std::vector<std::string> extra = {}) {
        args.insert(args.end(), extra.begin(), extra.end());
        return run_client(args, tmp.path, c.env(), kLong);
    };
    auto with_server = [&](std::vector<std::string> a) {
        a.insert(a.end(), server.begin(), server.end());
        return a;
    };
    const auto s = as(good, with_server({"submit", (tmp.path / "model").string(), "--ranks", "2"}));
    const std::string job = job_of(s);
    std::vector<std::string> watch_argv{kClient, "watch", job, "--json"};
    watch_argv.insert(watch_argv.end(), server.begin(), server.end());
    auto env = mpi_env();
    env.push_back("DLSM_CONFIG_DIR=" + good.dir.string());
    Proc watch(watch_argv, tmp.path / "watch.err", env);

    // A key not in authorized_clients: refused at the handshake.
    const auto b = as(bad, with_server({"list"}));
    CHECK(b.status == 2);
    CHECK(b.err.find("refused this client") != std::string::npos);
    CHECK(b.err.find(bad.public_key) != std::string::npos);
    // Plain text on the CURVE endpoint: refused.
    const auto p = as(good, {"list", "--server", d.endpoint(), "--plaintext"});
    CHECK(p.status == 2);
    CHECK(p.err.find("requires CURVE") != std::string::npos);
    // A raw plain-text ZeroMQ peer gets nothing.
    RawClient raw(d.endpoint());
    CHECK_THROWS(raw.call(dlsm::protocol::Type::Ping, json::object(), {}, milliseconds(1500)));

    // The authorised client was served all along.
    const auto l = as(good, with_server({"list", "--json"}));
    INFO(l.err);
    REQUIRE(l.status == 0);
    CHECK(l.out.find(job) != std::string::npos);
    REQUIRE(watch.wait_exit(kLong) == 0);
    INFO(watch.err());
    CHECK(watch.err().find("lost the connection") == std::string::npos);
    CHECK(d.alive());

    // Plain-text TCP is refused off loopback.
    const auto nl = run({kDaemon, "--foreground", "--state-dir", (tmp.path / "state2").string(),
                         "--endpoint", "tcp://0.0.0.0:*", "--allow-plaintext"},
                        tmp.path);
    CHECK(nl.status == 1);
    CHECK(nl.err.find("--endpoint tcp://0.0.0.0:*: plain-text TCP (--allow-plaintext) is allowed "
                      "only on a loopback") != std::string::npos);
}

TEST_CASE("two users: neither can see, fetch, cancel or close the other's job", "[isolation]") {
    TempDir tmp("users");
    ClientConfig alice(tmp.path / "alice", tmp.path), bob(tmp.path / "bob", tmp.path);
    make_bar(tmp.path / "model", 300, 1, 1.0);
    const fs::path state = tmp.path / "state";
    Daemon d(state, {}, true);
    authorize(state, "alice", alice.public_key, tmp.path);
    authorize(state, "bob", bob.public_key, tmp.path);
    const std::vector<std::string> server{"--server", d.endpoint(), "--server-key",
                                          public_key_of_daemon(state)};
    const auto as = [&](const ClientConfig& c, std::vector<std::string> args) {
        args.insert(args.end(), server.begin(), server.end());
        return run_client(args, tmp.path, c.env(), kLong);
    };
    const std::string a_job = job_of(as(
        alice, {"submit", (tmp.path / "model").string(), "--ranks", "1", "--name", "alice-job"}));
    const std::string b_job = job_of(
        as(bob, {"submit", (tmp.path / "model").string(), "--ranks", "1", "--name", "bob-job"}));
    REQUIRE(as(alice, {"watch", a_job}).status == 0);
    REQUIRE(as(bob, {"watch", b_job}).status == 0);

    // Each sees only their own.
    const auto la = as(alice, {"list", "--json"});
    const auto lb = as(bob, {"list", "--json"});
    CHECK(la.out.find(a_job) != std::string::npos);
    CHECK(la.out.find(b_job) == std::string::npos);
    CHECK(lb.out.find(b_job) != std::string::npos);
    CHECK(lb.out.find(a_job) == std::string::npos);
    CHECK(json::parse(as(alice, {"status", a_job, "--json"}).out)["owner"] == "alice");

    // Everything naming the other's job is refused exactly like a job that does not exist.
    const std::string none = "0123456789ab";
    const auto same_as_unknown = [&](const ClientConfig& who, const std::string& job,
                                     std::vector<std::string> args) {
        std::vector<std::string> with(args), without(args);
        with.insert(with.begin() + 1, job);
        without.insert(without.begin() + 1, none);
        const auto r1 = as(who, with), r2 = as(who, without);
        INFO(args[0] << ": " << r1.err);
        CHECK(r1.status == 2);
        CHECK(r1.err.find("unknown_job") != std::string::npos);
        std::string e1 = r1.err, e2 = r2.err;
        for (std::size_t at; (at = e1.find(job)) != std::string::npos;)
            e1.replace(at, job.size(), "J");
        for (std::size_t at; (at = e2.find(none)) != std::string::npos;)
            e2.replace(at, none.size(), "J");
        CHECK(e1 == e2);
    };
    for (const auto& [who, job] : {std::pair{&bob, a_job}, std::pair{&alice, b_job}}) {
        same_as_unknown(*who, job, {"status"});
        same_as_unknown(*who, job, {"watch"});
        same_as_unknown(*who, job, {"logs"});
        same_as_unknown(*who, job, {"fetch", "-o", (tmp.path / "stolen").string()});
        same_as_unknown(*who, job, {"cancel"});
        same_as_unknown(*who, job, {"restart"});
        same_as_unknown(*who, job, {"close"});
    }
    CHECK(!fs::exists(tmp.path / "stolen" / "history.csv"));
    // Both jobs are still there, and folders are private.
    struct stat st {};
    REQUIRE(::stat(state.c_str(), &st) == 0);
    CHECK((st.st_mode & 0777) == 0700);
    REQUIRE(::stat((state / "jobs" / a_job).c_str(), &st) == 0);
    CHECK((st.st_mode & 0777) == 0700);
    CHECK(as(alice, {"close", a_job}).status == 0);
    CHECK(as(bob, {"close", b_job}).status == 0);
}

TEST_CASE("`dlsm server start` over SSH (a saved profile) brings up a daemon that the next command "
          "reaches",
          "[ssh-server-start]") {
    Remote r("sstart");
    const fs::path state = r.tmp.path / "state";
    // A profile: --server head.
    std::ofstream(r.client.dir / "servers.json") << json{
        {"head",
         {{"server", r.sshd.url(state)},
          {"ssh_key", r.sshd.user_key().string()},
          {"known_hosts", r.known_hosts.string()},
          {"remote_dlsmd", kDaemon}}}}.dump(2);
    struct Cleanup { // the daemon outlives its SSH session: stop it whatever happens
        fs::path lock;
        ~Cleanup() {
            try {
                const auto j = json::parse(slurp(lock), nullptr, false);
                if (j.is_object() && j.value("pid", 0) > 0)
                    ::kill(j.value("pid", 0), SIGKILL);
            } catch (...) { // no lock file: no daemon to stop
            }
        }
    } cleanup{state / "dlsmd.lock"};

    const auto before = r.dlsm({"server", "status"}, {"--server", "head"});
    CHECK(before.status == 1);
    const auto start = r.dlsm({"server", "start", "--json"}, {"--server", "head"});
    INFO(start.err);
    REQUIRE(start.status == 0);
    const json pong = json::parse(start.out);
    CHECK(pong["running"] == true);
    CHECK(pong["endpoint"].get<std::string>().rfind("tcp://127.0.0.1:", 0) == 0);
    CHECK(fs::exists(state / "server.key")); // made on first start

    const auto list = r.dlsm({"list", "--json"}, {"--server", "head"});
    INFO(list.err);
    CHECK(list.status == 0);
    CHECK(json::parse(list.out).is_array());
    const auto again = r.dlsm({"server", "start"}, {"--server", "head"}); // already running: fine
    CHECK(again.status == 0);
    const auto stop = r.dlsm({"server", "stop"}, {"--server", "head"});
    INFO(stop.err);
    CHECK(stop.status == 0);
    CHECK(wait_until(
        [&] {
            return json::parse(r.dlsm({"server", "status", "--json"}, {"--server", "head"}).out,
                               nullptr, false)
                       .value("running", true) == false;
        },
        seconds(20)));
}

namespace {

// `dlsm list` through `args` succeeds (the tunnel carried a ZeroMQ request and its reply).
void lists(const Remote& r, const std::vector<std::string>& args) {
    const auto l = r.dlsm({"list"}, args);
    INFO(l.err);
    CHECK(l.status == 0);
}

} // namespace

TEST_CASE("ssh_config: a Host alias gives the address, port, user, key and known_hosts; the URL's "
          "own parts win over it",
          "[ssh-config]") {
    Remote r("sconf");
    make_bar(r.tmp.path / "model", 300, 2, 1.0);
    const fs::path state = r.tmp.path / "state";
    Daemon d(state, {}, true);
    const int unused = dlsm::test::free_tcp_port(); // nothing listens there
    const fs::path cfg = r.tmp.path / "ssh_config";
    std::ofstream(cfg) << "Host cluster\n  HostName 127.0.0.1\n  Port " << r.sshd.port()
                       << "\n  User root\n  ConnectTimeout 5\n"
                       << "Host wrongport\n  HostName 127.0.0.1\n  Port " << unused
                       << "\n  User nobody\n"
                       << "Host *\n  IdentityFile " << r.sshd.user_key().string()
                       << "\n  UserKnownHostsFile " << r.known_hosts.string() << "\n";
    const auto args = [&](const std::string& url) {
        return std::vector<std::string>{"--server",   url + state.string(), "--ssh-config",
                                        cfg.string(), "--remote-dlsmd",     kDaemon};
    };

    // No --ssh-key, --known-hosts, user or port: all from the alias. A job runs through it.
    const std::string job = job_of(
        r.dlsm({"submit", (r.tmp.path / "model").string(), "--ranks", "2"}, args("ssh://cluster")));
    const auto w = r.dlsm({"watch", job}, args("ssh://cluster"));
    INFO(w.err);
    CHECK(w.status == 0);
    CHECK(r.sshd.log().find("Accepted publickey for root") != std::string::npos);

    // The alias's Port applies (nothing listens there) …
    const auto refused = r.dlsm({"list"}, args("ssh://wrongport"));
    CHECK(refused.status != 0);
    CHECK(refused.err.find("ssh://nobody@127.0.0.1:" + std::to_string(unused)) !=
          std::string::npos);
    // … unless the URL gives a port and a user: they win.
    lists(r, args("ssh://root@wrongport:" + std::to_string(r.sshd.port())));

    // A file that cannot be read is named.
    const auto missing = r.dlsm(
        {"list"}, {"--server", "ssh://cluster", "--ssh-config", (r.tmp.path / "nope").string()});
    CHECK(missing.status == 2);
    CHECK(missing.err.find("--ssh-config " + (r.tmp.path / "nope").string()) != std::string::npos);
}

TEST_CASE("jump hosts: ProxyJump and --ssh-jump (one and two hops) reach the daemon behind "
          "bastions that forward only to the next hop; a changed bastion host key is refused",
          "[ssh-jump]") {
    Remote r("sjump"); // r.sshd: the head node behind the bastions
    const int head = r.sshd.port();
    SshServer bastion(r.tmp.path / "bastion",
                      "PermitOpen 127.0.0.1:" + std::to_string(head) + "\n");
    SshServer outer(r.tmp.path / "outer",
                    "PermitOpen 127.0.0.1:" + std::to_string(bastion.port()) + "\n");
    bastion.authorize(r.sshd.user_key());
    outer.authorize(r.sshd.user_key());
    std::ofstream(r.known_hosts, std::ios::app) << bastion.known_line() << outer.known_line();
    const fs::path state = r.tmp.path / "state";
    Daemon d(state, {}, true);

    // ProxyJump in the ssh_config; each host with its own key.
    const fs::path cfg = r.tmp.path / "ssh_config";
    std::ofstream(cfg) << "Host bastion\n  HostName 127.0.0.1\n  Port " << bastion.port()
                       << "\n  User root\n  IdentityFile " << bastion.user_key().string() << "\n"
                       << "Host cluster\n  HostName 127.0.0.1\n  Port " << head
                       << "\n  User root\n  ProxyJump bastion\n  IdentityFile "
                       << r.sshd.user_key().string() << "\n"
                       << "Host deep\n  HostName 127.0.0.1\n  Port " << head
                       << "\n  User root\n  ProxyJump root@127.0.0.1:" << outer.port()
                       << ",bastion\n  IdentityFile " << r.sshd.user_key().string() << "\n"
                       << "Host *\n  UserKnownHostsFile " << r.known_hosts.string()
                       << "\n  IdentityFile " << r.sshd.user_key().string() << "\n";
    lists(r, {"--server", "ssh://cluster" + state.string(), "--ssh-config", cfg.string(),
              "--remote-dlsmd", kDaemon});
    const int through = bastion.logins();
    CHECK(through >= 1);
    CHECK(bastion.log().find("Accepted publickey for root") != std::string::npos);
    // Two hops in ProxyJump (user@host:port, then an alias): outer → bastion → head node.
    lists(r, {"--server", "ssh://deep" + state.string(), "--ssh-config", cfg.string(),
              "--remote-dlsmd", kDaemon});
    CHECK(outer.logins() >= 1);
    CHECK(bastion.logins() > through);

    // --ssh-jump, no ssh_config: one hop, then two (outer → bastion → head node).
    auto direct = r.ssh_args(state);
    direct.insert(direct.end(), {"--ssh-config", "none", "--ssh-jump"});
    auto one = direct;
    one.push_back("root@127.0.0.1:" + std::to_string(bastion.port()));
    const int before_one = bastion.logins();
    lists(r, one);
    CHECK(bastion.logins() > before_one);
    auto two = direct;
    two.push_back("root@127.0.0.1:" + std::to_string(outer.port()) +
                  ",root@127.0.0.1:" + std::to_string(bastion.port()));
    const int before_two = outer.logins();
    lists(r, two);
    CHECK(outer.logins() > before_two);
    // The same in a saved profile (servers.json: ssh_jump, ssh_config).
    const int outer_logins = outer.logins();
    std::ofstream(r.client.dir / "servers.json") << nlohmann::json{
        {"behind",
         {{"server", r.sshd.url(state)},
          {"ssh_key", r.sshd.user_key().string()},
          {"known_hosts", r.known_hosts.string()},
          {"remote_dlsmd", kDaemon},
          {"ssh_config", "none"},
          {"ssh_jump", two.back()}}}}.dump();
    lists(r, {"--server", "behind"});
    CHECK(outer.logins() > outer_logins);

    // The outer bastion forwards only to the inner one: the head node directly is refused.
    auto skip = direct;
    skip.push_back("root@127.0.0.1:" + std::to_string(outer.port()));
    const auto s = r.dlsm({"list"}, skip);
    CHECK(s.status != 0);
    CHECK(s.err.find("did not open a connection to 127.0.0.1:" + std::to_string(head)) !=
          std::string::npos);

    // The bastion's host key changed: refused before anything is sent to the head node.
    const int head_logins = r.sshd.logins();
    const fs::path changed = r.tmp.path / "changed_known_hosts";
    std::ofstream(changed) << r.sshd.known_line() << bastion.changed_known_line();
    auto c_args = one;
    c_args[3] = changed.string(); // --known-hosts
    REQUIRE(c_args[2] == "--known-hosts");
    const auto c = r.dlsm({"list"}, c_args);
    CHECK(c.status == 2);
    CHECK(c.err.find("ssh://root@127.0.0.1:" + std::to_string(bastion.port()) +
                     " (jump host): the host key has CHANGED") != std::string::npos);
    CHECK(c.err.find(bastion.fingerprint()) != std::string::npos);
    CHECK(r.sshd.logins() == head_logins);
}

// `dlsm server status` over ssh:// as the test user `user` with sshd's key (the site then asks
// for the second factor); sshd reads authorized_keys as that user, so the folders and the file
// are opened to others first. known_hosts: TMP/known_hosts.
namespace {
std::vector<std::string> status_as(const TestUser& user, const SshServer& sshd,
                                   const fs::path& tmp) {
    fs::permissions(tmp, fs::perms::others_exec, fs::perm_options::add);
    fs::permissions(tmp / "ssh", fs::perms::others_exec, fs::perm_options::add);
    fs::permissions(tmp / "ssh" / "authorized_keys", fs::perms::others_read, fs::perm_options::add);
    const fs::path kh = tmp / "known_hosts";
    std::ofstream(kh) << sshd.known_line();
    return {"server",         "status",
            "--server",       "ssh://" + user.name() + "@127.0.0.1:" + std::to_string(sshd.port()),
            "--known-hosts",  kh.string(),
            "--ssh-key",      sshd.user_key().string(),
            "--remote-dlsmd", kDaemon,
            "--ssh-config",   "none"};
}
} // namespace

TEST_CASE("two-factor login: a key, then the password typed on the terminal at the server's "
          "prompt, echo off; --batch fails at once",
          "[ssh-password]") {
    TempDir tmp("spass");
    const std::string password = "correct horse 7";
    TestUser user(password, tmp.path);
    SshServer sshd(tmp.path / "ssh", "AuthenticationMethods publickey,password\n"
                                     "PasswordAuthentication yes\n");
    ClientConfig client(tmp.path / "config", tmp.path);
    const auto args = status_as(user, sshd, tmp.path);

    PtyClient c(args, client.env({"SSH_AUTH_SOCK="}));
    const std::string prompt = user.name() + "@127.0.0.1's password: ";
    const bool asked = c.wait_for(prompt, seconds(60));
    INFO(c.seen());
    INFO(sshd.log());
    REQUIRE(asked);
    c.type("wrong\n");
    REQUIRE(c.wait_for("Permission denied, please try again.", seconds(60)));
    REQUIRE(c.wait_for(prompt, seconds(60)));
    c.type(password + "\n");
    const auto rc = c.wait_exit(kLong);
    INFO(c.seen());
    REQUIRE(rc);
    CHECK(c.seen().find("authentication failed") == std::string::npos);
    CHECK(c.seen().find("correct horse") == std::string::npos); // not echoed
    CHECK(c.seen().find("wrong") == std::string::npos);
    const std::string log = sshd.log();
    CHECK(log.find("Partial publickey for " + user.name()) != std::string::npos);
    CHECK(log.find("Accepted password for " + user.name()) != std::string::npos);

    // --batch: no prompt, a clear message, at once.
    auto batch = args;
    batch.emplace_back("--batch");
    const auto start = Clock::now();
    const auto b = run_client(batch, tmp.path, client.env({"SSH_AUTH_SOCK="}), kLong);
    CHECK(Clock::now() - start < seconds(20));
    CHECK(b.status == 2);
    CHECK(b.err.find("the server asks for password") != std::string::npos);
    CHECK(b.err.find("--batch never prompts") != std::string::npos);
}

TEST_CASE("two-factor login: a key, then keyboard-interactive prompts worded by the server (PAM), "
          "answered on the terminal with echo off",
          "[ssh-kbdint]") {
    TempDir tmp("skbd");
    const std::string password = "battery staple 9";
    TestUser user(password, tmp.path);
    PamService pam(tmp.path / "bin");
    SshServer sshd(tmp.path / "ssh",
                   "UsePAM yes\nKbdInteractiveAuthentication yes\n"
                   "AuthenticationMethods publickey,keyboard-interactive\n",
                   pam.program());
    ClientConfig client(tmp.path / "config", tmp.path);
    const auto args = status_as(user, sshd, tmp.path);

    PtyClient c(args, client.env({"SSH_AUTH_SOCK="}));
    const bool asked = c.wait_for("Password: ", seconds(60)); // pam_unix's own words
    INFO(c.seen());
    INFO(sshd.log());
    REQUIRE(asked);
    c.type(password + "\n");
    const auto rc = c.wait_exit(kLong);
    REQUIRE(rc);
    CHECK(c.seen().find("authentication failed") == std::string::npos);
    CHECK(c.seen().find("battery staple") == std::string::npos); // not echoed
    const std::string log = sshd.log();
    CHECK(log.find("Partial publickey for " + user.name()) != std::string::npos);
    CHECK(log.find("Accepted keyboard-interactive/pam for " + user.name()) != std::string::npos);

    // --batch: refused at once, naming the method.
    auto batch = args;
    batch.emplace_back("--batch");
    const auto b = run_client(batch, tmp.path, client.env({"SSH_AUTH_SOCK="}), kLong);
    CHECK(b.status == 2);
    CHECK(b.err.find("the server asks for keyboard-interactive") != std::string::npos);
}

TEST_CASE("dlsm connect: one SSH login serves ten later commands; a killed master makes the next "
          "command log in again; the control socket is private",
          "[ssh-connect]") {
    Remote r("sconn");
    make_bar(r.tmp.path / "model", 300, 2, 1.0);
    const fs::path state = r.tmp.path / "state";
    Daemon d(state, {}, true);
    const fs::path control = r.tmp.path / "control";
    const MastersStopper stopper{control};
    const std::vector<std::string> env{"SSH_AUTH_SOCK=", "DLSM_CONTROL_DIR=" + control.string()};
    const auto args = r.ssh_args(state);
    const auto lists_with = [&](const std::vector<std::string>& a) {
        const auto l = r.dlsm({"list"}, a, env);
        INFO(l.err);
        CHECK(l.status == 0);
    };

    const auto c = r.dlsm({"connect", "--for", "10m"}, args, env);
    INFO(c.err);
    REQUIRE(c.status == 0);
    CHECK(c.out.find("connected to " + r.sshd.url(state)) != std::string::npos);
    const int logins = r.sshd.logins();
    CHECK(logins == 1);

    // Private: the folder 0700, the socket and its info file 0600, owned by this user.
    struct stat st {};
    REQUIRE(::stat(control.c_str(), &st) == 0);
    CHECK((st.st_mode & 0777) == 0700);
    fs::path sock;
    for (const auto& e : fs::directory_iterator(control)) {
        if (e.path().extension() == ".sock")
            sock = e.path();
    }
    REQUIRE(!sock.empty());
    REQUIRE(::stat(sock.c_str(), &st) == 0);
    CHECK(S_ISSOCK(st.st_mode));
    CHECK((st.st_mode & 0777) == 0600);
    REQUIRE(::stat((sock.string() + ".json").c_str(), &st) == 0);
    CHECK((st.st_mode & 0777) == 0600);

    // Ten commands (submit, list, status, watch, fetch), no new SSH login; no --ssh-key needed.
    auto no_key = r.ssh_args(state, false);
    const std::string job =
        job_of(r.dlsm({"submit", (r.tmp.path / "model").string(), "--ranks", "2"}, no_key, env));
    const auto w = r.dlsm({"watch", job}, no_key, env);
    INFO(w.err);
    CHECK(w.status == 0);
    for (int i = 0; i < 3; ++i) {
        CHECK(r.dlsm({"list"}, no_key, env).status == 0);
        CHECK(r.dlsm({"status", job}, no_key, env).status == 0);
    }
    const auto f = r.dlsm({"fetch", job, "-o", (r.tmp.path / "out").string()}, no_key, env);
    INFO(f.err);
    CHECK(f.status == 0);
    CHECK(r.dlsm({"list"}, no_key, env).status == 0);
    CHECK(r.sshd.logins() == logins);
    check_fetched(r.tmp.path / "out", state / "jobs" / job / "results");

    // The master killed: the next command logs in itself (again with a key).
    std::ifstream in(sock.string() + ".json");
    const auto info = nlohmann::json::parse(in);
    REQUIRE(::kill(pid_t(info.at("pid").get<int>()), SIGKILL) == 0);
    REQUIRE(wait_until([&] { return !accepts(sock); }, seconds(20)));
    CHECK(r.dlsm({"list"}, no_key, env).status != 0); // no key of its own: cannot log in
    lists_with(args);
    CHECK(r.sshd.logins() == logins + 1);
    CHECK(!fs::exists(sock)); // the dead master's socket was cleared away

    // connect again, then disconnect: the socket is gone, the next command logs in.
    REQUIRE(r.dlsm({"connect"}, args, env).status == 0);
    CHECK(r.sshd.logins() == logins + 2);
    lists_with(no_key);
    const auto dc = r.dlsm({"disconnect", r.sshd.url(state)}, {}, env); // positional form
    INFO(dc.err);
    CHECK(dc.status == 0);
    CHECK(dc.out.find("disconnected") != std::string::npos);
    CHECK(!fs::exists(sock));
    lists_with(args);
    CHECK(r.sshd.logins() == logins + 3);
}
