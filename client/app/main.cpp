// `dlsm`: the workstation command line. Builds the CLI11 app from the command groups
// (commands.hpp) and runs it; run_app() reports every error as "dlsm: error: <message>" with
// exit code 2 (bad input) or 1 (other failures).
#include <exception>
#include <iostream>

#include <CLI/CLI.hpp>

#include "cli_support.hpp"
#include "commands.hpp"
#include "job_keys.hpp"

int main(int argc, char** argv) try {
    CLI::App app;
    dlsm::client::configure_app(app);
    dlsm::client::add_model_commands(app);
    dlsm::client::add_validate_command(app);
    dlsm::client::add_merge_command(app);
    dlsm::client::add_job_commands(app);
    dlsm::client::add_watch_command(app);
    dlsm::client::add_fetch_command(app);
    dlsm::client::add_run_command(app);
    dlsm::client::add_server_commands(app);
    dlsm::client::add_connect_commands(app);
    dlsm::client::add_keys_commands(app);
    return dlsm::client::run_app(app, argc, argv);
} catch (const std::exception& e) { // an error outside every handler: a message, not abort()
    std::cerr << "dlsm: error: " << e.what() << std::endl;
    return 1;
} catch (...) {
    std::cerr << "dlsm: error: unknown exception" << std::endl;
    return 1;
}
