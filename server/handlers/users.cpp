// Accounts (admin): create, list, read, update role/name/disabled, reset password; and the clinician
// picker list that patient forms use.
#include "api/cursor.hpp"
#include "api/json_body.hpp"
#include "api/representations.hpp"
#include "cuffwatch/store/user_repository.hpp"
#include "handlers/common.hpp"
#include "handlers/handlers.hpp"
#include "http/responses.hpp"

namespace cuffwatch::server {

namespace {

const std::initializer_list<std::string_view> kRoles = {"admin", "clinician", "teleoperator", "device"};

store::UserRecord load_user(store::Connection& c, store::Id id) {
  auto u = store::UserRepository(c).find(id);
  if (!u) throw common::not_found("user " + std::to_string(id));
  return *u;
}

Response list_users(App& app, RequestContext& ctx) {
  require(ctx, auth::kUsersAdmin);
  ctx.allow_query({"role", "disabled", "limit", "cursor"});
  store::UserRepository::Filter f;
  f.role = ctx.query_string("role");
  if (f.role && !auth::is_role(*f.role))
    throw common::Error(common::ErrorKind::invalid_input, "invalid_query", "'role' must be admin, clinician, teleoperator or device", "role");
  f.disabled = ctx.query_bool("disabled");
  std::optional<store::Keyset> after;
  after = ctx.query_cursor("users");
  auto conn = app.pool().acquire();
  auto page = store::UserRepository(*conn).list(f, after, ctx.query_limit());
  return api::page_response(page.items, [](api::JsonWriter& w, const store::UserRecord& u) { api::write(w, u); }, api::next_cursor(page.next, "users"));
}

Response create_user(App& app, RequestContext& ctx) {
  require(ctx, auth::kUsersAdmin);
  ctx.allow_query({});
  auto body = api::parse_object(ctx.request.body());
  api::JsonObjectReader in(body);
  store::UserRecord u;
  u.username = in.required_string("username", 1, 64);
  const std::string password = in.required_string("password", 0, 1024);
  u.role = in.required_enum("role", kRoles);
  u.display_name = in.optional_string("display_name", 0, 200).value_or("");
  in.finish();
  check_username("username", u.username);
  check_password(app, "password", password);
  u.password_hash = auth::hash_password(password, app.kdf());
  u.created_at = u.updated_at = app.now();
  auto conn = app.pool().acquire();
  store::Transaction tx(*conn);
  u.id = store::UserRepository(*conn).insert(u);
  audit(*conn, app, ctx.who().user.id,
        {"user.create", "user", u.id, u.username, {{"role", {{"to", u.role}}}, {"display_name", {{"to", u.display_name}}}}});
  tx.commit();
  return api::record_response(http::status::created, u);
}

Response get_user(App& app, RequestContext& ctx) {
  require(ctx, auth::kUsersAdmin);
  ctx.allow_query({});
  auto conn = app.pool().acquire();
  return api::record_response(http::status::ok, load_user(*conn, ctx.param(0)));
}

Response update_user(App& app, RequestContext& ctx) {
  require(ctx, auth::kUsersAdmin);
  ctx.allow_query({});
  auto body = api::parse_object(ctx.request.body());
  api::JsonObjectReader in(body);
  auto display_name = in.optional_string("display_name", 0, 200);
  auto role = in.optional_enum("role", kRoles);
  auto disabled = in.optional_bool("disabled");
  in.finish();
  auto conn = app.pool().acquire();
  store::Transaction tx(*conn);
  store::UserRecord u = load_user(*conn, ctx.param(0));
  const bool self = u.id == ctx.who().user.id;
  if (self && ((role && *role != u.role) || (disabled && *disabled)))
    throw common::conflict("an administrator cannot disable or change the role of their own account");
  nlohmann::json changes = nlohmann::json::object();
  if (display_name && *display_name != u.display_name) changes["display_name"] = {{"from", u.display_name}, {"to", *display_name}}, u.display_name = *display_name;
  if (role && *role != u.role) changes["role"] = {{"from", u.role}, {"to", *role}}, u.role = *role;
  if (disabled && *disabled != u.disabled) changes["disabled"] = {{"from", u.disabled}, {"to", *disabled}}, u.disabled = *disabled;
  if (!changes.empty()) {
    u.updated_at = app.now();
    store::UserRepository(*conn).update(u);
    // A disabled account, or one whose role changed, must log in again.
    if (changes.contains("disabled") || changes.contains("role")) store::TokenRepository(*conn).revoke_all_for_user(u.id, app.now());
    audit(*conn, app, ctx.who().user.id, {"user.update", "user", u.id, u.username, changes});
  }
  tx.commit();
  return api::record_response(http::status::ok, u);
}

Response reset_password(App& app, RequestContext& ctx) {
  require(ctx, auth::kUsersAdmin);
  ctx.allow_query({});
  auto body = api::parse_object(ctx.request.body());
  api::JsonObjectReader in(body);
  const std::string password = in.required_string("new_password", 0, 1024);
  in.finish();
  check_password(app, "new_password", password);
  {
    auto conn = app.pool().acquire();
    load_user(*conn, ctx.param(0));  // 404 before the slow hash
  }
  const std::string hash = auth::hash_password(password, app.kdf());
  auto conn = app.pool().acquire();
  store::Transaction tx(*conn);
  store::UserRecord u = load_user(*conn, ctx.param(0));
  u.password_hash = hash;
  u.updated_at = app.now();
  store::UserRepository(*conn).update(u);
  store::TokenRepository(*conn).revoke_all_for_user(u.id, app.now());  // service tokens too
  audit(*conn, app, ctx.who().user.id, {"user.password_reset", "user", u.id, u.username, {{"password", {{"changed", true}}}}});
  tx.commit();
  return no_content();
}

// Active accounts of one role, for the pickers of the patient and session forms.
Response list_staff(App& app, RequestContext& ctx, const char* role) {
  require(ctx, auth::kCliniciansList);
  ctx.allow_query({});
  auto conn = app.pool().acquire();
  store::UserRepository users(*conn);
  nlohmann::json items = nlohmann::json::array();
  std::optional<store::Keyset> after;
  do {
    auto page = users.list({role, false}, after, 200);
    for (const auto& u : page.items) items.push_back({{"id", u.id}, {"username", u.username}, {"display_name", u.display_name}});
    after = page.next;
  } while (after);
  return json_response(http::status::ok, {{"items", items}});
}

}  // namespace

void register_user_routes(Router& r, App& app) {
  r.add(http::verb::get, "/api/v1/users", [&app](RequestContext& c) { return list_users(app, c); });
  r.add(http::verb::post, "/api/v1/users", [&app](RequestContext& c) { return create_user(app, c); }).blocking = true;
  r.add(http::verb::get, "/api/v1/users/{id}", [&app](RequestContext& c) { return get_user(app, c); });
  r.add(http::verb::patch, "/api/v1/users/{id}", [&app](RequestContext& c) { return update_user(app, c); });
  r.add(http::verb::post, "/api/v1/users/{id}/password", [&app](RequestContext& c) { return reset_password(app, c); }).blocking = true;
  r.add(http::verb::get, "/api/v1/clinicians", [&app](RequestContext& c) { return list_staff(app, c, "clinician"); });
  r.add(http::verb::get, "/api/v1/teleoperators", [&app](RequestContext& c) { return list_staff(app, c, "teleoperator"); });
}

}  // namespace cuffwatch::server
