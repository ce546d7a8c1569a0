// The `dlsm` command line's shared machinery (cli_support.hpp).
#include "cli_support.hpp"

#include <algorithm>
#include <cmath>
#include <exception>
#include <functional>
#include <iostream>
#include <new>
#include <sstream>
#include <system_error>
#include <vector>

#include "dlsm/protocol/protocol_names.hpp"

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

namespace {

std::size_t edit_distance(const std::string& a, const std::string& b) {
    std::vector<std::size_t> row(b.size() + 1);
    for (std::size_t j = 0; j <= b.size(); ++j)
        row[j] = j;
    for (std::size_t i = 1; i <= a.size(); ++i) {
        std::size_t diagonal = row[0];
        row[0] = i;
        for (std::size_t j = 1; j <= b.size(); ++j) {
            const std::size_t up = row[j];
            row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] != b[j - 1])});
            diagonal = up;
        }
    }
    return row[b.size()];
}

// The nearest of `names` to `word` as " (did you mean 'X'?)", or "" when none is near (at
// most a third of the word's letters, and 2, wrong; or the word a prefix of exactly one).
std::string suggestion(const std::string& word, const std::vector<std::string>& names) {
    std::string best;
    std::size_t best_d = std::max<std::size_t>(2, word.size() / 3) + 1;
    std::vector<std::string> prefixed;
    for (const std::string& n : names) {
        const std::size_t d = edit_distance(word, n);
        if (d < best_d) {
            best_d = d;
            best = n;
        }
        if (n.rfind(word, 0) == 0)
            prefixed.push_back(n);
    }
    if (best.empty() && prefixed.size() == 1)
        best = prefixed.front();
    return best.empty() ? std::string() : " (did you mean '" + best + "'?)";
}

std::vector<std::string> command_names(const CLI::App& app) {
    std::vector<std::string> names;
    for (const CLI::App* sub :
         app.get_subcommands([](const CLI::App* a) { return !a->get_name().empty(); }))
        names.push_back(sub->get_name());
    return names;
}

// Every "--long" name of `app`'s options, those of its option groups included.
void long_names(const CLI::App& app, std::vector<std::string>& names) {
    for (const CLI::Option* o : app.get_options()) {
        for (const std::string& l : o->get_lnames())
            names.push_back("--" + l);
    }
    for (const CLI::App* g :
         app.get_subcommands([](const CLI::App* a) { return a->get_name().empty(); }))
        long_names(*g, names);
}

// A parse error in the user's words: an unknown command or option named, with the nearest
// one; a command group given without its command told which it takes. Empty: CLI11's own
// message is as good.
std::string explain(const CLI::App& app, int argc, const char* const* argv,
                    const CLI::ParseError& e) {
    const CLI::App* cur = &app;
    std::string path = "dlsm";
    int i = 1;
    for (; i < argc; ++i) {
        const std::string w = argv[i];
        if (w.empty() || w[0] == '-')
            break;
        const auto names = command_names(*cur);
        if (names.empty())
            break;
        if (std::find(names.begin(), names.end(), w) == names.end()) {
            return "'" + path + "' has no command '" + w + "'" + suggestion(w, names) + "; see '" +
                   path + " --help'";
        }
        cur = const_cast<CLI::App*>(cur)->get_subcommand(w);
        path += " " + w;
    }
    const auto names = command_names(*cur);
    if (!names.empty() && std::string(e.what()).find("subcommand") != std::string::npos) {
        std::string list;
        for (const std::string& n : names)
            list += (list.empty() ? "" : ", ") + n;
        return "'" + path + "' needs a command: " + list + " (see '" + path + " --help')";
    }
    if (dynamic_cast<const CLI::ExtrasError*>(&e) != nullptr) {
        std::vector<std::string> options;
        long_names(*cur, options);
        for (int k = i; k < argc; ++k) {
            std::string w = argv[k];
            if (w.rfind("--", 0) != 0 || w.size() < 3)
                continue;
            w = w.substr(0, w.find('='));
            if (std::find(options.begin(), options.end(), w) != options.end())
                continue;
            return "'" + path + "' has no option " + w + suggestion(w, options) + "; see '" + path +
                   " --help'";
        }
    }
    return {};
}

} // namespace

int run_app(CLI::App& app, int argc, const char* const* argv) {
    // `dlsm help [COMMAND…]`: the help of that command.
    std::vector<const char*> words(argv, argv + argc);
    if (argc >= 2 && std::string(argv[1]) == "help") {
        words.erase(words.begin() + 1);
        words.push_back("--help");
    }
    try {
        app.parse(int(words.size()), words.data());
        return kExitOk;
    } catch (const CLI::ParseError& e) {
        if (e.get_exit_code() == static_cast<int>(CLI::ExitCodes::Success))
            return app.exit(e); // --help, --version: printed to stdout
        const std::string better = explain(app, int(words.size()), words.data(), e);
        if (!better.empty()) {
            std::cerr << "dlsm: error: " << better << "\n";
        } else {
            std::cerr << "dlsm: error: " << e.what() << "\n"
                      << "Run with --help for more information.\n";
        }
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

CLI::Validator job_id_check() {
    return CLI::Validator(
        [](std::string& id) -> std::string {
            if (protocol::is_job_id(id))
                return {};
            return "no job '" + id.substr(0, 64) +
                   "' (job ids look like 3f9a1c2b7d4e: 12 hex digits; see dlsm list)";
        },
        "JOB");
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
