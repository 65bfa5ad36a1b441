// Structured logging: one JSON object per line on stderr, so logs can be filtered by machines.
// Callers never pass secrets (tokens, passwords) or personal data (patient names) into a log line.
#pragma once

#include <mutex>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

namespace cuffwatch::common {

enum class LogLevel { debug = 0, info = 1, warn = 2, error = 3 };

LogLevel parse_log_level(std::string_view name);

class Logger {
 public:
  static Logger& instance();

  void set_level(LogLevel level) { level_ = level; }
  bool enabled(LogLevel level) const { return level >= level_; }

  // Writes {"ts": ..., "level": ..., "msg": ..., ...fields}.
  void write(LogLevel level, std::string_view message, nlohmann::json fields = nlohmann::json::object());

 private:
  LogLevel level_ = LogLevel::info;
  std::mutex mutex_;
};

inline void log_info(std::string_view m, nlohmann::json f = nlohmann::json::object()) { Logger::instance().write(LogLevel::info, m, std::move(f)); }
inline void log_warn(std::string_view m, nlohmann::json f = nlohmann::json::object()) { Logger::instance().write(LogLevel::warn, m, std::move(f)); }
inline void log_error(std::string_view m, nlohmann::json f = nlohmann::json::object()) { Logger::instance().write(LogLevel::error, m, std::move(f)); }

}  // namespace cuffwatch::common
