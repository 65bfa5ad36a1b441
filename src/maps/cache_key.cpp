#include "cuffwatch/maps/cache_key.hpp"

#include <sodium.h>

#include <bit>
#include <cstdint>
#include <cstdio>

#include "cuffwatch/common/error.hpp"

namespace cuffwatch::maps {

CacheKeyEncoder& CacheKeyEncoder::field(std::string_view s) {
  text_ += '\n';
  text_ += std::to_string(s.size());
  text_ += ':';
  text_ += s;
  return *this;
}

CacheKeyEncoder& CacheKeyEncoder::number(double x) {
  const auto bits = std::bit_cast<std::uint64_t>(x == 0 ? 0.0 : x);
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(bits));
  text_ += '\n';
  text_ += buf;
  return *this;
}

CacheKeyEncoder& CacheKeyEncoder::numbers(const std::vector<double>& xs) {
  count(xs.size());
  for (double x : xs) number(x);
  return *this;
}

std::string CacheKeyEncoder::hex() const {
  if (sodium_init() < 0) throw common::Error(common::ErrorKind::internal, "internal", "libsodium could not be initialised");
  unsigned char sum[32];
  crypto_generichash(sum, sizeof sum, reinterpret_cast<const unsigned char*>(text_.data()), text_.size(), nullptr, 0);
  std::string out(65, '\0');
  sodium_bin2hex(out.data(), out.size(), sum, sizeof sum);
  out.pop_back();
  return out;
}

}  // namespace cuffwatch::maps
