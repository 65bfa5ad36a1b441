// Long-lived tokens for integrators: named, scoped to a role, revocable, the secret shown once.
#include "api/cursor.hpp"
#include "api/json_body.hpp"
#include "api/representations.hpp"
#include "cuffwatch/common/time_format.hpp"
#include "cuffwatch/store/user_repository.hpp"
#include "handlers/common.hpp"
#include "handlers/handlers.hpp"
#include "http/responses.hpp"

namespace cuffwatch::server {

namespace {

Response create_token(App& app, RequestContext& ctx) {
  require(ctx, auth::kSelf);
  ctx.allow_query({});
  auto body = api::parse_object(ctx.request.body());
  api::JsonObjectReader in(body);
  store::TokenRecord t;
  t.name = in.required_string("name", 1, 100);
  t.role = in.required_enum("role", {"admin", "clinician", "teleoperator", "device"});
  auto expires = in.nullable_string("expires_at", 1, 64);
  auto user_id = in.optional_int("user_id", 1, INT64_MAX);
  in.finish();
  if (expires.value) {
    auto at = common::parse_utc(*expires.value);
    if (!at) throw common::invalid_field("expires_at", "'expires_at' must be an ISO-8601 time with a zone");
    if (*at <= app.clock().now()) throw common::invalid_field("expires_at", "'expires_at' must be in the future");
    t.expires_at = common::format_utc(*at);
  }
  t.user_id = user_id.value_or(ctx.who().user.id);
  if (t.user_id != ctx.who().user.id) require(ctx, auth::kUsersAdmin);
  auto conn = app.pool().acquire();
  store::Transaction tx(*conn);
  auto owner = store::UserRepository(*conn).find(t.user_id);
  if (!owner) throw common::invalid_field("user_id", "no user with id " + std::to_string(t.user_id));
  // A token only narrows its account's rights; asking for more is refused rather than silently cut.
  if ((auth::permissions_of(t.role) & ~auth::permissions_of(owner->role)) != 0)
    throw common::invalid_field("role", "a token for a " + owner->role + " account cannot have the role " + t.role);
  const std::string secret = auth::new_token("cws_");
  t.token_hash = auth::token_hash(secret);
  t.kind = "service";
  t.created_at = app.now();
  t.id = store::TokenRepository(*conn).insert(t);
  audit(*conn, app, ctx.who().user.id,
        {"service_token.create", "token", t.id, t.name, {{"role", {{"to", t.role}}}, {"user_id", {{"to", t.user_id}}}}});
  tx.commit();
  // The one response that carries the secret: the token object with "token" added.
  std::string out;
  api::JsonWriter w(out);
  api::write_service_token(w, t);
  out.pop_back();
  out += ",\"token\":";
  api::JsonWriter(out).value(secret);
  out += '}';
  return api::raw_json_response(http::status::created, std::move(out));
}

Response list_tokens(App& app, RequestContext& ctx) {
  require(ctx, auth::kSelf);
  ctx.allow_query({"limit", "cursor"});
  std::optional<store::Keyset> after;
  after = ctx.query_cursor("service-tokens");
  auto conn = app.pool().acquire();
  const bool all = ctx.who().can(auth::kUsersAdmin);
  auto page = store::TokenRepository(*conn).list_service(all ? std::nullopt : std::optional(ctx.who().user.id), after,
                                                         ctx.query_limit());
  return api::page_response(page.items, api::write_service_token, api::next_cursor(page.next, "service-tokens"));
}

Response revoke_token(App& app, RequestContext& ctx) {
  require(ctx, auth::kSelf);
  ctx.allow_query({});
  auto conn = app.pool().acquire();
  store::Transaction tx(*conn);
  store::TokenRepository tokens(*conn);
  auto t = tokens.find(ctx.param(0));
  if (!t || t->kind != "service") throw common::not_found("service token " + std::to_string(ctx.param(0)));
  if (t->user_id != ctx.who().user.id && !ctx.who().can(auth::kUsersAdmin)) throw common::forbidden("not your token");
  if (!t->revoked_at) {
    tokens.revoke(t->id, app.now());
    audit(*conn, app, ctx.who().user.id, {"service_token.revoke", "token", t->id, t->name, {}});
  }
  tx.commit();
  return no_content();
}

}  // namespace

void register_service_token_routes(Router& r, App& app) {
  r.add(http::verb::post, "/api/v1/service-tokens", [&app](RequestContext& c) { return create_token(app, c); });
  r.add(http::verb::get, "/api/v1/service-tokens", [&app](RequestContext& c) { return list_tokens(app, c); });
  r.add(http::verb::delete_, "/api/v1/service-tokens/{id}", [&app](RequestContext& c) { return revoke_token(app, c); });
}

}  // namespace cuffwatch::server
