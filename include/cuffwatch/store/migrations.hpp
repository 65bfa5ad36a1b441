// Schema migrations: the numbered migrations/NNNN_name.sql files, embedded at build time, applied in
// order at start-up, each once and in its own transaction, and recorded in schema_migrations.
#pragma once

#include <string>
#include <vector>

#include "cuffwatch/store/database.hpp"

namespace cuffwatch::store {

struct Migration {
  int version;
  std::string name;
  std::string sql;
};

const std::vector<Migration>& embedded_migrations();

struct MigrationReport {
  int schema_version = 0;     // after applying
  std::vector<std::string> applied;
};

// Applies what is missing. Throws DatabaseError (kind unavailable/internal) when SQLite fails, and
// common::Error{code "schema_too_new"} when the database was written by a newer schema than this build knows.
MigrationReport apply_migrations(Connection& conn, const std::vector<Migration>& migrations = embedded_migrations());

int current_schema_version(Connection& conn);

}  // namespace cuffwatch::store
