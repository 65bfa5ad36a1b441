#include "app.hpp"

#include "cuffwatch/common/log.hpp"
#include "cuffwatch/common/time_format.hpp"
#include "cuffwatch/store/user_repository.hpp"
#include "cuffwatch/store/session_repository.hpp"
#include "handlers/handlers.hpp"
#include "map_sets/map_set_service.hpp"
#include "http/responses.hpp"
#include "http/url.hpp"

namespace cuffwatch::server {

using common::Error;
using common::ErrorKind;

namespace {

std::filesystem::path resolve_web_root(const common::Config& c) {
  return c.server.web_root.empty() ? std::filesystem::path(CUFFWATCH_WEB_ROOT) : std::filesystem::path(c.server.web_root);
}

bool is_api(std::string_view path) { return path == "/api" || path.rfind("/api/", 0) == 0; }

}  // namespace

App::App(common::Config config, std::shared_ptr<common::Clock> clock, std::filesystem::path database_path, int pool_size,
         std::filesystem::path data_dir)
    : config_(std::move(config)),
      clock_(std::move(clock)),
      data_dir_(std::move(data_dir)),
      pool_(store::DatabaseOptions{database_path.string(), config_.database.busy_timeout_ms, config_.database.synchronous},
            pool_size),
      static_files_(resolve_web_root(config_)),
      started_(clock_->monotonic_seconds()) {
  register_routes();
  register_builtin_models(*this);
  map_sets_ = std::make_unique<MapSetService>(pool_, *clock_, MapSetServiceOptions{data_dir_});
  if (const int n = map_sets_->resume()) common::log_info("map set builds resumed", {{"count", n}});
}

App::~App() { stop_background_work(); }

void App::stop_background_work() { map_sets_.reset(); }

void App::register_routes() {
  register_health_routes(router_, *this);
  register_auth_routes(router_, *this);
  register_user_routes(router_, *this);
  register_service_token_routes(router_, *this);
  register_patient_routes(router_, *this);
  register_session_routes(router_, *this);
  register_audit_routes(router_, *this);
  register_map_set_routes(router_, *this);
  register_patient_map_set_routes(router_, *this);
  register_patient_live_strain_routes(router_, *this);
  register_model_routes(router_, *this);
  register_strain_settings_routes(router_, *this);
}

auth::KdfLimits App::kdf() const {
  return {static_cast<unsigned long long>(config_.auth.argon2_ops_limit),
          static_cast<std::size_t>(config_.auth.argon2_mem_limit_kib) * 1024};
}

std::string App::now() const { return common::format_utc(clock_->now()); }

RouteMatch App::route(const Request& req) const {
  const std::string_view target = req.target();
  const auto path = target.substr(0, target.find('?'));
  if (!is_api(path)) return {};
  auto decoded = percent_decode(path);
  if (!decoded) return {};
  return router_.match(req.method(), *decoded);
}

std::uint64_t App::body_limit(const Request& req) const {
  const auto match = route(req);
  if (match.route && match.route->body_limit_bytes > 0) return match.route->body_limit_bytes;
  return static_cast<std::uint64_t>(config_.server.body_limit_bytes);
}

std::uint64_t App::max_body_limit() const {
  auto limit = static_cast<std::uint64_t>(config_.server.body_limit_bytes);
  for (const auto& r : router_.routes()) limit = std::max(limit, r.body_limit_bytes);
  return limit;
}

auth::Principal App::authenticate(const Request& req, std::string& bearer) {
  const auto header = req[http::field::authorization];
  constexpr std::string_view scheme = "Bearer ";
  if (header.empty())
    throw Error(ErrorKind::unauthorized, "unauthorized", "this endpoint needs an Authorization: Bearer token");
  if (header.size() <= scheme.size() || !std::equal(scheme.begin(), scheme.end(), header.begin(), [](char a, char b) {
        return std::tolower(static_cast<unsigned char>(a)) == std::tolower(static_cast<unsigned char>(b));
      }))
    throw Error(ErrorKind::unauthorized, "unauthorized", "the Authorization header must use the Bearer scheme");
  bearer = std::string(header.substr(scheme.size()));
  auto conn = pool_.acquire();
  store::TokenRepository tokens(*conn);
  auto token = tokens.find_by_hash(auth::token_hash(bearer));
  if (!token || token->revoked_at) throw Error(ErrorKind::unauthorized, "unauthorized", "the token is not valid or was revoked");
  if (token->expires_at && *token->expires_at <= now())
    throw Error(ErrorKind::unauthorized, "token_expired", "the token has expired; log in again");
  store::UserRepository users(*conn);
  auto user = users.find(token->user_id);
  if (!user || user->disabled) throw Error(ErrorKind::unauthorized, "unauthorized", "the account is disabled");
  auth::Principal p;
  p.token_id = token->id;
  p.token_kind = token->kind;
  p.token_role = token->role;
  p.token_expires_at = token->expires_at;
  p.permissions = auth::permissions_of(user->role) & auth::permissions_of(token->role);
  p.user = std::move(*user);
  return p;
}

Response App::handle(const Request& req, const RouteMatch& match) {
  const double t0 = clock_->monotonic_seconds();
  Response res;
  std::optional<RequestContext> ctx;
  const bool api = is_api(std::string_view(req.target()).substr(0, req.target().find('?')));
  try {
    auto target = parse_target(req.target());
    if (!target) {
      res = error_response(http::status::bad_request, "invalid_path", "the request target cannot be decoded", {}, req.version());
    } else if (!api) {
      if (req.method() != http::verb::get && req.method() != http::verb::head) {
        res = error_response(http::status::method_not_allowed, "method_not_allowed", "static files are read-only", {}, req.version());
        res.set(http::field::allow, "GET, HEAD");
      } else {
        res = static_files_.serve(req, target->path);
      }
    } else if (!match.route) {
      if (!match.allowed.empty()) {
        res = error_response(http::status::method_not_allowed, "method_not_allowed",
                             "this resource supports " + match.allowed, {}, req.version());
        res.set(http::field::allow, match.allowed);
      } else {
        res = error_response(http::status::not_found, "not_found", "no such endpoint: " + target->path, {}, req.version());
      }
    } else {
      ctx.emplace(RequestContext{req, target->path, std::move(target->query), match.params, std::nullopt, {}, match.names});
      if (!req.body().empty()) {
        // Media types compare case-insensitively; parameters (charset) and spaces around them are allowed.
        std::string type(req[http::field::content_type].substr(0, req[http::field::content_type].find(';')));
        while (!type.empty() && (type.back() == ' ' || type.back() == '\t')) type.pop_back();
        for (auto& ch : type) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
        const auto& accepted = match.route->media_types;
        if (accepted.empty() ? type != "application/json" : std::find(accepted.begin(), accepted.end(), type) == accepted.end()) {
          std::string list;
          for (const auto& t : accepted) list += (list.empty() ? "" : ", ") + t;
          throw Error(ErrorKind::unsupported_media_type, "unsupported_media_type",
                      accepted.empty() ? "request bodies must be application/json" : "this endpoint takes bodies of type " + list);
        }
      }
      if (match.route->access == Access::authenticated) ctx->principal = authenticate(req, ctx->bearer);
      res = match.route->handler(*ctx);
    }
  } catch (const Error& e) {
    res = error_response(e, req.version());
    if (e.kind() == ErrorKind::internal) common::log_error("request failed", {{"path", std::string(req.target().substr(0, req.target().find('?')))}, {"error", e.what()}});
  } catch (const std::exception& e) {
    common::log_error("request failed", {{"path", std::string(req.target().substr(0, req.target().find('?')))}, {"error", e.what()}});
    res = error_response(http::status::internal_server_error, "internal", "the server failed to handle the request", {}, req.version());
  }
  res.version(req.version());
  if (res.result() == http::status::unauthorized) res.set(http::field::www_authenticate, "Bearer realm=\"cuffwatch\"");
  add_security_headers(res, api);
  if (draining_) res.keep_alive(false);
  else res.keep_alive(req.keep_alive());
  log_request(req, res, clock_->monotonic_seconds() - t0, ctx ? &*ctx : nullptr);
  return res;
}

Response App::reject(const Request* req, http::status status, const std::string& code, const std::string& message) {
  Response res = error_response(status, code, message, {}, req ? req->version() : 11);
  add_security_headers(res, true);
  res.keep_alive(false);
  if (config_.log.requests) common::log_info("request rejected", {{"status", static_cast<int>(status)}, {"code", code}});
  return res;
}

void App::log_request(const Request& req, const Response& res, double seconds, const RequestContext* ctx) {
  if (!config_.log.requests) return;
  // The path only: query strings can hold search terms (patient names), and tokens never appear here.
  nlohmann::json f = {{"method", std::string(req.method_string())},
                      {"path", std::string(req.target().substr(0, req.target().find('?')))},
                      {"status", res.result_int()},
                      {"ms", std::round(seconds * 1e5) / 100.0},
                      {"bytes", res.body().size()}};
  if (ctx && ctx->principal) f["user_id"] = ctx->principal->user.id;
  common::log_info("request", std::move(f));
}

void audit(store::Connection& conn, const App& app, std::optional<store::Id> actor_id, const AuditEvent& e) {
  store::AuditRecord a;
  a.at = app.now();
  a.actor_id = actor_id;
  a.action = e.action;
  a.target_type = e.target_type;
  a.target_id = e.target_id;
  a.target_ref = e.target_ref;
  a.changes = e.changes.is_object() ? e.changes.dump() : "{}";
  store::AuditRepository(conn).append(a);
}

}  // namespace cuffwatch::server
