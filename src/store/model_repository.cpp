#include "cuffwatch/store/model_repository.hpp"

namespace cuffwatch::store {
namespace {

constexpr const char* kColumns =
    "id, name, kind, format, sha256, file_name, stored_path, size_bytes, licence, attribution, summary, uploaded_by,"
    " created_at, archived";

ModelRecord read_model(const Statement& s) {
  ModelRecord m;
  m.id = s.int64(0);
  m.name = s.text(1);
  m.kind = s.text(2);
  m.format = s.text(3);
  m.sha256 = s.text(4);
  m.file_name = s.text(5);
  m.stored_path = s.text(6);
  m.size_bytes = s.int64(7);
  m.licence = s.text(8);
  m.attribution = s.text(9);
  m.summary = s.text(10);
  m.uploaded_by = s.optional_int64(11);
  m.created_at = s.text(12);
  m.archived = s.int64(13) != 0;
  return m;
}

}  // namespace

Id ModelRepository::insert(const ModelRecord& m) {
  auto q = c_.prepare(
      "INSERT INTO models (name, kind, format, sha256, file_name, stored_path, size_bytes, licence, attribution, summary,"
      " uploaded_by, created_at, archived) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
  q->bind(1, m.name)
      .bind(2, m.kind)
      .bind(3, m.format)
      .bind(4, m.sha256)
      .bind(5, m.file_name)
      .bind(6, m.stored_path)
      .bind(7, m.size_bytes)
      .bind(8, m.licence)
      .bind(9, m.attribution)
      .bind(10, m.summary)
      .bind(11, m.uploaded_by)
      .bind(12, m.created_at)
      .bind(13, m.archived);
  try {
    q->run();
  } catch (const DatabaseError& e) {
    if (e.is_unique_violation()) throw common::conflict("a model with SHA-256 " + m.sha256 + " already exists", "sha256");
    throw;
  }
  return c_.last_insert_id();
}

std::optional<ModelRecord> ModelRepository::find(Id id) {
  auto q = c_.prepare(std::string("SELECT ") + kColumns + " FROM models WHERE id = ?");
  q->bind(1, id);
  if (!q->step()) return std::nullopt;
  return read_model(*q);
}

std::optional<ModelRecord> ModelRepository::find_by_sha256(const std::string& sha256) {
  auto q = c_.prepare(std::string("SELECT ") + kColumns + " FROM models WHERE sha256 = ?");
  q->bind(1, sha256);
  if (!q->step()) return std::nullopt;
  return read_model(*q);
}

Page<ModelRecord> ModelRepository::list(const ModelQuery& mq) {
  std::string sql = std::string("SELECT ") + kColumns +
                    " FROM models WHERE (?1 IS NULL OR kind = ?1) AND (?2 IS NULL OR archived = ?2)";
  if (mq.after) sql += " AND (created_at, id) > (?3, ?4)";
  sql += " ORDER BY created_at, id LIMIT ?5";
  std::vector<ModelRecord> rows;
  {
    auto q = c_.prepare(sql);
    q->bind(1, mq.kind);
    if (mq.archived) q->bind(2, *mq.archived);
    if (mq.after) q->bind(3, mq.after->key).bind(4, mq.after->id);
    q->bind(5, mq.limit + 1);
    while (q->step()) rows.push_back(read_model(*q));
  }
  return make_page(std::move(rows), mq.limit, [](const ModelRecord& m) { return sort_key(m); });
}

std::vector<ModelRecord> ModelRepository::builtins_named(const std::string& file_name) {
  auto q = c_.prepare(std::string("SELECT ") + kColumns + " FROM models WHERE kind = 'builtin' AND file_name = ? ORDER BY created_at, id");
  q->bind(1, file_name);
  std::vector<ModelRecord> out;
  while (q->step()) out.push_back(read_model(*q));
  return out;
}

void ModelRepository::set_archived(Id id, bool archived) {
  c_.prepare("UPDATE models SET archived = ? WHERE id = ?")->bind(1, archived).bind(2, id).run();
}

std::int64_t ModelRepository::count() {
  auto q = c_.prepare("SELECT COUNT(*) FROM models");
  q->step();
  return q->int64(0);
}

}  // namespace cuffwatch::store
