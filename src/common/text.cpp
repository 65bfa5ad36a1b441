#include "cuffwatch/common/text.hpp"

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string>

namespace cuffwatch::common {
namespace {

char32_t lower(char32_t c) {
  if (c >= 'A' && c <= 'Z') return c + 32;
  if (c < 0xC0) return c;
  if (c <= 0xDE) return c == 0xD7 ? c : c + 0x20;                       // À..Þ except ×
  if (c >= 0x100 && c <= 0x137) return c | 1;                           // Ā..ķ: pairs, capital even
  if (c >= 0x139 && c <= 0x148) return (c & 1) ? c + 1 : c;             // Ĺ..ň: capital odd
  if (c >= 0x14A && c <= 0x177) return c | 1;                           // Ŋ..ŷ
  if (c == 0x178) return 0xFF;                                          // Ÿ
  if (c >= 0x179 && c <= 0x17E) return (c & 1) ? c + 1 : c;             // Ź..ž
  if (c >= 0x391 && c <= 0x3AB && c != 0x3A2) return c + 0x20;          // Greek capitals
  if (c >= 0x400 && c <= 0x40F) return c + 0x50;                        // Ѐ..Џ
  if (c >= 0x410 && c <= 0x42F) return c + 0x20;                        // А..Я
  return c;
}

void append_utf8(std::string& out, char32_t c) {
  if (c < 0x80) {
    out += static_cast<char>(c);
  } else if (c < 0x800) {
    out += static_cast<char>(0xC0 | (c >> 6));
    out += static_cast<char>(0x80 | (c & 0x3F));
  } else if (c < 0x10000) {
    out += static_cast<char>(0xE0 | (c >> 12));
    out += static_cast<char>(0x80 | ((c >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (c & 0x3F));
  } else {
    out += static_cast<char>(0xF0 | (c >> 18));
    out += static_cast<char>(0x80 | ((c >> 12) & 0x3F));
    out += static_cast<char>(0x80 | ((c >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (c & 0x3F));
  }
}

}  // namespace

std::string fold_case(std::string_view s) {
  std::string out;
  out.reserve(s.size());
  std::size_t i = 0;
  while (i < s.size()) {
    const auto b = static_cast<unsigned char>(s[i]);
    const std::size_t n = b < 0x80 ? 1 : (b >> 5) == 0x6 ? 2 : (b >> 4) == 0xE ? 3 : 4;
    if (n == 1) {
      out += static_cast<char>(b >= 'A' && b <= 'Z' ? b + 32 : b);
      ++i;
      continue;
    }
    if (i + n > s.size()) {  // truncated sequence: keep the bytes as they are
      out.append(s.substr(i));
      break;
    }
    char32_t c = n == 2 ? b & 0x1F : n == 3 ? b & 0x0F : b & 0x07;
    for (std::size_t k = 1; k < n; ++k) c = (c << 6) | (static_cast<unsigned char>(s[i + k]) & 0x3F);
    append_utf8(out, lower(c));
    i += n;
  }
  return out;
}

bool parse_finite_number(std::string_view text, double& value) {
  if (text.empty()) return false;
  const std::string copy(text);   // strtod needs a terminated string
  char* end = nullptr;
  const double v = std::strtod(copy.c_str(), &end);
  if (end != copy.c_str() + copy.size() || !std::isfinite(v)) return false;
  value = v;
  return true;
}

}  // namespace cuffwatch::common
