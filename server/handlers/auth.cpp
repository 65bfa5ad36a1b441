// Login, logout, the current principal, and changing one's own password.
#include "api/json_body.hpp"
#include "api/representations.hpp"
#include "cuffwatch/common/time_format.hpp"
#include "cuffwatch/store/user_repository.hpp"
#include "handlers/common.hpp"
#include "handlers/handlers.hpp"
#include "http/responses.hpp"

namespace cuffwatch::server {

using common::Error;
using common::ErrorKind;

namespace {

// Verifying against this when the username is unknown keeps the answer time the same for both cases.
const std::string& dummy_hash(const App& app) {
  static const std::string h = auth::hash_password("not-a-real-password", app.kdf());
  return h;
}

Response login(App& app, RequestContext& ctx) {
  ctx.allow_query({});
  auto body = api::parse_object(ctx.request.body());
  api::JsonObjectReader in(body);
  const std::string username = in.required_string("username", 1, 64);
  const std::string password = in.required_string("password", 1, 1024);
  in.finish();

  std::optional<store::UserRecord> user;
  {
    auto conn = app.pool().acquire();
    user = store::UserRepository(*conn).find_by_username(username);
  }
  // The slow hash runs without holding a database connection.
  const bool ok = auth::verify_password(user ? user->password_hash : dummy_hash(app), password) && user.has_value();

  auto conn = app.pool().acquire();
  store::Transaction tx(*conn);
  if (!ok) {
    audit(*conn, app, user ? std::optional(user->id) : std::nullopt,
          {"auth.login_failed", "user", user ? std::optional(user->id) : std::nullopt, user ? user->username : "", {}});
    tx.commit();
    throw Error(ErrorKind::unauthorized, "invalid_credentials", "wrong username or password");
  }
  if (user->disabled) {
    audit(*conn, app, user->id, {"auth.login_failed", "user", user->id, user->username, {{"reason", {{"to", "account_disabled"}}}}});
    tx.commit();
    throw Error(ErrorKind::forbidden, "account_disabled", "this account is disabled; ask an administrator");
  }
  const std::string token = auth::new_token("cw_");
  store::TokenRecord t;
  t.token_hash = auth::token_hash(token);
  t.kind = "session";
  t.user_id = user->id;
  t.role = user->role;
  t.created_at = app.now();
  t.expires_at = common::format_utc(app.clock().now() + std::chrono::seconds(app.config().auth.token_ttl_seconds));
  store::TokenRepository(*conn).insert(t);
  audit(*conn, app, user->id, {"auth.login", "user", user->id, user->username, {}});
  tx.commit();
  std::string out;
  api::JsonWriter w(out);
  w.begin_object().field("token", token).field("token_type", "Bearer").field("expires_at", *t.expires_at).key("user");
  api::write(w, *user);
  w.end_object();
  return api::raw_json_response(http::status::ok, std::move(out));
}

Response logout(App& app, RequestContext& ctx) {
  ctx.allow_query({});
  if (!ctx.request.body().empty()) api::JsonObjectReader(api::parse_object(ctx.request.body())).finish();
  auto conn = app.pool().acquire();
  store::Transaction tx(*conn);
  store::TokenRepository(*conn).revoke(ctx.who().token_id, app.now());
  audit(*conn, app, ctx.who().user.id, {"auth.logout", "user", ctx.who().user.id, ctx.who().user.username, {}});
  tx.commit();
  return no_content();
}

Response me(App&, RequestContext& ctx) {
  ctx.allow_query({});
  std::string out;
  api::JsonWriter w(out);
  api::write(w, ctx.who().user);
  out.pop_back();  // reopen the user object to add the token's description
  out += ',';
  out += "\"token\":";
  api::JsonWriter token_writer(out);
  token_writer.begin_object()
      .field("kind", ctx.who().token_kind)
      .field("role", ctx.who().token_role)
      .field("expires_at", ctx.who().token_expires_at)
      .end_object();
  out += '}';
  return api::raw_json_response(http::status::ok, std::move(out));
}

Response change_password(App& app, RequestContext& ctx) {
  ctx.allow_query({});
  require(ctx, auth::kSelf);
  auto body = api::parse_object(ctx.request.body());
  api::JsonObjectReader in(body);
  const std::string current = in.required_string("current_password", 1, 1024);
  const std::string next = in.required_string("new_password", 0, 1024);
  in.finish();
  check_password(app, "new_password", next);
  if (!auth::verify_password(ctx.who().user.password_hash, current))
    throw Error(ErrorKind::unauthorized, "invalid_credentials", "the current password is wrong", "current_password");
  store::UserRecord u = ctx.who().user;
  u.password_hash = auth::hash_password(next, app.kdf());
  u.updated_at = app.now();
  auto conn = app.pool().acquire();
  store::Transaction tx(*conn);
  store::UserRepository(*conn).update(u);
  // Other logins of this user end: whoever knew the old password is out.
  store::TokenRepository(*conn).revoke_all_for_user(u.id, app.now(), "session", ctx.who().token_id);
  audit(*conn, app, u.id, {"user.password_change", "user", u.id, u.username, {{"password", {{"changed", true}}}}});
  tx.commit();
  return no_content();
}

}  // namespace

void register_auth_routes(Router& r, App& app) {
  r.add(http::verb::post, "/api/v1/auth/login", [&app](RequestContext& c) { return login(app, c); }, Access::open).blocking = true;
  r.add(http::verb::post, "/api/v1/auth/logout", [&app](RequestContext& c) { return logout(app, c); });
  r.add(http::verb::get, "/api/v1/auth/me", [&app](RequestContext& c) { return me(app, c); });
  r.add(http::verb::post, "/api/v1/auth/password", [&app](RequestContext& c) { return change_password(app, c); }).blocking = true;
}

}  // namespace cuffwatch::server
