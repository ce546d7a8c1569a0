#pragma once
// Shared machinery of the `dlsm` command line: the top-level app, error reporting and exit
// codes, optional-valued options, and the output-folder rule of commands that write folders.

#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>

#include <CLI/CLI.hpp>

#include "dlsm/base/error.hpp"

namespace dlsm::client {

// Exit codes of `dlsm`.
inline constexpr int kExitOk = 0;
inline constexpr int kExitFailure = 1;  // I/O failures, internal errors
inline constexpr int kExitBadInput = 2; // bad command line, bad model, bad option values

// A request the command cannot honour as given (existing output folder, conflicting
// options): reported like a dlsm::Error, exit code 2.
class UsageError : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

// Thrown by a command that has already reported its outcome (for example as JSON on stdout)
// and only needs run_app() to return `code`, printing nothing more.
class CommandExit {
public:
    explicit CommandExit(int code) : code_(code) {}
    int code() const { return code_; }

private:
    int code_;
};

// Exit code of a dlsm::Error: 2 for codes that mean bad input (invalid_config, invalid_model,
// invalid_result, unstable), 1 otherwise (io, internal).
int exit_code(ErrorCode code);

// Sets up the top-level `dlsm` app: description, --version (PROJECT_VERSION), one subcommand
// required, and the footer.
void configure_app(CLI::App& app);

// Parses argv and runs the chosen subcommand's callback. Every error ends here: it prints
// "dlsm: error: <message>" to stderr (CLI11 usage errors get a hint to --help) and returns the
// exit code; --help and --version print to stdout and return 0. Never lets an exception out.
int run_app(CLI::App& app, int argc, const char* const* argv);

// The check of a JOB argument: a job id's form (12 hex digits), refused in the user's words
// ("no job 'x' (job ids look like 3f9a1c2b7d4e; see dlsm list)") before any connection.
CLI::Validator job_id_check();

// An option that sets `target` only when given (CLI11 2.1 has no std::optional support).
template <class T>
CLI::Option* add_optional(CLI::App& app, const std::string& name, std::optional<T>& target,
                          const std::string& description) {
    return app.add_option_function<T>(
        name, [&target](const T& value) { target = value; }, description);
}

// Option checks with messages that name the value and the allowed range, e.g.
// "--scale: -1 is not allowed: must be > 0". `unit` is appended in parentheses when non-empty.
CLI::Validator above(double lo, const std::string& unit = "");               // value > lo
CLI::Validator at_least(double lo, const std::string& unit = "");            // value >= lo
CLI::Validator in_range(double lo, double hi, const std::string& unit = ""); // lo <= v <= hi
// An integer >= lo.
CLI::Validator integer_at_least(std::int64_t lo);

// A name → value option (case-insensitive): CLI11's CheckedTransformer replaces the name by the
// value's integer code, so that the option may be bound to the enum (or bool) directly. Only
// the names are accepted (CheckedTransformer alone would also take the integer codes), and an
// unknown name gets "\"plastic\" is not one of bilinear, brittle, ..." (names in map order).
template <class T> CLI::Validator choice(const std::map<std::string, T>& names) {
    std::string list;
    for (const auto& [name, value] : names)
        list += (list.empty() ? "" : ", ") + name;
    const CLI::Validator by_name = CLI::CheckedTransformer(names, CLI::ignore_case);
    return CLI::Validator(
        [by_name, list](std::string& input) -> std::string {
            const std::string given = input;
            // A name is replaced by its code; an input left as it was matched a code.
            if (!by_name(input).empty() || input == given) {
                input = given;
                return "\"" + given + "\" is not one of " + list;
            }
            return std::string();
        },
        "{" + list + "}");
}

// The same for an enumeration listed in model_config.hpp (kLawTypes, kLatticeTypes, ...): the
// names are the values' to_string(), as in model.json.
template <class E, std::size_t N> CLI::Validator choice(const std::array<E, N>& values) {
    std::map<std::string, E> names;
    for (const E value : values)
        names.emplace(to_string(value), value);
    return choice(names);
}

// The rule of commands that write a folder: a missing or empty folder is fine; an existing
// non-empty folder is refused unless `force` (UsageError saying so), and a path that exists
// but is not a folder is always refused. `option` names the option in the message.
void check_output_dir(const std::filesystem::path& dir, bool force, const std::string& option);

} // namespace dlsm::client
