#include "api/representations.hpp"

namespace cuffwatch::server::api {

using nlohmann::json;

namespace {
template <class T>
json or_null(const std::optional<T>& v) {
  return v ? json(*v) : json(nullptr);
}
}  // namespace

json user_json(const store::UserRecord& u) {
  return {{"id", u.id},
          {"username", u.username},
          {"display_name", u.display_name},
          {"role", u.role},
          {"disabled", u.disabled},
          {"created_at", u.created_at},
          {"updated_at", u.updated_at}};
}

json service_token_json(const store::TokenRecord& t) {
  return {{"id", t.id},
          {"name", t.name},
          {"role", t.role},
          {"user_id", t.user_id},
          {"created_at", t.created_at},
          {"expires_at", or_null(t.expires_at)},
          {"revoked_at", or_null(t.revoked_at)}};
}

json patient_json(const store::PatientRecord& p) {
  return {{"id", p.id},
          {"pseudonym", p.pseudonym},
          {"name", p.name},
          {"date_of_birth", p.date_of_birth},
          {"sex", p.sex},
          {"affected_side", p.affected_side},
          {"diagnosis", {{"tendon", p.diagnosis_tendon}, {"condition", p.diagnosis_condition}, {"surgery_date", or_null(p.surgery_date)}}},
          {"notes", p.notes},
          {"clinician_ids", p.clinician_ids},
          {"archived", p.archived},
          {"created_at", p.created_at},
          {"updated_at", p.updated_at},
          {"version", p.version}};
}

json session_json(const store::SessionRecord& s) {
  return {{"id", s.id},
          {"patient_id", s.patient_id},
          {"clinician_id", or_null(s.clinician_id)},
          {"teleoperator_id", or_null(s.teleoperator_id)},
          {"status", s.status},
          {"protocol", s.protocol},
          {"notes", s.notes},
          {"scheduled_at", or_null(s.scheduled_at)},
          {"started_at", or_null(s.started_at)},
          {"finished_at", or_null(s.finished_at)},
          {"archived", s.archived},
          {"created_at", s.created_at},
          {"updated_at", s.updated_at},
          {"version", s.version}};
}

json audit_json(const store::AuditRecord& a) {
  json changes = json::parse(a.changes, nullptr, false);
  if (changes.is_discarded()) changes = json::object();
  return {{"id", a.id},
          {"at", a.at},
          {"actor_id", or_null(a.actor_id)},
          {"actor_username", a.actor_username},
          {"action", a.action},
          {"target_type", a.target_type},
          {"target_id", or_null(a.target_id)},
          {"target_ref", a.target_ref},
          {"changes", std::move(changes)}};
}

}  // namespace cuffwatch::server::api
