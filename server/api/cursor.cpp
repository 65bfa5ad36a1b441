#include "api/cursor.hpp"

#include <sodium.h>

#include <cstring>

#include <nlohmann/json.hpp>

#include "cuffwatch/common/error.hpp"

namespace cuffwatch::server::api {

namespace {
common::Error bad_cursor() {
  return common::Error(common::ErrorKind::invalid_input, "invalid_cursor",
                       "the cursor is not valid for this list (use next_cursor of the previous page, with the same sort)",
                       "cursor");
}
}  // namespace

std::string encode_cursor(const store::Keyset& k, const std::string& sort) {
  const std::string payload = nlohmann::json{{"s", sort}, {"k", k.key}, {"i", k.id}}.dump();
  std::string out(sodium_base64_ENCODED_LEN(payload.size(), sodium_base64_VARIANT_URLSAFE_NO_PADDING), '\0');
  sodium_bin2base64(out.data(), out.size(), reinterpret_cast<const unsigned char*>(payload.data()), payload.size(),
                    sodium_base64_VARIANT_URLSAFE_NO_PADDING);
  out.resize(std::strlen(out.c_str()));
  return out;
}

store::Keyset decode_cursor(const std::string& cursor, const std::string& sort) {
  if (cursor.empty() || cursor.size() > 1024) throw bad_cursor();
  std::string raw(cursor.size(), '\0');
  std::size_t len = 0;
  if (sodium_base642bin(reinterpret_cast<unsigned char*>(raw.data()), raw.size(), cursor.data(), cursor.size(), nullptr, &len,
                        nullptr, sodium_base64_VARIANT_URLSAFE_NO_PADDING) != 0)
    throw bad_cursor();
  raw.resize(len);
  const auto j = nlohmann::json::parse(raw, nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("s") || !j.contains("k") || !j.contains("i") || !j["s"].is_string() ||
      !j["k"].is_string() || !j["i"].is_number_integer() || j["s"].get<std::string>() != sort || j["i"].get<std::int64_t>() < 1)
    throw bad_cursor();
  return store::Keyset{j["k"].get<std::string>(), j["i"].get<std::int64_t>()};
}

}  // namespace cuffwatch::server::api
