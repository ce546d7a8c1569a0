#pragma once
// The `dlsm` command line: each group of subcommands registers itself on the top-level app
// with one add_*_commands() function, defined in its own file (client/src/<group>_command*.cpp)
// and called from client/app/main.cpp. A subcommand does its work in its CLI11 callback and
// reports failure by throwing: dlsm::Error (codes in dlsm/common/error.hpp) or
// dlsm::client::UsageError (cli_support.hpp); run_app() turns both into
// "dlsm: error: <message>" and the exit code.
//
// Groups planned next (each in its own file, same pattern): plot.

namespace CLI {
class App;
}

namespace dlsm::client {

// `dlsm validate MODEL_DIR [--json]` (validate_command.cpp).
void add_validate_command(CLI::App& app);

// `dlsm model <builder> ... -o OUT_DIR [--force]` (model_commands.cpp): box, brazilian-disc,
// tbm-cutter, uniaxial-image, blast-tunnel.
void add_model_commands(CLI::App& app);

// `dlsm merge RESULTS_DIR [-o OUT] [--no-plots] [--json]` (merge_command.cpp).
void add_merge_command(CLI::App& app);

// Jobs on a daemon (docs/PROTOCOL.md; with no --server, the local dlsmd, started on demand):
// `dlsm submit MODEL_DIR [--ranks N --threads T --decomp AxBxC --name …]`, `list`,
// `status JOB`, `logs JOB [-f]`, `cancel JOB`, `restart JOB`, `close JOB` (job_commands.cpp).
void add_job_commands(CLI::App& app);
// `dlsm watch JOB` (job_watch.cpp).
void add_watch_command(CLI::App& app);
// `dlsm fetch JOB [-o DIR] [--follow]` (job_fetch.cpp).
void add_fetch_command(CLI::App& app);
// `dlsm run MODEL_DIR --ranks N [--threads T] [-o DIR]`: the same job without a daemon
// (job_run.cpp).
void add_run_command(CLI::App& app);
// `dlsm server start|stop|status`: the local daemon (job_server.cpp).
void add_server_commands(CLI::App& app);
// `dlsm connect SERVER [--for 8h]`, `dlsm disconnect SERVER`: one SSH login kept in the
// background for later commands (job_connect.cpp).
void add_connect_commands(CLI::App& app);

} // namespace dlsm::client
