// Musculoskeletal model files known to the server (shipped builtins and uploads), one row per distinct file
// (by SHA-256 of its bytes); the bytes themselves live under the data dir at the row's stored_path.
#pragma once

#include "cuffwatch/store/database.hpp"
#include "cuffwatch/store/records.hpp"

namespace cuffwatch::store {

struct ModelQuery {
  std::optional<std::string> kind;          // builtin | uploaded; nullopt: both
  std::optional<bool> archived = false;     // nullopt: both
  std::optional<Keyset> after;              // keyset on (created_at, id), oldest first
  int limit = 50;
};

class ModelRepository {
 public:
  explicit ModelRepository(Connection& c) : c_(c) {}

  // Throws common::Error{conflict, field "sha256"} when a model with the same hash exists. Returns the new id.
  Id insert(const ModelRecord& m);
  std::optional<ModelRecord> find(Id id);
  std::optional<ModelRecord> find_by_sha256(const std::string& sha256);
  Page<ModelRecord> list(const ModelQuery& q);
  // Builtin rows (archived or not) that came from a shipped file of this name, oldest first.
  std::vector<ModelRecord> builtins_named(const std::string& file_name);
  void set_archived(Id id, bool archived);
  std::int64_t count();

  static std::string sort_key(const ModelRecord& m) { return m.created_at; }

 private:
  Connection& c_;
};

}  // namespace cuffwatch::store
