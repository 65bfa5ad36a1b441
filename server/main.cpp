// cuffwatch server entry point: flags, configuration, database and migrations, first-start bootstrap,
// then the HTTP server until SIGINT/SIGTERM.
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <thread>

#include "cuffwatch/common/allocator_tuning.hpp"
#include "app.hpp"
#include "auth/secrets.hpp"
#include "bootstrap.hpp"
#include "cuffwatch/build_info.hpp"
#include "cuffwatch/common/log.hpp"
#include "cuffwatch/store/migrations.hpp"
#include "http/http_server.hpp"

extern char** environ;

namespace {

using namespace cuffwatch;

constexpr const char* kUsage = R"(usage: cuffwatch [--host H] [--port P] [--data-dir DIR] [--config FILE] [--no-demo]

  --host H        address to listen on (default 127.0.0.1)
  --port P        port to listen on; 0 picks a free one (default 8080)
  --data-dir DIR  where the database and first-start files live (default var)
  --config FILE   a JSON file overriding config/cuffwatch.json (see docs/configuration.md)
  --no-demo       do not create the demo clinician and patient on first start
  --version       print the version and the processors it is built for
On start the server prints one line "listening on http://H:P".
)";

[[noreturn]] void usage_error(const std::string& message) {
  std::fprintf(stderr, "cuffwatch: %s\n%s", message.c_str(), kUsage);
  std::exit(2);
}

}  // namespace

int main(int argc, char** argv) {
  common::tune_allocator();   // before any thread: the fit phase runs in this process
  common::ConfigSources sources;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) usage_error(arg + " needs a value");
      return argv[++i];
    };
    if (arg == "--help" || arg == "-h") {
      std::fputs(kUsage, stdout);
      return 0;
    } else if (arg == "--version") {
      std::printf(*kInstructionSet ? "cuffwatch %s (built for %s)\n" : "cuffwatch %s\n", kVersion, kInstructionSet);
      return 0;
    } else if (arg == "--host") {
      sources.flags["server"]["host"] = value();
    } else if (arg == "--port") {
      const std::string v = value();
      char* end = nullptr;
      const long port = std::strtol(v.c_str(), &end, 10);
      if (v.empty() || *end != '\0' || port < 0 || port > 65535) usage_error("--port must be a number from 0 to 65535");
      sources.flags["server"]["port"] = port;
    } else if (arg == "--data-dir") {
      sources.flags["data_dir"] = value();
    } else if (arg == "--config") {
      sources.file = value();
    } else if (arg == "--no-demo") {
      sources.flags["demo"]["create"] = false;
    } else {
      usage_error("unknown option " + arg);
    }
  }
  for (char** e = environ; *e; ++e) {
    const char* eq = std::strchr(*e, '=');
    if (eq) sources.environment.emplace(std::string(*e, static_cast<std::size_t>(eq - *e)), std::string(eq + 1));
  }

  common::Config config;
  try {
    config = common::load_config(sources);
  } catch (const common::ConfigError& e) {
    std::fprintf(stderr, "cuffwatch: configuration error: %s\n", e.what());
    return 2;
  }
  common::Logger::instance().set_level(common::parse_log_level(config.log.level));

  try {
    server::auth::init_crypto();
    // Everything the server creates (database, WAL, first-start secrets) is readable by its own user only.
    ::umask(0077);
    const std::filesystem::path data_dir = std::filesystem::absolute(config.data_dir);
    std::filesystem::create_directories(data_dir);
    ::chmod(data_dir.c_str(), 0700);
    const std::filesystem::path db_path =
        std::filesystem::path(config.database.file).is_absolute() ? std::filesystem::path(config.database.file) : data_dir / config.database.file;

    std::optional<std::string> admin_password;
    if (const char* p = std::getenv("CUFFWATCH_ADMIN_PASSWORD")) admin_password = p;
    {
      store::Connection conn(store::DatabaseOptions{db_path.string(), config.database.busy_timeout_ms, config.database.synchronous});
      const auto report = store::apply_migrations(conn);
      for (const auto& name : report.applied) common::log_info("migration applied", {{"name", name}});
      const auto boot = server::bootstrap(conn, config, data_dir, admin_password);
      if (boot.created_admin) {
        if (boot.admin_password_file)
          std::printf("created account 'admin'; its password is in %s\n", boot.admin_password_file->c_str());
        else
          std::printf("created account 'admin' with the password from CUFFWATCH_ADMIN_PASSWORD\n");
        if (boot.demo_password_file)
          std::printf("created demo clinic: account 'demo-clinician' (password in %s), patient DEMO-001\n",
                      boot.demo_password_file->c_str());
      }
    }

    const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
    const int io_threads = config.server.threads > 0 ? config.server.threads : static_cast<int>(cores);
    const int blocking_threads = static_cast<int>(std::max(2u, cores));
    server::App app(config, std::make_shared<common::SystemClock>(), db_path, io_threads + blocking_threads + 1, data_dir);
    server::HttpServer http(app, io_threads, blocking_threads);
    const auto port = http.listen(config.server.host, static_cast<unsigned short>(config.server.port));
    std::printf("listening on http://%s:%u\n", config.server.host.c_str(), static_cast<unsigned>(port));
    std::fflush(stdout);
    common::log_info("started", {{"version", kVersion}, {"port", port}, {"threads", io_threads}, {"database", db_path.string()}});
    http.run();
    app.stop_background_work();
    app.close_database();
    common::log_info("stopped");
  } catch (const std::exception& e) {
    std::fprintf(stderr, "cuffwatch: %s\n", e.what());
    return 1;
  }
  return 0;
}
