#include "http/router.hpp"

#include <cctype>
#include <charconv>

namespace cuffwatch::server {
namespace {

std::vector<std::string_view> split(std::string_view path) {
  std::vector<std::string_view> out;
  std::size_t i = 0;
  while (i < path.size()) {
    if (path[i] == '/') {
      ++i;
      continue;
    }
    const auto j = path.find('/', i);
    out.push_back(path.substr(i, j == std::string_view::npos ? std::string_view::npos : j - i));
    if (j == std::string_view::npos) break;
    i = j;
  }
  return out;
}

bool parse_id(std::string_view s, std::int64_t& out) {
  if (s.empty() || s.size() > 18 || s[0] == '0') return false;
  auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), out);
  return ec == std::errc() && end == s.data() + s.size() && out > 0;
}

bool is_name(std::string_view s) {
  if (s.empty() || s.size() > 64) return false;
  for (char c : s)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-')) return false;
  return true;
}

}  // namespace

Route& Router::add(http::verb method, std::string pattern, Handler handler, Access access) {
  Route r;
  r.method = method;
  for (auto s : split(pattern)) r.segments.emplace_back(s);
  r.pattern = std::move(pattern);
  r.handler = std::move(handler);
  r.access = access;
  routes_.push_back(std::move(r));
  return routes_.back();
}

RouteMatch Router::match(http::verb method, std::string_view path) const {
  // A trailing slash is not the same resource; keep URLs canonical.
  if (path.size() > 1 && path.back() == '/') return {};
  const auto parts = split(path);
  RouteMatch result;
  for (const auto& r : routes_) {
    if (r.segments.size() != parts.size()) continue;
    std::vector<std::int64_t> params;
    std::vector<std::string> names;
    bool ok = true;
    for (std::size_t i = 0; i < parts.size() && ok; ++i) {
      if (r.segments[i] == "{id}") {
        std::int64_t v;
        ok = parse_id(parts[i], v);
        if (ok) params.push_back(v);
      } else if (r.segments[i] == "{name}") {
        ok = is_name(parts[i]);
        if (ok) names.emplace_back(parts[i]);
      } else {
        ok = r.segments[i] == parts[i];
      }
    }
    if (!ok) continue;
    if (r.method == method) {
      result.route = &r;
      result.params = std::move(params);
      result.names = std::move(names);
      return result;
    }
    const std::string name(http::to_string(r.method));
    if (result.allowed.find(name) == std::string::npos) result.allowed += (result.allowed.empty() ? "" : ", ") + name;
  }
  return result;
}

}  // namespace cuffwatch::server
