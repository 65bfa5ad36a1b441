// Routing table of the API: method + path pattern ("/api/v1/patients/{id}") → handler, with the
// route's access rule and whether it does slow blocking work (password hashing) off the I/O threads.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "http/request_context.hpp"
#include "http/types.hpp"

namespace cuffwatch::server {

using Handler = std::function<Response(RequestContext&)>;

enum class Access { open, authenticated };

struct Route {
  http::verb method;
  std::string pattern;
  std::vector<std::string> segments;   // "{id}" marks a numeric parameter, "{name}" a name ([A-Za-z0-9_-], ≤ 64)
  Handler handler;
  Access access = Access::authenticated;
  bool blocking = false;
  // Request bodies this route takes: media types (empty: application/json only) and a size limit in bytes
  // (0: server.body_limit_bytes). Model uploads take XML or bytes, and more of them.
  std::vector<std::string> media_types;
  std::uint64_t body_limit_bytes = 0;
};

struct RouteMatch {
  const Route* route = nullptr;       // null: no route
  std::vector<std::int64_t> params;   // the {id} segments, in order
  std::vector<std::string> names;     // the {name} segments, in order
  std::string allowed;                // for 405: the methods the path does support
};

class Router {
 public:
  Route& add(http::verb method, std::string pattern, Handler handler, Access access = Access::authenticated);
  RouteMatch match(http::verb method, std::string_view path) const;
  const std::vector<Route>& routes() const { return routes_; }

 private:
  std::vector<Route> routes_;
};

}  // namespace cuffwatch::server
