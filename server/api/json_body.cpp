#include "api/json_body.hpp"

#include "cuffwatch/common/error.hpp"

namespace cuffwatch::server::api {

using common::Error;
using common::ErrorKind;
using nlohmann::json;

namespace {

std::size_t utf8_length(const std::string& s) {
  std::size_t n = 0;
  for (unsigned char c : s) n += (c & 0xC0) != 0x80;
  return n;
}

std::string list_of(std::initializer_list<std::string_view> allowed) {
  std::string out;
  for (auto a : allowed) out += (out.empty() ? "" : ", ") + std::string(a);
  return out;
}

}  // namespace

bool valid_utf8(std::string_view s) {
  std::size_t i = 0;
  while (i < s.size()) {
    const auto c = static_cast<unsigned char>(s[i]);
    std::size_t n = c < 0x80 ? 0 : (c >> 5) == 0x6 ? 1 : (c >> 4) == 0xE ? 2 : (c >> 3) == 0x1E ? 3 : 9;
    if (n == 9 || i + n >= s.size()) return false;
    std::uint32_t cp = n == 0 ? c : n == 1 ? c & 0x1F : n == 2 ? c & 0x0F : c & 0x07;
    for (std::size_t k = 1; k <= n; ++k) {
      const auto cc = static_cast<unsigned char>(s[i + k]);
      if ((cc & 0xC0) != 0x80) return false;
      cp = (cp << 6) | (cc & 0x3F);
    }
    // Overlong forms, surrogates and values beyond Unicode are not UTF-8.
    if ((n == 1 && cp < 0x80) || (n == 2 && cp < 0x800) || (n == 3 && (cp < 0x10000 || cp > 0x10FFFF)) ||
        (cp >= 0xD800 && cp <= 0xDFFF))
      return false;
    i += n + 1;
  }
  return true;
}

json parse_object(std::string_view body) {
  if (!valid_utf8(body))
    throw Error(ErrorKind::invalid_input, "invalid_field", "the request body contains bytes that are not valid UTF-8");
  json j = json::parse(body, nullptr, false);
  if (j.is_discarded())
    throw Error(ErrorKind::invalid_input, "malformed_json", "the request body is not valid JSON (UTF-8)");
  if (!j.is_object()) throw Error(ErrorKind::invalid_input, "malformed_json", "the request body must be a JSON object");
  return j;
}

void check_text(const std::string& field, const std::string& value) {
  for (unsigned char c : value)
    if ((c < 0x20 && c != '\t' && c != '\n' && c != '\r') || c == 0x7F)
      throw common::invalid_field(field, "'" + field + "' contains a control character");
}

JsonObjectReader::JsonObjectReader(const json& object, std::string prefix) : obj_(object), prefix_(std::move(prefix)) {}

bool JsonObjectReader::has(const std::string& name) const { return obj_.contains(name); }

const json* JsonObjectReader::get(const std::string& name) {
  seen_.insert(name);
  auto it = obj_.find(name);
  return it == obj_.end() ? nullptr : &*it;
}

std::optional<std::string> JsonObjectReader::optional_string(const std::string& name, std::size_t min_len, std::size_t max_len) {
  const json* v = get(name);
  if (!v) return std::nullopt;
  if (!v->is_string()) throw common::invalid_field(field(name), "'" + field(name) + "' must be a string");
  std::string s = v->get<std::string>();
  const std::size_t len = utf8_length(s);
  if (len < min_len || len > max_len)
    throw common::invalid_field(field(name), "'" + field(name) + "' must be " + std::to_string(min_len) + " to " +
                                                 std::to_string(max_len) + " characters long");
  check_text(field(name), s);
  return s;
}

std::string JsonObjectReader::required_string(const std::string& name, std::size_t min_len, std::size_t max_len) {
  auto s = optional_string(name, min_len, max_len);
  if (!s) throw common::missing_field(field(name));
  return *s;
}

Nullable<std::string> JsonObjectReader::nullable_string(const std::string& name, std::size_t min_len, std::size_t max_len) {
  return nullable<std::string>(name, [&] { return optional_string(name, min_len, max_len); });
}

std::optional<std::string> JsonObjectReader::optional_enum(const std::string& name, std::initializer_list<std::string_view> allowed) {
  const json* v = get(name);
  if (!v) return std::nullopt;
  if (v->is_string()) {
    const auto& s = v->get_ref<const std::string&>();
    for (auto a : allowed)
      if (s == a) return s;
  }
  throw common::invalid_field(field(name), "'" + field(name) + "' must be one of: " + list_of(allowed));
}

std::string JsonObjectReader::required_enum(const std::string& name, std::initializer_list<std::string_view> allowed) {
  auto s = optional_enum(name, allowed);
  if (!s) throw common::missing_field(field(name));
  return *s;
}

std::optional<bool> JsonObjectReader::optional_bool(const std::string& name) {
  const json* v = get(name);
  if (!v) return std::nullopt;
  if (!v->is_boolean()) throw common::invalid_field(field(name), "'" + field(name) + "' must be true or false");
  return v->get<bool>();
}

std::optional<std::int64_t> JsonObjectReader::optional_int(const std::string& name, std::int64_t min, std::int64_t max) {
  const json* v = get(name);
  if (!v) return std::nullopt;
  if (!v->is_number_integer()) throw common::invalid_field(field(name), "'" + field(name) + "' must be an integer");
  if (v->is_number_unsigned() && v->get<std::uint64_t>() > static_cast<std::uint64_t>(max))
    throw common::invalid_field(field(name), "'" + field(name) + "' is out of range");
  const auto x = v->get<std::int64_t>();
  if (x < min || x > max)
    throw common::invalid_field(field(name), "'" + field(name) + "' must be between " + std::to_string(min) + " and " +
                                                 std::to_string(max));
  return x;
}

std::int64_t JsonObjectReader::required_int(const std::string& name, std::int64_t min, std::int64_t max) {
  auto x = optional_int(name, min, max);
  if (!x) throw common::missing_field(field(name));
  return *x;
}

Nullable<std::int64_t> JsonObjectReader::nullable_int(const std::string& name, std::int64_t min, std::int64_t max) {
  return nullable<std::int64_t>(name, [&] { return optional_int(name, min, max); });
}

std::optional<std::vector<std::int64_t>> JsonObjectReader::optional_id_array(const std::string& name, std::size_t max_items) {
  const json* v = get(name);
  if (!v) return std::nullopt;
  if (!v->is_array()) throw common::invalid_field(field(name), "'" + field(name) + "' must be an array of ids");
  if (v->size() > max_items)
    throw common::invalid_field(field(name), "'" + field(name) + "' may hold at most " + std::to_string(max_items) + " ids");
  std::vector<std::int64_t> out;
  for (const auto& e : *v) {
    if (!e.is_number_integer() || e.get<std::int64_t>() < 1)
      throw common::invalid_field(field(name), "'" + field(name) + "' must be an array of positive integer ids");
    out.push_back(e.get<std::int64_t>());
  }
  return out;
}

std::optional<JsonObjectReader> JsonObjectReader::optional_object(const std::string& name) {
  const json* v = get(name);
  if (!v) return std::nullopt;
  if (!v->is_object()) throw common::invalid_field(field(name), "'" + field(name) + "' must be an object");
  return JsonObjectReader(*v, field(name) + ".");
}

void JsonObjectReader::finish() const {
  for (const auto& [key, value] : obj_.items())
    if (!seen_.contains(key))
      throw Error(ErrorKind::invalid_input, "unknown_field", "unknown field '" + field(key) + "'", field(key));
}

}  // namespace cuffwatch::server::api
