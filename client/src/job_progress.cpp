// Progress display of a running job (job_progress.hpp).
#include "job_progress.hpp"

#include <sys/ioctl.h>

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

ProgressView::ProgressView(std::FILE* out, bool tty, std::chrono::milliseconds plain_interval,
                           std::chrono::milliseconds redraw_interval)
    : out_(out), tty_(tty), interval_(plain_interval), redraw_interval_(redraw_interval) {}

std::string ProgressView::format(const nlohmann::json& p, bool with_bar, int width) {
    const double f = std::clamp(num(p, "fraction"), 0.0, 1.0);
    std::string line = fmt::format("{:5.1f}%  step {}/{}  ETA {}", 100 * f,
                                   (long long)num(p, "step"), (long long)num(p, "steps"),
                                   f >= 1 ? std::string("0:00") : duration(num(p, "eta")));
    const std::string extras[] = {
        fmt::format("  {:.3g} particle-steps/s", num(p, "particle_steps_per_s")),
        fmt::format("  broken {}", (long long)num(p, "broken_bonds")),
        fmt::format("  KE {:.4g} J", num(p, "kinetic_energy"))};
    const auto fits = [&](std::size_t n) { return width <= 0 || n <= std::size_t(width); };
    for (const std::string& e : extras) {
        if (!fits(line.size() + e.size()))
            break;
        line += e;
    }
    if (!fits(line.size()))
        line.resize(std::size_t(width));
    if (with_bar) {
        // "[" + bar + "] ": 24 wide, narrower to fit, none below 8
        int bar = 24;
        if (width > 0)
            bar = std::min(bar, width - int(line.size()) - 3);
        if (bar >= 8) {
            const int filled = int(f * bar);
            line = "[" + std::string(std::size_t(filled), '#') +
                   std::string(std::size_t(bar - filled), '.') + "] " + line;
        }
    }
    return line;
}

int ProgressView::width() const {
    winsize ws{};
    if (::ioctl(::fileno(out_), TIOCGWINSZ, &ws) == 0 && ws.ws_col > 0)
        return ws.ws_col;
    return 80;
}

void ProgressView::draw() {
    // (one column short of the width: a line filling the last column wraps on some terminals)
    std::fprintf(out_, "\r\033[K%s", format(last_, true, width() - 1).c_str());
    std::fflush(out_);
    drawn_ = true;
    pending_ = false;
    last_draw_ = std::chrono::steady_clock::now();
}

void ProgressView::progress(const nlohmann::json& p) {
    last_ = p;
    const auto now = std::chrono::steady_clock::now();
    const bool done = num(p, "fraction") >= 1;
    if (tty_) {
        if (done || !drawn_ || now - last_draw_ >= redraw_interval_)
            draw();
        else
            pending_ = true;
        return;
    }
    if (done || now - last_plain_ >= interval_) {
        std::fprintf(out_, "%s\n", format(p, false).c_str());
        std::fflush(out_);
        last_plain_ = now;
    }
}

void ProgressView::message(const std::string& line, std::FILE* stream) {
    std::FILE* to = stream ? stream : out_;
    if (tty_ && drawn_) {
        std::fprintf(out_, "\r\033[K");
        std::fflush(out_);
    }
    std::fprintf(to, "%s\n", line.c_str());
    std::fflush(to);
    if (tty_ && drawn_ && last_.is_object())
        draw();
}

void ProgressView::finish() {
    if (tty_ && pending_ && last_.is_object())
        draw();
    if (tty_ && drawn_)
        std::fprintf(out_, "\n");
    drawn_ = false;
    std::fflush(out_);
}

} // namespace dlsm::client
