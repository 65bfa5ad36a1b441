#include "cuffwatch/store/patient_repository.hpp"

#include <algorithm>
#include <cctype>
#include <unordered_map>

#include <nlohmann/json.hpp>

#include "cuffwatch/common/text.hpp"

namespace cuffwatch::store {
namespace {

constexpr const char* kColumns =
    "p.id, p.pseudonym, p.name, p.date_of_birth, p.sex, p.affected_side, p.diagnosis_tendon, p.diagnosis_condition,"
    " p.surgery_date, p.notes, p.archived, p.created_at, p.updated_at, p.version";

PatientRecord read_patient(const Statement& s) {
  PatientRecord p;
  p.id = s.int64(0);
  p.pseudonym = s.text(1);
  p.name = s.text(2);
  p.date_of_birth = s.text(3);
  p.sex = s.text(4);
  p.affected_side = s.text(5);
  p.diagnosis_tendon = s.text(6);
  p.diagnosis_condition = s.text(7);
  p.surgery_date = s.optional_text(8);
  p.notes = s.text(9);
  p.archived = s.int64(10) != 0;
  p.created_at = s.text(11);
  p.updated_at = s.text(12);
  p.version = s.int64(13);
  return p;
}

std::string fold(const std::string& s) { return common::fold_case(s); }

std::string like_pattern(const std::string& needle) {
  std::string out = "%";
  for (char ch : fold(needle)) {
    if (ch == '%' || ch == '_' || ch == '\\') out += '\\';
    out += ch;
  }
  return out + "%";
}

// The visibility clause binds its user id as ?1 (NULL when everything is visible).
std::string visibility_clause(const Visibility& v) {
  switch (v.scope) {
    case Visibility::Scope::all: return "1";
    case Visibility::Scope::none: return "0";
    case Visibility::Scope::clinician:
      return "EXISTS (SELECT 1 FROM patient_clinicians pc WHERE pc.patient_id = p.id AND pc.clinician_id = ?1)";
    case Visibility::Scope::teleoperator:
      return "EXISTS (SELECT 1 FROM therapy_sessions s WHERE s.patient_id = p.id AND s.teleoperator_id = ?1)";
  }
  return "0";
}

const char* sort_column(PatientSort s) {
  switch (s) {
    case PatientSort::pseudonym: return "p.pseudonym";
    case PatientSort::name: return "p.name_folded";
    case PatientSort::created_at: return "p.created_at";
  }
  return "p.pseudonym";
}

}  // namespace

std::string PatientRepository::sort_key(const PatientRecord& p, PatientSort sort) {
  switch (sort) {
    case PatientSort::pseudonym: return p.pseudonym;
    case PatientSort::name: return fold(p.name);
    case PatientSort::created_at: return p.created_at;
  }
  return p.pseudonym;
}

namespace {

// The writable columns in one order, shared by INSERT and UPDATE: binds parameters 1..12.
constexpr const char* kWritable[] = {"pseudonym", "name", "name_folded", "date_of_birth", "sex", "affected_side",
                                     "diagnosis_tendon", "diagnosis_condition", "surgery_date", "notes", "archived", "updated_at"};

void bind_writable(Statement& st, const PatientRecord& p) {
  st.bind(1, p.pseudonym)
      .bind(2, p.name)
      .bind(3, fold(p.name))
      .bind(4, p.date_of_birth)
      .bind(5, p.sex)
      .bind(6, p.affected_side)
      .bind(7, p.diagnosis_tendon)
      .bind(8, p.diagnosis_condition)
      .bind(9, p.surgery_date)
      .bind(10, p.notes)
      .bind(11, p.archived)
      .bind(12, p.updated_at);
}

void run_unique(Query q, const PatientRecord& p) {
  try {
    q->run();
  } catch (const DatabaseError& e) {
    if (e.is_unique_violation()) throw common::conflict("pseudonym '" + p.pseudonym + "' is already in use", "pseudonym");
    throw;
  }
}

}  // namespace

Id PatientRepository::insert(const PatientRecord& p) {
  static const std::string sql = [] {
    std::string cols, params;
    for (const char* c : kWritable) cols += std::string(cols.empty() ? "" : ", ") + c, params += params.empty() ? "?" : ", ?";
    return "INSERT INTO patients (" + cols + ", created_at, version) VALUES (" + params + ", ?13, 1)";
  }();
  auto q = c_.prepare(sql);
  bind_writable(*q, p);
  q->bind(13, p.created_at);
  run_unique(std::move(q), p);
  const Id id = c_.last_insert_id();
  write_assignments(id, p.clinician_ids);
  return id;
}

bool PatientRepository::update(const PatientRecord& p, std::int64_t expected_version) {
  static const std::string sql = [] {
    std::string set;
    for (const char* c : kWritable) set += std::string(set.empty() ? "" : ", ") + c + " = ?";
    return "UPDATE patients SET " + set + ", version = version + 1 WHERE id = ?13 AND version = ?14";
  }();
  auto q = c_.prepare(sql);
  bind_writable(*q, p);
  q->bind(13, p.id).bind(14, expected_version);
  run_unique(std::move(q), p);
  if (c_.changes() == 0) return false;
  c_.prepare("DELETE FROM patient_clinicians WHERE patient_id = ?")->bind(1, p.id).run();
  write_assignments(p.id, p.clinician_ids);
  return true;
}

void PatientRepository::write_assignments(Id patient_id, const std::vector<Id>& clinician_ids) {
  for (Id c : clinician_ids)
    c_.prepare("INSERT OR IGNORE INTO patient_clinicians (patient_id, clinician_id) VALUES (?, ?)")
        ->bind(1, patient_id)
        .bind(2, c)
        .run();
}

void PatientRepository::load_assignments(std::vector<PatientRecord>& patients) {
  if (patients.empty()) return;
  nlohmann::json ids = nlohmann::json::array();
  std::unordered_map<Id, PatientRecord*> by_id;
  for (auto& p : patients) {
    ids.push_back(p.id);
    by_id[p.id] = &p;
  }
  auto q = c_.prepare("SELECT patient_id, clinician_id FROM patient_clinicians"
                      " WHERE patient_id IN (SELECT value FROM json_each(?)) ORDER BY patient_id, clinician_id");
  q->bind(1, ids.dump());
  while (q->step()) by_id[q->int64(0)]->clinician_ids.push_back(q->int64(1));
}

std::optional<PatientRecord> PatientRepository::find(Id id) {
  std::vector<PatientRecord> one;
  {
    auto q = c_.prepare(std::string("SELECT ") + kColumns + " FROM patients p WHERE p.id = ?");
    q->bind(1, id);
    if (!q->step()) return std::nullopt;
    one.push_back(read_patient(*q));
  }
  load_assignments(one);
  return std::move(one.front());
}

bool PatientRepository::visible(Id id, const Visibility& v) {
  auto q = c_.prepare("SELECT 1 FROM patients p WHERE p.id = ?2 AND " + visibility_clause(v));
  if (v.scope == Visibility::Scope::clinician || v.scope == Visibility::Scope::teleoperator) q->bind(1, v.user_id);
  q->bind(2, id);
  return q->step();
}

Page<PatientRecord> PatientRepository::list(const PatientQuery& pq) {
  const std::string col = sort_column(pq.sort);
  const char* dir = pq.descending ? "DESC" : "ASC";
  std::string sql = std::string("SELECT ") + kColumns + " FROM patients p WHERE " + visibility_clause(pq.visibility) +
                    " AND (?2 IS NULL OR p.archived = ?2)" +
                    " AND (?3 IS NULL OR p.pseudonym LIKE ?3 ESCAPE '\\' OR p.name_folded LIKE ?3 ESCAPE '\\')" +
                    " AND (?4 IS NULL OR EXISTS (SELECT 1 FROM patient_clinicians c WHERE c.patient_id = p.id AND c.clinician_id = ?4))";
  if (pq.after) sql += " AND (" + col + ", p.id) " + (pq.descending ? "<" : ">") + " (?5, ?6)";
  sql += " ORDER BY " + col + " " + dir + ", p.id " + dir + " LIMIT ?7";
  std::vector<PatientRecord> rows;
  {
    auto q = c_.prepare(sql);
    if (pq.visibility.scope == Visibility::Scope::clinician || pq.visibility.scope == Visibility::Scope::teleoperator)
      q->bind(1, pq.visibility.user_id);
    if (pq.archived) q->bind(2, *pq.archived);
    if (pq.search) q->bind(3, like_pattern(*pq.search));
    q->bind(4, pq.clinician_id);
    if (pq.after) q->bind(5, pq.after->key).bind(6, pq.after->id);
    q->bind(7, pq.limit + 1);
    while (q->step()) rows.push_back(read_patient(*q));
  }
  auto page = make_page(std::move(rows), pq.limit, [&](const PatientRecord& p) { return sort_key(p, pq.sort); });
  load_assignments(page.items);
  return page;
}

std::int64_t PatientRepository::count() {
  auto q = c_.prepare("SELECT COUNT(*) FROM patients");
  q->step();
  return q->int64(0);
}

}  // namespace cuffwatch::store
