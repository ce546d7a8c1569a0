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
    // `tty`: redraw one line on `out`, at most once per `redraw_interval` (the last record is
    // drawn before any message and at the end), fitted to the terminal's width (read at every
    // redraw: a resized window is followed); else print lines, at most one per
    // `plain_interval` (and the last).
    ProgressView(std::FILE* out, bool tty,
                 std::chrono::milliseconds plain_interval = std::chrono::seconds(2),
                 std::chrono::milliseconds redraw_interval = std::chrono::milliseconds(100));
    // A progress record (progress.jsonl line or progress event: step, steps, fraction, eta,
    // particle_steps_per_s, broken_bonds, kinetic_energy, time).
    void progress(const nlohmann::json& p);
    // A line that is not progress (state change, note, the solver's stderr): printed on its
    // own line of `stream` (nullptr: `out`), the progress line cleared first and redrawn after.
    void message(const std::string& line, std::FILE* stream = nullptr);
    // Ends the redrawn line (before the program prints anything else).
    void finish();

    // One line: "[bar] 42.0%  step 420/1000  ETA 0:03  1.2e+07 particle-steps/s  broken 12
    // KE 0.00063 J"; with `width` > 0 at most `width` characters: the bar narrower or left out,
    // then the kinetic energy, the broken bonds and the rate dropped, in that order.
    static std::string format(const nlohmann::json& p, bool with_bar, int width = 0);

private:
    void draw();
    int width() const; // the terminal's columns, 80 when unknown

    std::FILE* out_;
    bool tty_;
    bool drawn_ = false;
    bool pending_ = false; // a record not drawn yet (redraw_interval)
    std::chrono::milliseconds interval_, redraw_interval_;
    std::chrono::steady_clock::time_point last_plain_{}, last_draw_{};
    nlohmann::json last_;
};

} // namespace dlsm::client
