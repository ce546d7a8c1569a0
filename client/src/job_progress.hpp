#pragma once
// Progress display of a running job, shared by `dlsm watch` and `dlsm run`: on a terminal one
// line redrawn in place (bar, % done, step, ETA, particle-steps/s, broken bonds, kinetic
// energy); otherwise plain lines, at most one per `plain_interval`.

#include <chrono>
#include <cstdio>
#include <string>

#include <nlohmann/json.hpp>

namespace dlsm::client {

class ProgressView {
public:
    // `tty`: redraw one line on `out`; else print lines.
    ProgressView(std::FILE* out, bool tty,
                 std::chrono::milliseconds plain_interval = std::chrono::seconds(2));
    // A progress record (progress.jsonl line or progress event: step, steps, fraction, eta,
    // particle_steps_per_s, broken_bonds, kinetic_energy, time).
    void progress(const nlohmann::json& p);
    // A line that is not progress (state change, note): printed on its own line.
    void message(const std::string& line);
    // Ends the redrawn line (before the program prints anything else).
    void finish();

    static std::string format(const nlohmann::json& p, bool with_bar);

private:
    std::FILE* out_;
    bool tty_;
    bool drawn_ = false;
    std::chrono::milliseconds interval_;
    std::chrono::steady_clock::time_point last_plain_{};
    nlohmann::json last_;
};

} // namespace dlsm::client
