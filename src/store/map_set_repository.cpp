#include "cuffwatch/store/map_set_repository.hpp"

namespace cuffwatch::store {
namespace {

constexpr const char* kColumns =
    "id, model_id, cache_key, kind, spec, status, error, created_by, created_at, started_at, finished_at, directory";

MapSetRecord read_map_set(const Statement& s) {
  MapSetRecord r;
  r.id = s.int64(0);
  r.model_id = s.int64(1);
  r.cache_key = s.text(2);
  r.kind = s.text(3);
  r.spec = s.text(4);
  r.status = s.text(5);
  r.error = s.optional_text(6);
  r.created_by = s.optional_int64(7);
  r.created_at = s.text(8);
  r.started_at = s.optional_text(9);
  r.finished_at = s.optional_text(10);
  r.directory = s.text(11);
  return r;
}

bool is_status(const std::string& s) {
  return s == "queued" || s == "building" || s == "ready" || s == "failed" || s == "cancelled" || s == "interrupted";
}

}  // namespace

bool MapSetRepository::is_final(const std::string& s) {
  return s == "ready" || s == "failed" || s == "cancelled" || s == "interrupted";
}

Id MapSetRepository::create(const MapSetRecord& s) {
  auto q = c_.prepare(
      "INSERT INTO map_sets (model_id, cache_key, kind, spec, status, error, created_by, created_at, started_at, finished_at,"
      " directory) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
  q->bind(1, s.model_id)
      .bind(2, s.cache_key)
      .bind(3, s.kind)
      .bind(4, s.spec)
      .bind(5, s.status)
      .bind(6, s.error)
      .bind(7, s.created_by)
      .bind(8, s.created_at)
      .bind(9, s.started_at)
      .bind(10, s.finished_at)
      .bind(11, s.directory);
  try {
    q->run();
  } catch (const DatabaseError& e) {
    if (e.is_unique_violation()) throw common::conflict("a map set with cache key " + s.cache_key + " already exists", "cache_key");
    throw;
  }
  return c_.last_insert_id();
}

std::optional<MapSetRecord> MapSetRepository::find(Id id) {
  auto q = c_.prepare(std::string("SELECT ") + kColumns + " FROM map_sets WHERE id = ?");
  q->bind(1, id);
  if (!q->step()) return std::nullopt;
  return read_map_set(*q);
}

std::optional<MapSetRecord> MapSetRepository::find_by_cache_key(const std::string& cache_key) {
  auto q = c_.prepare(std::string("SELECT ") + kColumns + " FROM map_sets WHERE cache_key = ?");
  q->bind(1, cache_key);
  if (!q->step()) return std::nullopt;
  return read_map_set(*q);
}

Page<MapSetRecord> MapSetRepository::list(const MapSetQuery& mq) {
  std::string sql = std::string("SELECT ") + kColumns +
                    " FROM map_sets WHERE (?1 IS NULL OR model_id = ?1) AND (?2 IS NULL OR status = ?2)";
  if (mq.after) sql += " AND (created_at, id) < (?3, ?4)";
  sql += " ORDER BY created_at DESC, id DESC LIMIT ?5";
  std::vector<MapSetRecord> rows;
  {
    auto q = c_.prepare(sql);
    q->bind(1, mq.model_id).bind(2, mq.status);
    if (mq.after) q->bind(3, mq.after->key).bind(4, mq.after->id);
    q->bind(5, mq.limit + 1);
    while (q->step()) rows.push_back(read_map_set(*q));
  }
  return make_page(std::move(rows), mq.limit, [](const MapSetRecord& s) { return sort_key(s); });
}

bool MapSetRepository::update_status(Id id, const MapSetStatusUpdate& u) {
  if (!is_status(u.status) || (u.expected_status && !is_status(*u.expected_status)))
    throw common::invalid_field("status", "a map set's status is queued, building, ready, failed, cancelled or interrupted");
  // started_at is set once, when the build starts; finished_at when it reaches a final status.
  auto q = c_.prepare(
      "UPDATE map_sets SET status = ?1, error = ?2,"
      " started_at = CASE WHEN ?1 = 'building' AND started_at IS NULL THEN ?3 ELSE started_at END,"
      " finished_at = CASE WHEN ?4 THEN ?3 ELSE finished_at END"
      " WHERE id = ?5 AND (?6 IS NULL OR status = ?6)");
  q->bind(1, u.status).bind(2, u.error).bind(3, u.at).bind(4, is_final(u.status)).bind(5, id).bind(6, u.expected_status);
  q->run();
  return c_.changes() > 0;
}

int MapSetRepository::interrupt_unfinished(const std::string& at) {
  c_.prepare("UPDATE map_sets SET status = 'interrupted', finished_at = ?1 WHERE status IN ('queued', 'building')")
      ->bind(1, at)
      .run();
  return c_.changes();
}

}  // namespace cuffwatch::store
