// Strict reading of JSON request bodies: every field checked for presence, type, length and value,
// unknown fields refused, and each failure named by its field — the API's first line of defence.
#pragma once

#include <cstdint>
#include <initializer_list>
#include <optional>
#include <set>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

namespace cuffwatch::server::api {

// A field that may be absent (not touched), null (cleared) or a value.
template <class T>
struct Nullable {
  bool present = false;
  std::optional<T> value;
};

class JsonObjectReader {
 public:
  // `prefix` names nested objects in error fields ("diagnosis." ...).
  JsonObjectReader(const nlohmann::json& object, std::string prefix = {});

  bool has(const std::string& name) const;

  std::string required_string(const std::string& name, std::size_t min_len, std::size_t max_len);
  std::optional<std::string> optional_string(const std::string& name, std::size_t min_len, std::size_t max_len);
  Nullable<std::string> nullable_string(const std::string& name, std::size_t min_len, std::size_t max_len);

  std::string required_enum(const std::string& name, std::initializer_list<std::string_view> allowed);
  std::optional<std::string> optional_enum(const std::string& name, std::initializer_list<std::string_view> allowed);

  std::optional<bool> optional_bool(const std::string& name);
  std::optional<std::int64_t> optional_int(const std::string& name, std::int64_t min, std::int64_t max);
  std::int64_t required_int(const std::string& name, std::int64_t min, std::int64_t max);
  Nullable<std::int64_t> nullable_int(const std::string& name, std::int64_t min, std::int64_t max);
  std::optional<std::vector<std::int64_t>> optional_id_array(const std::string& name, std::size_t max_items);

  // A nested object (absent → nullopt).
  std::optional<JsonObjectReader> optional_object(const std::string& name);

  // Throws unknown_field for the first key that no accessor asked for.
  void finish() const;

  std::string field(const std::string& name) const { return prefix_ + name; }

 private:
  const nlohmann::json* get(const std::string& name);
  // Absent → not present; null → present and cleared; otherwise whatever `read` makes of the value.
  template <class T, class Read>
  Nullable<T> nullable(const std::string& name, Read&& read) {
    auto it = obj_.find(name);
    if (it == obj_.end() || it->is_null()) {
      seen_.insert(name);
      return {it != obj_.end(), std::nullopt};
    }
    return {true, read()};
  }
  const nlohmann::json& obj_;
  std::string prefix_;
  std::set<std::string> seen_;
};

// Strict UTF-8: no overlong forms, no surrogates, nothing past U+10FFFF.
bool valid_utf8(std::string_view s);

// Parses the body as a JSON object: malformed_json / invalid_field on failure.
nlohmann::json parse_object(std::string_view body);

// Validates free text: no NUL or other C0 control characters except tab, newline and carriage return.
void check_text(const std::string& field, const std::string& value);

}  // namespace cuffwatch::server::api
