// The application behind the HTTP listener: configuration, clock, database pool and routing table;
// turns one request into one response (authentication, handler, error mapping, headers, request log).
#pragma once

#include <atomic>
#include <filesystem>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "auth/principal.hpp"
#include "auth/secrets.hpp"
#include "cuffwatch/common/clock.hpp"
#include "cuffwatch/common/config.hpp"
#include "cuffwatch/store/database.hpp"
#include "http/router.hpp"
#include "http/static_files.hpp"
#include "http/types.hpp"

namespace cuffwatch::server {

class MapSetService;

class App {
 public:
  // data_dir: where the server keeps its files (uploaded models, the map-set cache); database_path may lie elsewhere.
  App(common::Config config, std::shared_ptr<common::Clock> clock, std::filesystem::path database_path, int pool_size,
      std::filesystem::path data_dir);
  ~App();

  // Routing decision for a request (the connection uses it to choose the thread that runs the handler).
  RouteMatch route(const Request& req) const;
  // The largest body this request's route takes (server.body_limit_bytes unless the route says otherwise).
  std::uint64_t body_limit(const Request& req) const;
  std::uint64_t max_body_limit() const;   // over every route
  // Full handling: never throws; every failure becomes a JSON error response.
  Response handle(const Request& req, const RouteMatch& match);
  // A response for a request the connection rejected before routing (too large, malformed, shutting down).
  Response reject(const Request* req, http::status status, const std::string& code, const std::string& message);

  const common::Config& config() const { return config_; }
  common::Clock& clock() const { return *clock_; }
  store::ConnectionPool& pool() { return pool_; }
  auth::KdfLimits kdf() const;
  std::string now() const;                       // ISO-8601 UTC
  double uptime_seconds() const { return clock_->monotonic_seconds() - started_; }
  void set_draining() { draining_ = true; }
  bool draining() const { return draining_; }
  void close_database() { pool_.close(); }
  const std::filesystem::path& data_dir() const { return data_dir_; }
  MapSetService& map_sets() { return *map_sets_; }
  // Before close_database(): stops the map builds (their sets resume on the next start).
  void stop_background_work();

 private:
  void register_routes();
  auth::Principal authenticate(const Request& req, std::string& bearer);
  void log_request(const Request& req, const Response& res, double seconds, const RequestContext* ctx);

  common::Config config_;
  std::shared_ptr<common::Clock> clock_;
  std::filesystem::path data_dir_;
  store::ConnectionPool pool_;
  Router router_;
  StaticFiles static_files_;
  double started_;
  std::atomic<bool> draining_{false};
  std::unique_ptr<MapSetService> map_sets_;
};

// Writes an audit row inside the caller's transaction.
struct AuditEvent {
  std::string action, target_type;
  std::optional<store::Id> target_id;
  std::string target_ref;
  nlohmann::json changes = nlohmann::json::object();
};
void audit(store::Connection& conn, const App& app, std::optional<store::Id> actor_id, const AuditEvent& e);

}  // namespace cuffwatch::server
