// Opaque pagination cursors: the keyset of the last row a page returned, bound to the sort it was
// made for, as base64url JSON. A cursor from another sort, or one that does not decode, is refused.
#pragma once

#include <optional>
#include <string>

#include "cuffwatch/store/records.hpp"

namespace cuffwatch::server::api {

std::string encode_cursor(const store::Keyset& k, const std::string& sort);
// The next_cursor of a page: absent when the page is the last one.
inline std::optional<std::string> next_cursor(const std::optional<store::Keyset>& next, const std::string& sort) {
  if (!next) return std::nullopt;
  return encode_cursor(*next, sort);
}
// Throws invalid_cursor.
store::Keyset decode_cursor(const std::string& cursor, const std::string& sort);

}  // namespace cuffwatch::server::api
