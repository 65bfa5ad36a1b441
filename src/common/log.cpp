#include "cuffwatch/common/log.hpp"

#include <cstdio>

#include "cuffwatch/common/time_format.hpp"

namespace cuffwatch::common {

LogLevel parse_log_level(std::string_view name) {
  if (name == "debug") return LogLevel::debug;
  if (name == "warn") return LogLevel::warn;
  if (name == "error") return LogLevel::error;
  return LogLevel::info;
}

Logger& Logger::instance() {
  static Logger logger;
  return logger;
}

void Logger::write(LogLevel level, std::string_view message, nlohmann::json fields) {
  if (!enabled(level)) return;
  static constexpr const char* names[] = {"debug", "info", "warn", "error"};
  nlohmann::json line = {{"ts", format_utc(std::chrono::system_clock::now())},
                         {"level", names[static_cast<int>(level)]},
                         {"msg", message}};
  if (fields.is_object()) line.update(fields);
  // Invalid UTF-8 from a client (e.g. in a path) is replaced rather than throwing.
  const std::string text = line.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
  std::lock_guard lock(mutex_);
  std::fwrite(text.data(), 1, text.size(), stderr);
}

}  // namespace cuffwatch::common
