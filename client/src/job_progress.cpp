// Progress display of a running job (job_progress.hpp).
#include "job_progress.hpp"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

namespace dlsm::client {

namespace {

std::string duration(double s) {
    if (!std::isfinite(s) || s < 0)
        return "?";
    const long long t = (long long)std::llround(s);
    if (t >= 3600)
        return fmt::format("{}:{:02}:{:02}", t / 3600, (t / 60) % 60, t % 60);
    return fmt::format("{}:{:02}", t / 60, t % 60);
}

double num(const nlohmann::json& p, const char* key) {
    return p.contains(key) && p[key].is_number() ? p[key].get<double>() : 0.0;
}

} // namespace

ProgressView::ProgressView(std::FILE* out, bool tty, std::chrono::milliseconds plain_interval)
    : out_(out), tty_(tty), interval_(plain_interval) {}

std::string ProgressView::format(const nlohmann::json& p, bool with_bar) {
    const double f = std::clamp(num(p, "fraction"), 0.0, 1.0);
    std::string bar;
    if (with_bar) {
        const int width = 24;
        const int filled = int(f * width);
        bar = "[" + std::string(std::size_t(filled), '#') +
              std::string(std::size_t(width - filled), '.') + "] ";
    }
    return fmt::format(
        "{}{:5.1f}%  step {}/{}  ETA {}  {:.3g} particle-steps/s  broken {}  KE {:.4g} J", bar,
        100 * f, (long long)num(p, "step"), (long long)num(p, "steps"),
        f >= 1 ? std::string("0:00") : duration(num(p, "eta")), num(p, "particle_steps_per_s"),
        (long long)num(p, "broken_bonds"), num(p, "kinetic_energy"));
}

void ProgressView::progress(const nlohmann::json& p) {
    last_ = p;
    if (tty_) {
        std::fprintf(out_, "\r\033[K%s", format(p, true).c_str());
        std::fflush(out_);
        drawn_ = true;
        return;
    }
    const auto now = std::chrono::steady_clock::now();
    const bool done = num(p, "fraction") >= 1;
    if (done || now - last_plain_ >= interval_) {
        std::fprintf(out_, "%s\n", format(p, false).c_str());
        std::fflush(out_);
        last_plain_ = now;
    }
}

void ProgressView::message(const std::string& line) {
    if (tty_ && drawn_)
        std::fprintf(out_, "\r\033[K");
    std::fprintf(out_, "%s\n", line.c_str());
    if (tty_ && drawn_ && last_.is_object())
        std::fprintf(out_, "%s", format(last_, true).c_str());
    std::fflush(out_);
}

void ProgressView::finish() {
    if (tty_ && drawn_)
        std::fprintf(out_, "\n");
    drawn_ = false;
    std::fflush(out_);
}

} // namespace dlsm::client
