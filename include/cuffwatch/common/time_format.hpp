// ISO-8601 times and calendar dates as they appear at every external edge (API, files, database):
// UTC with millisecond precision and a 'Z', and plain YYYY-MM-DD dates, validated strictly.
#pragma once

#include <optional>
#include <string>
#include <string_view>

#include "cuffwatch/common/clock.hpp"

namespace cuffwatch::common {

// "2026-12-13T11:22:33.456Z"
std::string format_utc(SystemTime t);

// Accepts "YYYY-MM-DDTHH:MM[:SS[.fff…]]" followed by "Z" or "±HH:MM"; returns nullopt on anything else,
// including impossible dates (2026-02-30) and out-of-range fields.
std::optional<SystemTime> parse_utc(std::string_view text);

struct CalendarDate {
  int year, month, day;
  auto operator<=>(const CalendarDate&) const = default;
};

// Strict "YYYY-MM-DD" (a real calendar date).
std::optional<CalendarDate> parse_date(std::string_view text);
std::string format_date(const CalendarDate& d);
CalendarDate utc_date(SystemTime t);

}  // namespace cuffwatch::common
