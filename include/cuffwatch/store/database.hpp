// The SQLite layer every repository uses: a connection with cached prepared statements, RAII
// transactions, and a pool that hands one connection to one thread at a time. Prepared statements only.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "cuffwatch/common/error.hpp"

struct sqlite3;
struct sqlite3_stmt;

namespace cuffwatch::store {

// A failure reported by SQLite; `sqlite_code` is the extended result code.
class DatabaseError : public common::Error {
 public:
  DatabaseError(int sqlite_code, const std::string& message);
  int sqlite_code() const noexcept { return sqlite_code_; }
  bool is_unique_violation() const noexcept;

 private:
  int sqlite_code_;
};

struct DatabaseOptions {
  std::string path;
  int busy_timeout_ms = 5000;
  std::string synchronous = "full";
  bool read_only = false;
};

class Statement {
 public:
  Statement(sqlite3* db, sqlite3_stmt* stmt) : db_(db), stmt_(stmt) {}
  ~Statement();
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  // Parameters are 1-based, as in SQLite.
  Statement& bind(int index, std::int64_t value);
  Statement& bind(int index, int value) { return bind(index, static_cast<std::int64_t>(value)); }
  Statement& bind(int index, bool value) { return bind(index, static_cast<std::int64_t>(value ? 1 : 0)); }
  Statement& bind(int index, double value);
  Statement& bind(int index, std::string_view value);
  Statement& bind(int index, const std::string& value) { return bind(index, std::string_view(value)); }
  Statement& bind(int index, const char* value) { return bind(index, std::string_view(value)); }
  Statement& bind(int index, std::nullopt_t);
  template <class T>
  Statement& bind(int index, const std::optional<T>& value) {
    return value ? bind(index, *value) : bind(index, std::nullopt);
  }

  // Advances to the next row; false when done. Throws DatabaseError on failure.
  bool step();
  // Runs a statement that returns no rows.
  void run() { while (step()) {} }
  void reset();

  bool is_null(int column) const;
  std::int64_t int64(int column) const;
  double real(int column) const;
  std::string text(int column) const;
  std::optional<std::string> optional_text(int column) const;
  std::optional<std::int64_t> optional_int64(int column) const;

 private:
  sqlite3* db_;
  sqlite3_stmt* stmt_;
};

// A statement borrowed from a connection's cache for the duration of one use: reset when it goes out of
// scope, so no statement holds a read snapshot (or blocks a WAL checkpoint) after its caller is done.
class Query {
 public:
  explicit Query(Statement& s) : s_(&s) {}
  Query(Query&& o) noexcept : s_(o.s_) { o.s_ = nullptr; }
  Query(const Query&) = delete;
  ~Query() {
    if (s_) s_->reset();
  }
  Statement* operator->() const { return s_; }
  Statement& operator*() const { return *s_; }

 private:
  Statement* s_;
};

class Connection {
 public:
  explicit Connection(const DatabaseOptions& options);
  ~Connection();
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  // A prepared statement from this connection's cache, reset and with its bindings cleared.
  Query prepare(const std::string& sql);
  // Runs SQL that may hold several statements (migrations); no parameters.
  void exec_script(const std::string& sql);

  std::int64_t last_insert_id() const;
  int changes() const;
  sqlite3* handle() const { return db_; }

 private:
  sqlite3* db_ = nullptr;
  std::unordered_map<std::string, std::unique_ptr<Statement>> cache_;
};

// BEGIN IMMEDIATE for writers (takes the write lock up front, so a transaction never fails half-way on
// a lock upgrade); rolls back unless commit() was called.
class Transaction {
 public:
  explicit Transaction(Connection& c);
  ~Transaction();
  void commit();

 private:
  Connection& conn_;
  bool done_ = false;
};

class ConnectionPool;

// A connection leased from the pool; goes back when this goes out of scope.
class PooledConnection {
 public:
  PooledConnection(ConnectionPool& pool, std::unique_ptr<Connection> c) : pool_(&pool), conn_(std::move(c)) {}
  PooledConnection(PooledConnection&& o) noexcept = default;
  ~PooledConnection();
  Connection& operator*() const { return *conn_; }
  Connection* operator->() const { return conn_.get(); }

 private:
  ConnectionPool* pool_;
  std::unique_ptr<Connection> conn_;
};

class ConnectionPool {
 public:
  ConnectionPool(const DatabaseOptions& options, int size);
  PooledConnection acquire();
  // Closes every idle connection (after a WAL checkpoint); call when no lease is outstanding.
  void close();
  const DatabaseOptions& options() const { return options_; }

 private:
  friend class PooledConnection;
  void release(std::unique_ptr<Connection> c);

  DatabaseOptions options_;
  std::mutex mutex_;
  std::condition_variable available_;
  std::vector<std::unique_ptr<Connection>> idle_;
};

}  // namespace cuffwatch::store
