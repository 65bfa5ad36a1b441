// Strain-map sets: one row per requested build (model + spec, identified by its cache key) and its job
// status; the map files live under the data dir in the row's directory. The build jobs drive the status.
#pragma once

#include "cuffwatch/store/database.hpp"
#include "cuffwatch/store/records.hpp"

namespace cuffwatch::store {

struct MapSetQuery {
  std::optional<Id> model_id;
  std::optional<std::string> status;
  std::optional<Keyset> after;     // keyset on (created_at, id), newest first
  int limit = 50;
};

struct MapSetStatusUpdate {
  std::string status;                          // the new status
  std::optional<std::string> expected_status;  // only if the row is in this status now (a job's compare-and-set)
  std::optional<std::string> error;            // stored as given (null clears it)
  std::string at;                              // ISO-8601 UTC: started_at on 'building', finished_at on a final status
};

class MapSetRepository {
 public:
  explicit MapSetRepository(Connection& c) : c_(c) {}

  // Throws common::Error{conflict, field "cache_key"} when a set with the same cache key exists.
  Id create(const MapSetRecord& s);
  std::optional<MapSetRecord> find(Id id);
  std::optional<MapSetRecord> find_by_cache_key(const std::string& cache_key);
  Page<MapSetRecord> list(const MapSetQuery& q);
  // False when the row does not exist or is not in `expected_status`. Throws common::Error (invalid_input)
  // for a status outside the six.
  bool update_status(Id id, const MapSetStatusUpdate& u);
  // After a restart: every queued or building set becomes 'interrupted' (finished_at = at). Returns how many.
  int interrupt_unfinished(const std::string& at);

  static bool is_final(const std::string& status);
  static std::string sort_key(const MapSetRecord& s) { return s.created_at; }

 private:
  Connection& c_;
};

}  // namespace cuffwatch::store
