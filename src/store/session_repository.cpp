#include "cuffwatch/store/session_repository.hpp"

namespace cuffwatch::store {
namespace {

constexpr const char* kColumns =
    "t.id, t.patient_id, t.clinician_id, t.teleoperator_id, t.status, t.protocol, t.notes, t.scheduled_at, t.started_at,"
    " t.finished_at, t.archived, t.created_at, t.updated_at, t.version";

SessionRecord read_session(const Statement& s) {
  SessionRecord r;
  r.id = s.int64(0);
  r.patient_id = s.int64(1);
  r.clinician_id = s.optional_int64(2);
  r.teleoperator_id = s.optional_int64(3);
  r.status = s.text(4);
  r.protocol = s.text(5);
  r.notes = s.text(6);
  r.scheduled_at = s.optional_text(7);
  r.started_at = s.optional_text(8);
  r.finished_at = s.optional_text(9);
  r.archived = s.int64(10) != 0;
  r.created_at = s.text(11);
  r.updated_at = s.text(12);
  r.version = s.int64(13);
  return r;
}

// Sessions are visible through their patient (clinicians) or their own assignment (teleoperators).
std::string visibility_clause(const Visibility& v) {
  switch (v.scope) {
    case Visibility::Scope::all: return "1";
    case Visibility::Scope::none: return "0";
    case Visibility::Scope::clinician:
      return "EXISTS (SELECT 1 FROM patient_clinicians pc WHERE pc.patient_id = t.patient_id AND pc.clinician_id = ?1)";
    case Visibility::Scope::teleoperator: return "t.teleoperator_id = ?1";
  }
  return "0";
}

constexpr const char* kWhen = "COALESCE(t.scheduled_at, t.created_at)";

}  // namespace

std::string SessionRepository::sort_key(const SessionRecord& s, SessionSort sort) {
  return sort == SessionSort::scheduled_at ? s.scheduled_at.value_or(s.created_at) : s.created_at;
}

Id SessionRepository::insert(const SessionRecord& s) {
  c_.prepare("INSERT INTO therapy_sessions (patient_id, clinician_id, teleoperator_id, status, protocol, notes, scheduled_at,"
             " started_at, finished_at, archived, created_at, updated_at, version) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 1)")
      ->bind(1, s.patient_id)
      .bind(2, s.clinician_id)
      .bind(3, s.teleoperator_id)
      .bind(4, s.status)
      .bind(5, s.protocol)
      .bind(6, s.notes)
      .bind(7, s.scheduled_at)
      .bind(8, s.started_at)
      .bind(9, s.finished_at)
      .bind(10, s.archived)
      .bind(11, s.created_at)
      .bind(12, s.updated_at)
      .run();
  return c_.last_insert_id();
}

bool SessionRepository::update(const SessionRecord& s, std::int64_t expected_version) {
  c_.prepare("UPDATE therapy_sessions SET clinician_id = ?, teleoperator_id = ?, status = ?, protocol = ?, notes = ?,"
             " scheduled_at = ?, started_at = ?, finished_at = ?, archived = ?, updated_at = ?, version = version + 1"
             " WHERE id = ? AND version = ?")
      ->bind(1, s.clinician_id)
      .bind(2, s.teleoperator_id)
      .bind(3, s.status)
      .bind(4, s.protocol)
      .bind(5, s.notes)
      .bind(6, s.scheduled_at)
      .bind(7, s.started_at)
      .bind(8, s.finished_at)
      .bind(9, s.archived)
      .bind(10, s.updated_at)
      .bind(11, s.id)
      .bind(12, expected_version)
      .run();
  return c_.changes() > 0;
}

std::optional<SessionRecord> SessionRepository::find(Id id) {
  auto q = c_.prepare(std::string("SELECT ") + kColumns + " FROM therapy_sessions t WHERE t.id = ?");
  q->bind(1, id);
  if (!q->step()) return std::nullopt;
  return read_session(*q);
}

Page<SessionRecord> SessionRepository::list(const SessionQuery& sq) {
  const std::string col = sq.sort == SessionSort::scheduled_at ? kWhen : "t.created_at";
  const char* dir = sq.descending ? "DESC" : "ASC";
  std::string sql = std::string("SELECT ") + kColumns + " FROM therapy_sessions t WHERE " + visibility_clause(sq.visibility) +
                    " AND (?2 IS NULL OR t.patient_id = ?2) AND (?3 IS NULL OR t.status = ?3)" +
                    " AND (?4 IS NULL OR " + kWhen + " >= ?4) AND (?5 IS NULL OR " + kWhen + " < ?5)" +
                    " AND (?6 IS NULL OR t.archived = ?6)";
  if (sq.after) sql += " AND (" + col + ", t.id) " + (sq.descending ? "<" : ">") + " (?7, ?8)";
  sql += " ORDER BY " + col + " " + dir + ", t.id " + dir + " LIMIT ?9";
  auto q = c_.prepare(sql);
  if (sq.visibility.scope == Visibility::Scope::clinician || sq.visibility.scope == Visibility::Scope::teleoperator)
    q->bind(1, sq.visibility.user_id);
  q->bind(2, sq.patient_id).bind(3, sq.status).bind(4, sq.from).bind(5, sq.to);
  if (sq.archived) q->bind(6, *sq.archived);
  if (sq.after) q->bind(7, sq.after->key).bind(8, sq.after->id);
  q->bind(9, sq.limit + 1);
  std::vector<SessionRecord> rows;
  while (q->step()) rows.push_back(read_session(*q));
  return make_page(std::move(rows), sq.limit, [&](const SessionRecord& s) { return sort_key(s, sq.sort); });
}

std::int64_t SessionRepository::count() {
  auto q = c_.prepare("SELECT COUNT(*) FROM therapy_sessions");
  q->step();
  return q->int64(0);
}

Id AuditRepository::append(const AuditRecord& a) {
  c_.prepare("INSERT INTO audit_log (at, actor_id, action, target_type, target_id, target_ref, changes)"
             " VALUES (?, ?, ?, ?, ?, ?, ?)")
      ->bind(1, a.at)
      .bind(2, a.actor_id)
      .bind(3, a.action)
      .bind(4, a.target_type)
      .bind(5, a.target_id)
      .bind(6, a.target_ref)
      .bind(7, a.changes)
      .run();
  return c_.last_insert_id();
}

Page<AuditRecord> AuditRepository::list(const Filter& f, const std::optional<Keyset>& after, int limit) {
  auto q = c_.prepare(
      "SELECT a.id, a.at, a.actor_id, COALESCE(u.username, ''), a.action, a.target_type, a.target_id, a.target_ref, a.changes"
      " FROM audit_log a LEFT JOIN users u ON u.id = a.actor_id"
      " WHERE (?1 IS NULL OR a.actor_id = ?1) AND (?2 IS NULL OR a.target_type = ?2) AND (?3 IS NULL OR a.target_id = ?3)"
      " AND (?4 IS NULL OR a.action = ?4) AND (?5 IS NULL OR a.at >= ?5) AND (?6 IS NULL OR a.at < ?6)"
      " AND (?7 IS NULL OR a.id < ?7) ORDER BY a.id DESC LIMIT ?8");
  q->bind(1, f.actor_id).bind(2, f.target_type).bind(3, f.target_id).bind(4, f.action).bind(5, f.from).bind(6, f.to);
  if (after) q->bind(7, after->id);
  q->bind(8, limit + 1);
  std::vector<AuditRecord> rows;
  while (q->step()) {
    AuditRecord a;
    a.id = q->int64(0);
    a.at = q->text(1);
    a.actor_id = q->optional_int64(2);
    a.actor_username = q->text(3);
    a.action = q->text(4);
    a.target_type = q->text(5);
    a.target_id = q->optional_int64(6);
    a.target_ref = q->text(7);
    a.changes = q->text(8);
    rows.push_back(std::move(a));
  }
  return make_page(std::move(rows), limit, [](const AuditRecord&) { return std::string(); });
}

std::int64_t AuditRepository::count() {
  auto q = c_.prepare("SELECT COUNT(*) FROM audit_log");
  q->step();
  return q->int64(0);
}

}  // namespace cuffwatch::store
