#pragma once
// dlsmd's server: configuration and entry point. The daemon is one thread running one loop
// (server.cpp): a ZeroMQ ROUTER socket, an inotify descriptor and a signalfd polled together,
// with timers for the rest. Request handlers: server_requests.cpp; job lifecycle (queue,
// launch, progress, results, cancel, retention): server_jobs.cpp.

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "slurm_backend.hpp"

namespace dlsm::server {

struct ServerConfig {
    std::filesystem::path state_dir; // created 0700 when missing
    std::string endpoint;            // "" = ipc://<state_dir>/dlsmd.sock
    int max_jobs = 4;                // jobs running at once
    int max_cores = 0;               // Σ ranks × threads of running jobs (0: this machine's)
    std::int64_t retention_s = 7 * 24 * 3600; // finished jobs are deleted this long after the end
    std::int64_t quota_bytes = 0;             // per user, uploaded models (0: no quota)
    // Per user: jobs held in any state (until closed or deleted by retention), and jobs waiting
    // (uploading or queued). Beyond them `submit` (and `restart`) get quota_exceeded.
    int max_user_jobs = 1000;
    int max_user_queued = 100;
    // Replies the daemon holds that their client has not read (bytes): per connection and per
    // user. Beyond them requests for large replies (chunk_get, log_read, list, manifest, events,
    // status) get `busy`. The per-connection default is above the largest window an honest
    // client may use (kMaxWindow × kMaxChunkBytes = 64 MiB) with 8 MiB to spare.
    std::int64_t max_unread_connection_bytes = 72ll << 20;
    std::int64_t max_unread_user_bytes = 256ll << 20;
    std::int64_t min_free_bytes = 256ll << 20; // free space an upload must leave
    double cancel_grace_s = 20;                // SIGTERM → SIGKILL of the whole session
    std::int64_t upload_timeout_s = 3600;      // an upload idle this long is abandoned
    // The check of an upload may take this, plus 0.25 s per MiB of the model (Validator::Deadline).
    std::int64_t validate_timeout_ms = 30000;
    std::filesystem::path solver;         // dlsm-solve
    std::filesystem::path mpirun;         // mpirun
    std::vector<std::string> mpirun_args; // extra mpirun arguments (admin's; users give none)
    std::filesystem::path self_exe;       // this dlsmd (for `dlsmd validate-model`)
    std::vector<std::string> shepherd;    // the shepherd's command (launcher.hpp)
    // Where attempts run: "local-mpirun" (mpirun on this machine) or "slurm" (sbatch; `slurm`
    // configures it, its work_dir defaulting to STATE_DIR/slurm).
    std::string backend = "local-mpirun";
    SlurmConfig slurm;
    std::string user; // the daemon's user (ipc and plain-text clients act as it)
    // tcp:// endpoints use CURVE (key pair STATE_DIR/server.key, made on first start; clients
    // listed in STATE_DIR/authorized_clients, auth.hpp) unless this is set, which is allowed
    // only for a loopback address.
    bool allow_plaintext = false;
    // Called once the endpoint is bound, with the endpoint clients should connect to.
    std::function<void(const std::string& endpoint)> on_ready;
};

// ipc://<state_dir>/dlsmd.sock
std::string default_endpoint(const std::filesystem::path& state_dir);

// Runs the daemon until SIGTERM/SIGINT or a `shutdown` request; returns the exit status.
// Throws dlsm::Error when it cannot start (state folder, lock held by another dlsmd: the
// message says which, endpoint).
int run_server(const ServerConfig& config);

// Thrown by run_server when another dlsmd holds the state folder.
struct AlreadyRunning {
    std::string message;
};

} // namespace dlsm::server
