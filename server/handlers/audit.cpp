// GET /api/v1/audit (admins): who did what to which record, newest first.
#include "api/cursor.hpp"
#include "api/representations.hpp"
#include "cuffwatch/store/session_repository.hpp"
#include "handlers/common.hpp"
#include "handlers/handlers.hpp"
#include "http/responses.hpp"

namespace cuffwatch::server {

void register_audit_routes(Router& r, App& app) {
  r.add(http::verb::get, "/api/v1/audit", [&app](RequestContext& ctx) {
    require(ctx, auth::kAuditRead);
    ctx.allow_query({"actor_id", "target_type", "target_id", "action", "from", "to", "limit", "cursor"});
    store::AuditRepository::Filter f;
    f.actor_id = ctx.query_int("actor_id", 1, INT64_MAX);
    f.target_id = ctx.query_int("target_id", 1, INT64_MAX);
    f.target_type = ctx.query_string("target_type");
    f.action = ctx.query_string("action");
    f.from = ctx.query_time("from");
    f.to = ctx.query_time("to");
    std::optional<store::Keyset> after;
    after = ctx.query_cursor("audit");
    auto conn = app.pool().acquire();
    auto page = store::AuditRepository(*conn).list(f, after, ctx.query_limit());
    return api::page_response(page.items, [](api::JsonWriter& w, const store::AuditRecord& a) { api::write(w, a); }, api::next_cursor(page.next, "audit"));
  });
}

}  // namespace cuffwatch::server
