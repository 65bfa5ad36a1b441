#include "cuffwatch/store/migrations.hpp"

#include "cuffwatch/common/clock.hpp"
#include "cuffwatch/common/time_format.hpp"

namespace cuffwatch::store {

int current_schema_version(Connection& conn) {
  auto exists = conn.prepare("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'schema_migrations'");
  if (!exists->step()) return 0;
  auto q = conn.prepare("SELECT COALESCE(MAX(version), 0) FROM schema_migrations");
  q->step();
  return static_cast<int>(q->int64(0));
}

MigrationReport apply_migrations(Connection& conn, const std::vector<Migration>& migrations) {
  conn.exec_script(
      "CREATE TABLE IF NOT EXISTS schema_migrations ("
      " version INTEGER PRIMARY KEY, name TEXT NOT NULL, applied_at TEXT NOT NULL)");
  MigrationReport report;
  report.schema_version = current_schema_version(conn);
  const int known = migrations.empty() ? 0 : migrations.back().version;
  if (report.schema_version > known)
    throw common::Error(common::ErrorKind::internal, "schema_too_new",
                        "the database has schema version " + std::to_string(report.schema_version) +
                            ", newer than this build of cuffwatch knows (" + std::to_string(known) +
                            "); refusing to start — use a newer cuffwatch");
  for (const auto& m : migrations) {
    if (m.version <= report.schema_version) continue;
    Transaction tx(conn);
    conn.exec_script(m.sql);
    conn.prepare("INSERT INTO schema_migrations (version, name, applied_at) VALUES (?, ?, ?)")
        ->bind(1, m.version)
        .bind(2, m.name)
        .bind(3, common::format_utc(std::chrono::system_clock::now()))
        .run();
    conn.exec_script("PRAGMA user_version = " + std::to_string(m.version));
    tx.commit();
    report.applied.push_back(m.name);
    report.schema_version = m.version;
  }
  return report;
}

}  // namespace cuffwatch::store
