#include "api/representations.hpp"

namespace cuffwatch::server::api {

Response raw_json_response(http::status status, std::string body) {
  Response r{status, 11};
  r.set(http::field::content_type, "application/json; charset=utf-8");
  r.body() = std::move(body);
  r.prepare_payload();
  return r;
}

void write(JsonWriter& w, const store::UserRecord& u) {
  w.begin_object()
      .field("id", u.id)
      .field("username", u.username)
      .field("display_name", u.display_name)
      .field("role", u.role)
      .field("disabled", u.disabled)
      .field("created_at", u.created_at)
      .field("updated_at", u.updated_at)
      .end_object();
}

void write_service_token(JsonWriter& w, const store::TokenRecord& t) {
  w.begin_object()
      .field("id", t.id)
      .field("name", t.name)
      .field("role", t.role)
      .field("user_id", t.user_id)
      .field("created_at", t.created_at)
      .field("expires_at", t.expires_at)
      .field("revoked_at", t.revoked_at)
      .end_object();
}

void write(JsonWriter& w, const store::PatientRecord& p) {
  w.begin_object()
      .field("id", p.id)
      .field("pseudonym", p.pseudonym)
      .field("name", p.name)
      .field("date_of_birth", p.date_of_birth)
      .field("sex", p.sex)
      .field("affected_side", p.affected_side);
  w.key("diagnosis")
      .begin_object()
      .field("tendon", p.diagnosis_tendon)
      .field("condition", p.diagnosis_condition)
      .field("surgery_date", p.surgery_date)
      .end_object();
  w.field("notes", p.notes).key("clinician_ids").begin_array();
  for (auto id : p.clinician_ids) w.value(id);
  w.end_array()
      .field("archived", p.archived)
      .field("created_at", p.created_at)
      .field("updated_at", p.updated_at)
      .field("version", p.version)
      .end_object();
}

void write(JsonWriter& w, const store::SessionRecord& s) {
  w.begin_object()
      .field("id", s.id)
      .field("patient_id", s.patient_id)
      .field("clinician_id", s.clinician_id)
      .field("teleoperator_id", s.teleoperator_id)
      .field("status", s.status)
      .field("protocol", s.protocol)
      .field("notes", s.notes)
      .field("scheduled_at", s.scheduled_at)
      .field("started_at", s.started_at)
      .field("finished_at", s.finished_at)
      .field("archived", s.archived)
      .field("created_at", s.created_at)
      .field("updated_at", s.updated_at)
      .field("version", s.version)
      .end_object();
}

void write(JsonWriter& w, const store::AuditRecord& a) {
  w.begin_object()
      .field("id", a.id)
      .field("at", a.at)
      .field("actor_id", a.actor_id)
      .field("actor_username", a.actor_username)
      .field("action", a.action)
      .field("target_type", a.target_type)
      .field("target_id", a.target_id)
      .field("target_ref", a.target_ref);
  w.key("changes").raw(a.changes.empty() ? std::string_view("{}") : std::string_view(a.changes));
  w.end_object();
}

}  // namespace cuffwatch::server::api
