// Splitting and decoding request targets: path and query string, percent-decoding that refuses
// malformed escapes and NUL bytes, so nothing downstream sees an ambiguous path.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <string_view>

namespace cuffwatch::server {

// nullopt for a malformed escape, a NUL byte, or (when `plus_is_space`) nothing else.
std::optional<std::string> percent_decode(std::string_view in, bool plus_is_space = false);

struct Target {
  std::string path;                                 // decoded
  std::multimap<std::string, std::string> query;    // decoded
};

// nullopt when the target is not an origin-form path or cannot be decoded.
std::optional<Target> parse_target(std::string_view target);

}  // namespace cuffwatch::server
