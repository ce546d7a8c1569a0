// The `dlsm` command line's shared machinery (cli_support.hpp).
#include "cli_support.hpp"

#include <cmath>
#include <exception>
#include <functional>
#include <iostream>
#include <new>
#include <sstream>
#include <system_error>

namespace dlsm::client {

#ifndef DLSM_VERSION
#define DLSM_VERSION "unknown"
#endif

int exit_code(ErrorCode code) {
    switch (code) {
    case ErrorCode::InvalidConfig:
    case ErrorCode::InvalidModel:
    case ErrorCode::InvalidResult:
    case ErrorCode::Unstable:
        return kExitBadInput;
    case ErrorCode::Io:
    case ErrorCode::Internal:
        return kExitFailure;
    }
    return kExitFailure;
}

namespace {

std::string with_unit(const std::string& text, const std::string& unit) {
    return unit.empty() ? text : text + " (" + unit + ")";
}

// Parses the whole input as a finite double; an error message on failure.
std::string read_number(const std::string& input, double& value) {
    try {
        std::size_t used = 0;
        value = std::stod(input, &used);
        if (used != input.size() || !std::isfinite(value))
            return "\"" + input + "\" is not a finite number";
    } catch (const std::exception&) {
        return "\"" + input + "\" is not a number";
    }
    return std::string();
}

CLI::Validator number_check(std::function<bool(double)> ok, const std::string& rule,
                            const std::string& unit) {
    return CLI::Validator(
        [ok = std::move(ok), rule, unit](std::string& input) -> std::string {
            double value = 0;
            std::string error = read_number(input, value);
            if (!error.empty())
                return error;
            if (!ok(value))
                return with_unit(input + " is not allowed: must be " + rule, unit);
            return std::string();
        },
        with_unit(rule, unit));
}

std::string show(double v) {
    std::ostringstream out;
    out << v;
    return out.str();
}

} // namespace

CLI::Validator above(double lo, const std::string& unit) {
    return number_check([lo](double v) { return v > lo; }, "> " + show(lo), unit);
}

CLI::Validator at_least(double lo, const std::string& unit) {
    return number_check([lo](double v) { return v >= lo; }, ">= " + show(lo), unit);
}

CLI::Validator in_range(double lo, double hi, const std::string& unit) {
    return number_check([lo, hi](double v) { return v >= lo && v <= hi; },
                        "in [" + show(lo) + ", " + show(hi) + "]", unit);
}

CLI::Validator integer_at_least(std::int64_t lo) {
    return CLI::Validator(
        [lo](std::string& input) -> std::string {
            try {
                std::size_t used = 0;
                const long long v = std::stoll(input, &used);
                if (used != input.size())
                    return "\"" + input + "\" is not an integer";
                if (v < lo)
                    return input + " is not allowed: must be >= " + std::to_string(lo);
            } catch (const std::exception&) {
                return "\"" + input + "\" is not an integer";
            }
            return std::string();
        },
        "integer >= " + std::to_string(lo));
}

void configure_app(CLI::App& app) {
    app.name("dlsm");
    app.description("dlsm: build, check and run Distinct Lattice Spring Model simulations "
                    "(rock fracture and wave propagation).");
    app.set_version_flag("--version", std::string("dlsm ") + DLSM_VERSION);
    app.require_subcommand(1);
    app.footer("Run 'dlsm <command> --help' for the options of a command.");
}

int run_app(CLI::App& app, int argc, const char* const* argv) {
    try {
        app.parse(argc, argv);
        return kExitOk;
    } catch (const CLI::ParseError& e) {
        if (e.get_exit_code() == static_cast<int>(CLI::ExitCodes::Success))
            return app.exit(e); // --help, --version: printed to stdout
        std::cerr << "dlsm: error: " << e.what() << "\n"
                  << "Run with --help for more information.\n";
        return kExitBadInput;
    } catch (const CommandExit& e) {
        return e.code();
    } catch (const Error& e) {
        std::cerr << "dlsm: error: " << e.what() << "\n";
        return exit_code(e.code());
    } catch (const UsageError& e) {
        std::cerr << "dlsm: error: " << e.what() << "\n";
        return kExitBadInput;
    } catch (const std::bad_alloc&) {
        std::cerr << "dlsm: error: out of memory\n";
        return kExitFailure;
    } catch (const std::exception& e) {
        std::cerr << "dlsm: error: " << e.what() << "\n";
        return kExitFailure;
    } catch (...) {
        std::cerr << "dlsm: error: unknown failure\n";
        return kExitFailure;
    }
}

void check_output_dir(const std::filesystem::path& dir, bool force, const std::string& option) {
    namespace fs = std::filesystem;
    std::error_code ec;
    const fs::file_status status = fs::status(dir, ec);
    if (ec && status.type() != fs::file_type::not_found) {
        throw Error(ErrorCode::Io,
                    dir.string() + ": cannot inspect the output folder: " + ec.message());
    }
    if (!fs::exists(status))
        return;
    if (!fs::is_directory(status)) {
        throw UsageError(option + " " + dir.string() +
                         ": exists and is not a folder; choose another path");
    }
    const bool empty = fs::is_empty(dir, ec);
    if (ec) {
        throw Error(ErrorCode::Io,
                    dir.string() + ": cannot list the output folder: " + ec.message());
    }
    if (!empty && !force) {
        throw UsageError(option + " " + dir.string() +
                         ": the folder exists and is not empty; pass --force to overwrite the "
                         "model in it (model.json and particles.h5 are replaced, other files "
                         "are kept)");
    }
}

} // namespace dlsm::client
