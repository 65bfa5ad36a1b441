#include "cuffwatch/store/database.hpp"

#include <sqlite3.h>

namespace cuffwatch::store {
namespace {

[[noreturn]] void fail(sqlite3* db, int rc, const std::string& context) {
  const int code = db ? sqlite3_extended_errcode(db) : rc;
  const std::string detail = db ? sqlite3_errmsg(db) : sqlite3_errstr(rc);
  throw DatabaseError(code, context + ": " + detail);
}

}  // namespace

DatabaseError::DatabaseError(int code, const std::string& message)
    : common::Error((code & 0xff) == SQLITE_BUSY || (code & 0xff) == SQLITE_LOCKED ? common::ErrorKind::unavailable
                                                                                    : common::ErrorKind::internal,
                    (code & 0xff) == SQLITE_BUSY || (code & 0xff) == SQLITE_LOCKED ? "unavailable" : "database_error",
                    message),
      sqlite_code_(code) {}

bool DatabaseError::is_unique_violation() const noexcept {
  return sqlite_code_ == SQLITE_CONSTRAINT_UNIQUE || sqlite_code_ == SQLITE_CONSTRAINT_PRIMARYKEY;
}

Statement::~Statement() { sqlite3_finalize(stmt_); }

Statement& Statement::bind(int i, std::int64_t v) {
  if (int rc = sqlite3_bind_int64(stmt_, i, v); rc != SQLITE_OK) fail(db_, rc, "bind");
  return *this;
}
Statement& Statement::bind(int i, double v) {
  if (int rc = sqlite3_bind_double(stmt_, i, v); rc != SQLITE_OK) fail(db_, rc, "bind");
  return *this;
}
Statement& Statement::bind(int i, std::string_view v) {
  if (int rc = sqlite3_bind_text64(stmt_, i, v.data(), v.size(), SQLITE_TRANSIENT, SQLITE_UTF8); rc != SQLITE_OK)
    fail(db_, rc, "bind");
  return *this;
}
Statement& Statement::bind(int i, std::nullopt_t) {
  if (int rc = sqlite3_bind_null(stmt_, i); rc != SQLITE_OK) fail(db_, rc, "bind");
  return *this;
}

bool Statement::step() {
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  const int code = sqlite3_extended_errcode(db_);
  const std::string msg = sqlite3_errmsg(db_);
  sqlite3_reset(stmt_);
  throw DatabaseError(code, msg);
}

void Statement::reset() {
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
}

bool Statement::is_null(int c) const { return sqlite3_column_type(stmt_, c) == SQLITE_NULL; }
std::int64_t Statement::int64(int c) const { return sqlite3_column_int64(stmt_, c); }
double Statement::real(int c) const { return sqlite3_column_double(stmt_, c); }
std::string Statement::text(int c) const {
  const auto* p = reinterpret_cast<const char*>(sqlite3_column_text(stmt_, c));
  return p ? std::string(p, static_cast<std::size_t>(sqlite3_column_bytes(stmt_, c))) : std::string();
}
std::optional<std::string> Statement::optional_text(int c) const {
  if (is_null(c)) return std::nullopt;
  return text(c);
}
std::optional<std::int64_t> Statement::optional_int64(int c) const {
  if (is_null(c)) return std::nullopt;
  return int64(c);
}

Connection::Connection(const DatabaseOptions& o) {
  const int flags = (o.read_only ? SQLITE_OPEN_READONLY : SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE) | SQLITE_OPEN_NOMUTEX;
  if (int rc = sqlite3_open_v2(o.path.c_str(), &db_, flags, nullptr); rc != SQLITE_OK) {
    std::string msg = db_ ? sqlite3_errmsg(db_) : sqlite3_errstr(rc);
    sqlite3_close(db_);
    db_ = nullptr;
    throw DatabaseError(rc, "cannot open database " + o.path + ": " + msg);
  }
  sqlite3_extended_result_codes(db_, 1);
  sqlite3_busy_timeout(db_, o.busy_timeout_ms);
  try {
    exec_script("PRAGMA foreign_keys = ON;");
    if (!o.read_only) exec_script("PRAGMA journal_mode = WAL;");
    exec_script("PRAGMA synchronous = " + o.synchronous + ";");
  } catch (...) {
    sqlite3_close(db_);
    throw;
  }
}

Connection::~Connection() {
  cache_.clear();  // finalize statements before closing
  sqlite3_close(db_);
}

Query Connection::prepare(const std::string& sql) {
  auto it = cache_.find(sql);
  if (it == cache_.end()) {
    sqlite3_stmt* stmt = nullptr;
    if (int rc = sqlite3_prepare_v3(db_, sql.c_str(), static_cast<int>(sql.size()), SQLITE_PREPARE_PERSISTENT, &stmt, nullptr);
        rc != SQLITE_OK)
      fail(db_, rc, "prepare");
    it = cache_.emplace(sql, std::make_unique<Statement>(db_, stmt)).first;
  }
  it->second->reset();
  return Query(*it->second);
}

void Connection::exec_script(const std::string& sql) {
  char* err = nullptr;
  if (int rc = sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err); rc != SQLITE_OK) {
    std::string msg = err ? err : sqlite3_errstr(rc);
    sqlite3_free(err);
    throw DatabaseError(sqlite3_extended_errcode(db_), msg);
  }
}

std::int64_t Connection::last_insert_id() const { return sqlite3_last_insert_rowid(db_); }
int Connection::changes() const { return sqlite3_changes(db_); }

Transaction::Transaction(Connection& c) : conn_(c) { conn_.prepare("BEGIN IMMEDIATE")->run(); }
Transaction::~Transaction() {
  if (!done_) {
    try {
      conn_.prepare("ROLLBACK")->run();
    } catch (...) {
      // the connection stays usable: SQLite rolls back on its own when a statement fails inside
    }
  }
}
void Transaction::commit() {
  conn_.prepare("COMMIT")->run();
  done_ = true;
}

PooledConnection::~PooledConnection() {
  if (conn_) pool_->release(std::move(conn_));
}

ConnectionPool::ConnectionPool(const DatabaseOptions& options, int size) : options_(options) {
  for (int i = 0; i < size; ++i) idle_.push_back(std::make_unique<Connection>(options_));
}

PooledConnection ConnectionPool::acquire() {
  std::unique_lock lock(mutex_);
  available_.wait(lock, [&] { return !idle_.empty(); });
  auto c = std::move(idle_.back());
  idle_.pop_back();
  return PooledConnection(*this, std::move(c));
}

void ConnectionPool::release(std::unique_ptr<Connection> c) {
  {
    std::lock_guard lock(mutex_);
    idle_.push_back(std::move(c));
  }
  available_.notify_one();
}

void ConnectionPool::close() {
  std::lock_guard lock(mutex_);
  if (!idle_.empty() && !options_.read_only) {
    try {
      idle_.front()->exec_script("PRAGMA wal_checkpoint(TRUNCATE);");
    } catch (const DatabaseError&) {
      // another process may hold the database; the WAL stays valid and is replayed on next open
    }
  }
  idle_.clear();
}

}  // namespace cuffwatch::store
