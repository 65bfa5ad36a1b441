// Patient records: list (search, filters, sort, cursor), create, read, update, archive. Clinicians see
// the patients assigned to them; teleoperators see (read-only) the patients of sessions they operate.
#include "api/cursor.hpp"
#include "api/json_body.hpp"
#include "api/representations.hpp"
#include "cuffwatch/common/time_format.hpp"
#include "cuffwatch/store/patient_repository.hpp"
#include "cuffwatch/store/user_repository.hpp"
#include "handlers/common.hpp"
#include "handlers/handlers.hpp"
#include "handlers/patient_access.hpp"
#include "http/responses.hpp"

namespace cuffwatch::server {

namespace {

const std::initializer_list<std::string_view> kSex = {"female", "male", "other", "unknown"};
const std::initializer_list<std::string_view> kSide = {"left", "right", "both"};
const std::initializer_list<std::string_view> kTendon = {"supraspinatus", "infraspinatus", "subscapularis", "teres_minor",
                                                            "multiple", "none"};
const std::initializer_list<std::string_view> kCondition = {"intact", "tendinopathy", "partial_tear", "full_tear", "repaired"};

void check_pseudonym(const std::string& p) {
  bool ok = !p.empty() && p.size() <= 32;
  for (char c : p) ok = ok && (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_');
  if (!ok) throw common::invalid_field("pseudonym", "'pseudonym' must be 1 to 32 characters of A-Z, a-z, 0-9, '-' or '_'");
}

std::string checked_date(const App& app, const std::string& field, const std::string& text, bool not_future) {
  auto d = common::parse_date(text);
  if (!d) throw common::invalid_field(field, "'" + field + "' must be a date YYYY-MM-DD");
  if (*d < common::CalendarDate{1900, 1, 1}) throw common::invalid_field(field, "'" + field + "' must be after 1900-01-01");
  if (not_future && *d > common::utc_date(app.clock().now()))
    throw common::invalid_field(field, "'" + field + "' must not be in the future");
  return common::format_date(*d);
}

void check_clinicians(store::Connection& c, const std::vector<store::Id>& ids) {
  store::UserRepository users(c);
  for (auto id : ids) {
    auto u = users.find(id);
    if (!u || u->role != "clinician")
      throw common::invalid_field("clinician_ids", "user " + std::to_string(id) + " is not a clinician");
  }
}

// Applies the body's fields to `p`; on create every required field must be present.
void read_patient_fields(const App& app, api::JsonObjectReader& in, store::PatientRecord& p, bool create) {
  auto pseudonym = create ? std::optional(in.required_string("pseudonym", 1, 32)) : in.optional_string("pseudonym", 1, 32);
  auto name = create ? std::optional(in.required_string("name", 1, 200)) : in.optional_string("name", 1, 200);
  auto dob = create ? std::optional(in.required_string("date_of_birth", 1, 10)) : in.optional_string("date_of_birth", 1, 10);
  auto sex = create ? std::optional(in.required_enum("sex", kSex)) : in.optional_enum("sex", kSex);
  auto side = create ? std::optional(in.required_enum("affected_side", kSide)) : in.optional_enum("affected_side", kSide);
  if (pseudonym) check_pseudonym(*pseudonym), p.pseudonym = *pseudonym;
  if (name) p.name = *name;
  if (dob) p.date_of_birth = checked_date(app, "date_of_birth", *dob, true);
  if (sex) p.sex = *sex;
  if (side) p.affected_side = *side;
  if (auto d = in.optional_object("diagnosis")) {
    if (auto t = d->optional_enum("tendon", kTendon)) p.diagnosis_tendon = *t;
    if (auto c = d->optional_enum("condition", kCondition)) p.diagnosis_condition = *c;
    auto s = d->nullable_string("surgery_date", 1, 10);
    if (s.present) p.surgery_date = s.value ? std::optional(checked_date(app, "diagnosis.surgery_date", *s.value, false)) : std::nullopt;
    d->finish();
  }
  if (auto n = in.optional_string("notes", 0, 10000)) p.notes = *n;
  if (auto ids = in.optional_id_array("clinician_ids", 50)) {
    std::sort(ids->begin(), ids->end());
    ids->erase(std::unique(ids->begin(), ids->end()), ids->end());
    p.clinician_ids = *ids;
  }
}

// Audit changes: values only for fields that carry no personal data.
nlohmann::json diff(const store::PatientRecord& a, const store::PatientRecord& b) {
  nlohmann::json c = nlohmann::json::object();
  auto personal = [&](const char* f, bool changed) {
    if (changed) c[f] = {{"changed", true}};
  };
  if (a.pseudonym != b.pseudonym) c["pseudonym"] = {{"from", a.pseudonym}, {"to", b.pseudonym}};
  personal("name", a.name != b.name);
  personal("date_of_birth", a.date_of_birth != b.date_of_birth);
  personal("sex", a.sex != b.sex);
  personal("affected_side", a.affected_side != b.affected_side);
  personal("diagnosis.tendon", a.diagnosis_tendon != b.diagnosis_tendon);
  personal("diagnosis.condition", a.diagnosis_condition != b.diagnosis_condition);
  personal("diagnosis.surgery_date", a.surgery_date != b.surgery_date);
  personal("notes", a.notes != b.notes);
  if (a.clinician_ids != b.clinician_ids) c["clinician_ids"] = {{"from", a.clinician_ids}, {"to", b.clinician_ids}};
  if (a.archived != b.archived) c["archived"] = {{"from", a.archived}, {"to", b.archived}};
  return c;
}

Response list_patients(App& app, RequestContext& ctx) {
  require(ctx, auth::kPatientsRead);
  ctx.allow_query({"q", "archived", "clinician_id", "sort", "limit", "cursor"});
  store::PatientQuery q;
  q.visibility = ctx.who().visibility();
  if (auto s = ctx.query_string("q"); s && !s->empty()) q.search = *s;
  if (auto a = ctx.query_string("archived")) {
    if (*a == "all") q.archived = std::nullopt;
    else q.archived = ctx.query_bool("archived");
  }
  q.clinician_id = ctx.query_int("clinician_id", 1, INT64_MAX);
  const std::string sort = ctx.query_string("sort").value_or("pseudonym");
  const std::string key = sort[0] == '-' ? sort.substr(1) : sort;
  q.descending = sort[0] == '-';
  if (key == "pseudonym") q.sort = store::PatientSort::pseudonym;
  else if (key == "name") q.sort = store::PatientSort::name;
  else if (key == "created_at") q.sort = store::PatientSort::created_at;
  else throw common::Error(common::ErrorKind::invalid_input, "invalid_query", "'sort' must be pseudonym, name or created_at, optionally with a leading '-'", "sort");
  q.after = ctx.query_cursor("patients:" + sort);
  q.limit = ctx.query_limit();
  auto conn = app.pool().acquire();
  auto page = store::PatientRepository(*conn).list(q);
  return api::page_response(page.items, [](api::JsonWriter& w, const store::PatientRecord& p) { api::write(w, p); }, api::next_cursor(page.next, "patients:" + sort));
}

Response create_patient(App& app, RequestContext& ctx) {
  require(ctx, auth::kPatientsWrite);
  ctx.allow_query({});
  auto body = api::parse_object(ctx.request.body());
  api::JsonObjectReader in(body);
  store::PatientRecord p;
  read_patient_fields(app, in, p, true);
  in.finish();
  if (ctx.who().user.role == "clinician" &&
      std::find(p.clinician_ids.begin(), p.clinician_ids.end(), ctx.who().user.id) == p.clinician_ids.end()) {
    p.clinician_ids.push_back(ctx.who().user.id);
    std::sort(p.clinician_ids.begin(), p.clinician_ids.end());
  }
  p.created_at = p.updated_at = app.now();
  auto conn = app.pool().acquire();
  store::Transaction tx(*conn);
  check_clinicians(*conn, p.clinician_ids);
  p.id = store::PatientRepository(*conn).insert(p);
  audit(*conn, app, ctx.who().user.id, {"patient.create", "patient", p.id, p.pseudonym, diff(store::PatientRecord{}, p)});
  tx.commit();
  return api::record_response(http::status::created, p);
}

Response get_patient(App& app, RequestContext& ctx) {
  require(ctx, auth::kPatientsRead);
  ctx.allow_query({});
  auto conn = app.pool().acquire();
  return api::record_response(http::status::ok, visible_patient(*conn, ctx, ctx.param(0)));
}

Response write_patient(App& app, RequestContext& ctx, const char* action, std::optional<bool> archive) {
  require(ctx, auth::kPatientsWrite);
  ctx.allow_query({});
  std::optional<nlohmann::json> body;
  std::optional<std::int64_t> expected_version;
  if (!archive) body = api::parse_object(ctx.request.body());
  else if (!ctx.request.body().empty()) api::JsonObjectReader(api::parse_object(ctx.request.body())).finish();
  auto conn = app.pool().acquire();
  store::Transaction tx(*conn);
  const store::PatientRecord before = visible_patient(*conn, ctx, ctx.param(0));
  store::PatientRecord p = before;
  if (body) {
    api::JsonObjectReader in(*body);
    read_patient_fields(app, in, p, false);
    expected_version = in.optional_int("version", 1, INT64_MAX);
    in.finish();
    if (expected_version && *expected_version != before.version)
      throw common::conflict("the patient was changed by someone else (version " + std::to_string(before.version) +
                                 "); reload and try again",
                             "version");
    if (p.clinician_ids != before.clinician_ids) check_clinicians(*conn, p.clinician_ids);
  } else {
    p.archived = *archive;
  }
  const auto changes = diff(before, p);
  if (!changes.empty()) {
    p.updated_at = app.now();
    if (!store::PatientRepository(*conn).update(p, before.version)) throw common::conflict("the patient was changed concurrently; try again");
    p.version = before.version + 1;
    audit(*conn, app, ctx.who().user.id, {action, "patient", p.id, p.pseudonym, changes});
  }
  tx.commit();
  return api::record_response(http::status::ok, p);
}

}  // namespace

store::PatientRecord visible_patient(store::Connection& conn, const RequestContext& ctx, store::Id id) {
  store::PatientRepository repo(conn);
  auto p = repo.find(id);
  if (!p) throw common::not_found("patient " + std::to_string(id));
  if (!repo.visible(id, ctx.who().visibility())) throw common::forbidden("this patient is not assigned to you");
  return *p;
}

void register_patient_routes(Router& r, App& app) {
  r.add(http::verb::get, "/api/v1/patients", [&app](RequestContext& c) { return list_patients(app, c); });
  r.add(http::verb::post, "/api/v1/patients", [&app](RequestContext& c) { return create_patient(app, c); });
  r.add(http::verb::get, "/api/v1/patients/{id}", [&app](RequestContext& c) { return get_patient(app, c); });
  r.add(http::verb::patch, "/api/v1/patients/{id}", [&app](RequestContext& c) { return write_patient(app, c, "patient.update", std::nullopt); });
  r.add(http::verb::post, "/api/v1/patients/{id}/archive", [&app](RequestContext& c) { return write_patient(app, c, "patient.archive", true); });
  r.add(http::verb::post, "/api/v1/patients/{id}/unarchive", [&app](RequestContext& c) { return write_patient(app, c, "patient.unarchive", false); });
}

}  // namespace cuffwatch::server
