// Cache keys: a canonical encoding of everything a result depends on, hashed — one encoder for map files and
// map sets alike, so that "equal inputs, equal key; any change, another key" holds the same way everywhere.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "cuffwatch/common/pose_grid.hpp"

namespace cuffwatch::maps {

// Fields are length-prefixed (no value can forge a separator), doubles written by their bits (no formatting),
// −0 folded onto +0 (the same node). The encoding starts with a tag naming what is keyed and its version.
class CacheKeyEncoder {
 public:
  explicit CacheKeyEncoder(std::string_view tag) : text_(tag) {}

  CacheKeyEncoder& field(std::string_view s);
  CacheKeyEncoder& number(double x);
  CacheKeyEncoder& count(std::size_t n) { return field(std::to_string(n)); }
  CacheKeyEncoder& axis(const common::PoseAxis& a) { return number(a.start_deg).number(a.step_deg).count(static_cast<std::size_t>(a.count)); }
  CacheKeyEncoder& grid(const common::PoseGrid& g) { return axis(g.ar).axis(g.pe).axis(g.se); }
  CacheKeyEncoder& numbers(const std::vector<double>& xs);   // the count, then each

  // 64 lower-case hex digits: BLAKE2b-256 of the encoding. common::Error (internal) if libsodium cannot start.
  std::string hex() const;

 private:
  std::string text_;
};

}  // namespace cuffwatch::maps
