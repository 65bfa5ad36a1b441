#include "handlers/common.hpp"

namespace cuffwatch::server {

void check_username(const std::string& field, const std::string& u) {
  bool ok = u.size() >= 3 && u.size() <= 64;
  for (char c : u) ok = ok && ((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '.' || c == '_' || c == '-');
  if (!ok) throw common::invalid_field(field, "'" + field + "' must be 3 to 64 characters of a-z, 0-9, '.', '_' or '-'");
}

void check_password(const App& app, const std::string& field, const std::string& p) {
  // The minimum counts characters (what people type), the maximum bytes (what the hash reads).
  const auto min = static_cast<std::size_t>(app.config().auth.min_password_length);
  std::size_t chars = 0;
  for (unsigned char c : p) chars += (c & 0xC0) != 0x80;
  if (chars < min || p.size() > 1024)
    throw common::invalid_field(field, "'" + field + "' must be at least " + std::to_string(min) +
                                           " characters (and at most 1024 bytes) long");
}

}  // namespace cuffwatch::server
