#include "api/json_writer.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

using cuffwatch::server::api::JsonWriter;

// Whatever the writer produces must parse back to the same values, however odd the strings.
TEST(JsonWriter, EscapesEverythingThatNeedsIt) {
  const std::string nasty = "quote\" back\\slash \n\r\t \x01\x1f\x7f '; DROP TABLE patients; -- Zoë 🦾 漢字";
  std::string out;
  JsonWriter w(out);
  w.begin_object().field("s", nasty).field("n", std::int64_t{-42}).field("b", true);
  w.key("none").null().key("list").begin_array().value(1).value(2).end_array();
  w.key("empty").begin_object().end_object().end_object();
  const auto j = nlohmann::json::parse(out);
  EXPECT_EQ(j["s"], nasty);
  EXPECT_EQ(j["n"], -42);
  EXPECT_EQ(j["b"], true);
  EXPECT_TRUE(j["none"].is_null());
  EXPECT_EQ(j["list"], nlohmann::json::array({1, 2}));
  EXPECT_TRUE(j["empty"].is_object() && j["empty"].empty());
}

#include "api/json_body.hpp"
#include "cuffwatch/common/text.hpp"

TEST(Text, FoldsEuropeanCapitals) {
  using cuffwatch::common::fold_case;
  EXPECT_EQ(fold_case("Jürgen ÖLMANN-Çelik"), "jürgen ölmann-çelik");
  EXPECT_EQ(fold_case("ŁUKASZ ŻÓŁW"), "łukasz żółw");
  EXPECT_EQ(fold_case("ΑΘΗΝΑ Иванов"), "αθηνα иванов");
  EXPECT_EQ(fold_case("漢字 🦾 ×"), "漢字 🦾 ×");
}

TEST(Utf8, StrictValidation) {
  using cuffwatch::server::api::valid_utf8;
  EXPECT_TRUE(valid_utf8("plain ascii"));
  EXPECT_TRUE(valid_utf8("Zoë 漢字 🦾"));
  EXPECT_FALSE(valid_utf8("\xff"));
  EXPECT_FALSE(valid_utf8("\xc3"));              // truncated
  EXPECT_FALSE(valid_utf8("\xc0\xaf"));          // overlong '/'
  EXPECT_FALSE(valid_utf8("\xed\xa0\x80"));      // surrogate
  EXPECT_FALSE(valid_utf8("\xf4\x90\x80\x80"));  // beyond U+10FFFF
}

// Numbers typed on the command line: the whole argument, finite, or refused (the tools' --ar, --activation, ...).
TEST(Text, ParsesOnlyWholeFiniteNumbers) {
  double v = 7;
  EXPECT_TRUE(cuffwatch::common::parse_finite_number("-2.5e-1", v));
  EXPECT_EQ(v, -0.25);
  for (const char* bad : {"", "1.5x", "abc", "nan", "inf", "-inf", "1e999", "2,5"}) {
    double w = 7;
    EXPECT_FALSE(cuffwatch::common::parse_finite_number(bad, w)) << bad;
    EXPECT_EQ(w, 7) << bad;   // unchanged on failure
  }
}
