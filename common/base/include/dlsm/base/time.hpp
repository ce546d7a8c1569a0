#pragma once
// Wall-clock time stamps (dlsm_base), UTC ISO-8601 in the two precisions the files use: whole
// seconds ("2026-12-23T16:21:12Z": run.json's started/finished) and milliseconds
// ("2026-12-23T16:21:12.345Z": the daemon's job.json, journal, shepherd.json and exit.json).
// Both sort as text in time order within one precision.

#include <cstdint>
#include <string>

namespace dlsm {

// Milliseconds since the Unix epoch (system clock).
std::int64_t unix_ms();

// "YYYY-MM-DDTHH:MM:SSZ" for `unix_s` seconds since the epoch.
std::string utc_iso_seconds(std::int64_t unix_s);
// "YYYY-MM-DDTHH:MM:SS.mmmZ" for `unix_ms` milliseconds since the epoch (unix_ms >= 0).
std::string utc_iso_millis(std::int64_t unix_ms);

// Now, in either precision.
std::string utc_now_seconds();
std::string utc_now_millis();

} // namespace dlsm
