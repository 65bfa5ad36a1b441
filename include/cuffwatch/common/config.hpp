// The server's configuration: config/cuffwatch.json (embedded at build time) is both the defaults and the
// schema; a --config file, CUFFWATCH_* environment variables and command-line flags override it in that order.
#pragma once

#include <map>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

namespace cuffwatch::common {

struct ServerConfig {
  std::string host;
  int port = 8080;
  int threads = 0;                 // 0: one per core
  std::string web_root;            // empty: the web/ folder compiled in
  int max_connections = 1024;
  int header_limit_bytes = 16384;
  int body_limit_bytes = 1 << 20;
  int read_timeout_seconds = 30;
  int shutdown_grace_seconds = 10;
};

struct DatabaseConfig {
  std::string file;                // relative paths are inside data_dir
  int busy_timeout_ms = 5000;
  std::string synchronous;         // SQLite PRAGMA synchronous: off | normal | full | extra
};

struct AuthConfig {
  int token_ttl_seconds = 28800;
  int min_password_length = 10;
  int argon2_ops_limit = 2;
  int argon2_mem_limit_kib = 65536;
};

struct LogConfig {
  std::string level;               // debug | info | warn | error
  bool requests = true;
};

struct ModelsConfig {
  std::string builtin_dir;         // empty: the data/models folder compiled in
  int upload_limit_bytes = 8 << 20;
};

struct Config {
  ServerConfig server;
  DatabaseConfig database;
  std::string data_dir;
  AuthConfig auth;
  LogConfig log;
  bool demo_create = true;
  ModelsConfig models;
};

// Start-up cannot go on: the message names the key, the source and what is wrong.
class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct ConfigSources {
  std::string file;                                  // --config FILE, empty when not given
  std::map<std::string, std::string> environment;    // the process environment (only CUFFWATCH_* are read)
  nlohmann::json flags = nlohmann::json::object();   // overrides from flags, in the defaults' shape
};

// Environment variables that are read once at first start and are not configuration keys.
inline constexpr const char* kBootstrapVariables[] = {"CUFFWATCH_ADMIN_PASSWORD"};

const nlohmann::json& default_config_json();
Config load_config(const ConfigSources& sources);

// "server.max_connections" -> "CUFFWATCH_SERVER_MAX_CONNECTIONS"
std::string environment_name(const std::string& dotted_key);

}  // namespace cuffwatch::common
