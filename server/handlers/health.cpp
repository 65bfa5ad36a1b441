// GET /api/v1/health: liveness and database status, for load balancers, Docker and people.
#include "app.hpp"
#include "cuffwatch/build_info.hpp"
#include "cuffwatch/store/migrations.hpp"
#include "handlers/handlers.hpp"
#include "http/responses.hpp"

namespace cuffwatch::server {

void register_health_routes(Router& r, App& app) {
  r.add(http::verb::get, "/api/v1/health", [&app](RequestContext& ctx) {
    ctx.allow_query({});
    nlohmann::json db;
    bool ok = true;
    try {
      auto conn = app.pool().acquire();
      db = {{"status", "ok"}, {"schema_version", store::current_schema_version(*conn)}};
    } catch (const std::exception& e) {
      ok = false;
      db = {{"status", "error"}, {"message", e.what()}};
    }
    const bool up = ok && !app.draining();
    return json_response(up ? http::status::ok : http::status::service_unavailable,
                         {{"status", up ? "ok" : (app.draining() ? "shutting_down" : "degraded")},
                          {"version", kVersion},
                          {"uptime_seconds", std::round(app.uptime_seconds() * 10) / 10},
                          {"database", db}});
  }, Access::open);
}

}  // namespace cuffwatch::server
