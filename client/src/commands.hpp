#pragma once
// The `dlsm` command line: each group of subcommands registers itself on the top-level app
// with one add_*_commands() function, defined in its own file (client/src/<group>_command*.cpp)
// and called from client/app/main.cpp. A subcommand does its work in its CLI11 callback and
// reports failure by throwing: dlsm::Error (codes in dlsm/common/error.hpp) or
// dlsm::client::UsageError (cli_support.hpp); run_app() turns both into
// "dlsm: error: <message>" and the exit code.
//
// Groups planned next (each in its own file, same pattern): submit, list, status, watch,
// logs, cancel, restart (jobs on a daemon), fetch, merge, plot, run (local).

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

} // namespace dlsm::client
