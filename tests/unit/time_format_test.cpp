#include "cuffwatch/common/time_format.hpp"

#include <gtest/gtest.h>

using namespace cuffwatch::common;

TEST(TimeFormat, RoundTripsMilliseconds) {
  const auto t = parse_utc("2026-12-13T11:22:33.456Z");
  ASSERT_TRUE(t);
  EXPECT_EQ(format_utc(*t), "2026-12-13T11:22:33.456Z");
}

TEST(TimeFormat, NormalisesOffsetsToUtc) {
  EXPECT_EQ(format_utc(*parse_utc("2026-12-13T12:00:00+01:00")), "2026-12-13T11:00:00.000Z");
  EXPECT_EQ(format_utc(*parse_utc("2026-12-13T00:30-00:45")), "2026-12-13T01:15:00.000Z");
}

TEST(TimeFormat, RefusesAmbiguousOrImpossibleTimes) {
  EXPECT_FALSE(parse_utc("2026-12-13T11:22:33"));       // no zone
  EXPECT_FALSE(parse_utc("2026-02-30T00:00:00Z"));      // no such day
  EXPECT_FALSE(parse_utc("2026-12-13T24:00:00Z"));
  EXPECT_FALSE(parse_utc("2026-12-13 11:22:33Z"));
  EXPECT_FALSE(parse_utc("2026-12-13T11:22:33.Z"));
  EXPECT_FALSE(parse_utc("2026-12-13T11:22:33Zjunk"));
  EXPECT_FALSE(parse_utc(""));
}

TEST(TimeFormat, DatesAreStrict) {
  EXPECT_EQ(parse_date("2024-02-29"), (CalendarDate{2024, 2, 29}));
  EXPECT_FALSE(parse_date("2023-02-29"));
  EXPECT_FALSE(parse_date("2023-2-01"));
  EXPECT_FALSE(parse_date("2023-02-01T00:00Z"));
  EXPECT_EQ(format_date({1950, 7, 4}), "1950-07-04");
}
