#include "http/request_context.hpp"

#include <charconv>
#include <cmath>

#include "api/cursor.hpp"
#include "cuffwatch/common/error.hpp"
#include "cuffwatch/common/time_format.hpp"

namespace cuffwatch::server {

using common::Error;
using common::ErrorKind;

Error invalid_query(const std::string& name, const std::string& message) {
  return Error(ErrorKind::invalid_input, "invalid_query", message, name);
}

void RequestContext::allow_query(std::initializer_list<const char*> allowed) const {
  for (const auto& [key, value] : query) {
    bool ok = false;
    for (const char* a : allowed) ok = ok || key == a;
    if (!ok) throw invalid_query(key, "unknown query parameter '" + key + "'");
    if (query.count(key) > 1) throw invalid_query(key, "query parameter '" + key + "' given more than once");
  }
}

std::optional<std::string> RequestContext::query_string(const std::string& name, std::size_t max_length) const {
  auto it = query.find(name);
  if (it == query.end()) return std::nullopt;
  if (it->second.size() > max_length) throw invalid_query(name, "query parameter '" + name + "' is too long");
  return it->second;
}

std::optional<store::Keyset> RequestContext::query_cursor(const std::string& sort) const {
  auto it = query.find("cursor");
  if (it == query.end()) return std::nullopt;
  return api::decode_cursor(it->second, sort);
}

std::optional<std::int64_t> RequestContext::query_int(const std::string& name, std::int64_t min, std::int64_t max) const {
  auto s = query_string(name);
  if (!s) return std::nullopt;
  std::int64_t v = 0;
  auto [end, ec] = std::from_chars(s->data(), s->data() + s->size(), v);
  if (ec != std::errc() || end != s->data() + s->size() || s->empty() || v < min || v > max)
    throw invalid_query(name, "'" + name + "' must be an integer from " + std::to_string(min) + " to " + std::to_string(max));
  return v;
}

std::optional<double> RequestContext::query_double(const std::string& name, double min, double max) const {
  auto s = query_string(name, 40);
  if (!s) return std::nullopt;
  double v = 0;
  auto [end, ec] = std::from_chars(s->data(), s->data() + s->size(), v);
  auto shortest = [](double x) {
    char buf[32];
    auto r = std::to_chars(buf, buf + sizeof buf, x);
    return std::string(buf, r.ptr);
  };
  if (s->empty() || ec != std::errc() || end != s->data() + s->size() || !std::isfinite(v) || v < min || v > max)
    throw invalid_query(name, "'" + name + "' must be a number from " + shortest(min) + " to " + shortest(max));
  return v;
}

std::optional<bool> RequestContext::query_bool(const std::string& name) const {
  auto s = query_string(name);
  if (!s) return std::nullopt;
  if (*s == "true") return true;
  if (*s == "false") return false;
  throw invalid_query(name, "'" + name + "' must be true or false");
}

std::optional<std::string> RequestContext::query_time(const std::string& name) const {
  auto s = query_string(name);
  if (!s) return std::nullopt;
  auto t = common::parse_utc(*s);
  if (!t) throw invalid_query(name, "'" + name + "' must be an ISO-8601 time with a zone, e.g. 2026-12-13T09:00:00Z");
  return common::format_utc(*t);
}

int RequestContext::query_limit() const { return static_cast<int>(query_int("limit", 1, 200).value_or(50)); }

}  // namespace cuffwatch::server
