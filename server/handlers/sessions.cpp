// Therapy session records: planned → started → finished | aborted (or planned → aborted), listed per
// patient and by time. The live session (control loop, streaming) attaches to these records later.
#include "api/cursor.hpp"
#include "api/json_body.hpp"
#include "api/representations.hpp"
#include "cuffwatch/common/time_format.hpp"
#include "cuffwatch/store/patient_repository.hpp"
#include "cuffwatch/store/session_repository.hpp"
#include "cuffwatch/store/user_repository.hpp"
#include "handlers/common.hpp"
#include "handlers/handlers.hpp"
#include "handlers/patient_access.hpp"
#include "http/responses.hpp"

namespace cuffwatch::server {

namespace {

std::optional<std::string> checked_time(const std::string& field, const std::optional<std::string>& text) {
  if (!text) return std::nullopt;
  auto t = common::parse_utc(*text);
  if (!t) throw common::invalid_field(field, "'" + field + "' must be an ISO-8601 time with a zone, e.g. 2026-12-14T09:00:00Z");
  return common::format_utc(*t);
}

void check_user_role(store::Connection& c, const std::string& field, std::optional<store::Id> id, const char* role) {
  if (!id) return;
  auto u = store::UserRepository(c).find(*id);
  if (!u || u->role != role || u->disabled)
    throw common::invalid_field(field, "user " + std::to_string(*id) + " is not an active " + role);
}

// The session, if the caller may see its patient (teleoperators: only sessions they operate).
store::SessionRecord visible_session(store::Connection& c, const RequestContext& ctx, store::Id id) {
  auto s = store::SessionRepository(c).find(id);
  if (!s) throw common::not_found("session " + std::to_string(id));
  if (ctx.who().user.role == "teleoperator") {
    if (s->teleoperator_id != ctx.who().user.id) throw common::forbidden("this session is not assigned to you");
  } else {
    visible_patient(c, ctx, s->patient_id);
  }
  return *s;
}

nlohmann::json diff(const store::SessionRecord& a, const store::SessionRecord& b) {
  nlohmann::json c = nlohmann::json::object();
  auto j = [](const auto& v) { return v ? nlohmann::json(*v) : nlohmann::json(nullptr); };
  if (a.status != b.status) c["status"] = {{"from", a.status}, {"to", b.status}};
  if (a.protocol != b.protocol) c["protocol"] = {{"from", a.protocol}, {"to", b.protocol}};
  if (a.notes != b.notes) c["notes"] = {{"changed", true}};  // free text may name the patient
  if (a.scheduled_at != b.scheduled_at) c["scheduled_at"] = {{"from", j(a.scheduled_at)}, {"to", j(b.scheduled_at)}};
  if (a.clinician_id != b.clinician_id) c["clinician_id"] = {{"from", j(a.clinician_id)}, {"to", j(b.clinician_id)}};
  if (a.teleoperator_id != b.teleoperator_id) c["teleoperator_id"] = {{"from", j(a.teleoperator_id)}, {"to", j(b.teleoperator_id)}};
  if (a.archived != b.archived) c["archived"] = {{"from", a.archived}, {"to", b.archived}};
  return c;
}

Response list_sessions(App& app, RequestContext& ctx, std::optional<store::Id> patient) {
  require(ctx, auth::kSessionsRead);
  store::SessionQuery q;
  q.visibility = ctx.who().visibility();
  auto conn = app.pool().acquire();
  if (patient) {
    ctx.allow_query({"status", "from", "to", "archived", "sort", "limit", "cursor"});
    q.patient_id = visible_patient(*conn, ctx, *patient).id;
  } else {
    ctx.allow_query({"patient_id", "status", "from", "to", "archived", "sort", "limit", "cursor"});
    q.patient_id = ctx.query_int("patient_id", 1, INT64_MAX);
  }
  q.status = ctx.query_string("status");
  if (q.status && *q.status != "planned" && *q.status != "started" && *q.status != "finished" && *q.status != "aborted")
    throw common::Error(common::ErrorKind::invalid_input, "invalid_query", "'status' must be planned, started, finished or aborted", "status");
  q.from = ctx.query_time("from");
  q.to = ctx.query_time("to");
  if (auto a = ctx.query_string("archived")) q.archived = *a == "all" ? std::nullopt : ctx.query_bool("archived");
  const std::string sort = ctx.query_string("sort").value_or("-created_at");
  const std::string key = sort[0] == '-' ? sort.substr(1) : sort;
  q.descending = sort[0] == '-';
  if (key == "created_at") q.sort = store::SessionSort::created_at;
  else if (key == "scheduled_at") q.sort = store::SessionSort::scheduled_at;
  else throw common::Error(common::ErrorKind::invalid_input, "invalid_query", "'sort' must be created_at or scheduled_at, optionally with a leading '-'", "sort");
  q.after = ctx.query_cursor("sessions:" + sort);
  q.limit = ctx.query_limit();
  auto page = store::SessionRepository(*conn).list(q);
  return api::page_response(page.items, [](api::JsonWriter& w, const store::SessionRecord& s) { api::write(w, s); }, api::next_cursor(page.next, "sessions:" + sort));
}

Response create_session(App& app, RequestContext& ctx) {
  require(ctx, auth::kSessionsWrite);
  ctx.allow_query({});
  auto body = api::parse_object(ctx.request.body());
  api::JsonObjectReader in(body);
  store::SessionRecord s;
  s.patient_id = in.required_int("patient_id", 1, INT64_MAX);
  s.protocol = in.required_string("protocol", 1, 100);
  s.clinician_id = in.optional_int("clinician_id", 1, INT64_MAX);
  s.teleoperator_id = in.nullable_int("teleoperator_id", 1, INT64_MAX).value;
  s.scheduled_at = checked_time("scheduled_at", in.nullable_string("scheduled_at", 1, 64).value);
  s.notes = in.optional_string("notes", 0, 10000).value_or("");
  in.finish();
  if (!s.clinician_id && ctx.who().user.role == "clinician") s.clinician_id = ctx.who().user.id;
  auto conn = app.pool().acquire();
  store::Transaction tx(*conn);
  try {
    visible_patient(*conn, ctx, s.patient_id);
  } catch (const common::Error& e) {
    if (e.kind() == common::ErrorKind::not_found) throw common::invalid_field("patient_id", e.what());
    throw;
  }
  check_user_role(*conn, "clinician_id", s.clinician_id, "clinician");
  check_user_role(*conn, "teleoperator_id", s.teleoperator_id, "teleoperator");
  s.created_at = s.updated_at = app.now();
  s.id = store::SessionRepository(*conn).insert(s);
  auto p = store::PatientRepository(*conn).find(s.patient_id);
  audit(*conn, app, ctx.who().user.id, {"session.create", "session", s.id, p ? p->pseudonym : "", diff(store::SessionRecord{}, s)});
  tx.commit();
  return api::record_response(http::status::created, s);
}

Response get_session(App& app, RequestContext& ctx) {
  require(ctx, auth::kSessionsRead);
  ctx.allow_query({});
  auto conn = app.pool().acquire();
  return api::record_response(http::status::ok, visible_session(*conn, ctx, ctx.param(0)));
}

// Edits (PATCH), status transitions and archiving share one write path.
enum class Write { edit, start, finish, abort, archive };

Response write_session(App& app, RequestContext& ctx, Write what) {
  require(ctx, what == Write::edit || what == Write::archive ? auth::kSessionsWrite : auth::kSessionsRun);
  ctx.allow_query({});
  std::optional<nlohmann::json> body;
  if (what == Write::edit) body = api::parse_object(ctx.request.body());
  else if (!ctx.request.body().empty()) api::JsonObjectReader(api::parse_object(ctx.request.body())).finish();
  auto conn = app.pool().acquire();
  store::Transaction tx(*conn);
  const store::SessionRecord before = visible_session(*conn, ctx, ctx.param(0));
  store::SessionRecord s = before;
  const std::string now = app.now();
  const char* action = "session.update";
  auto transition = [&](std::initializer_list<const char*> from, const char* to) {
    bool ok = false;
    for (const char* f : from) ok = ok || s.status == f;
    if (!ok) throw common::conflict("a " + s.status + " session cannot become " + to, "status");
    s.status = to;
  };
  switch (what) {
    case Write::edit: {
      api::JsonObjectReader in(*body);
      if (auto p = in.optional_string("protocol", 1, 100)) s.protocol = *p;
      if (auto n = in.optional_string("notes", 0, 10000)) s.notes = *n;
      if (auto sch = in.nullable_string("scheduled_at", 1, 64); sch.present) s.scheduled_at = checked_time("scheduled_at", sch.value);
      if (auto t = in.nullable_int("teleoperator_id", 1, INT64_MAX); t.present) s.teleoperator_id = t.value;
      if (auto c = in.nullable_int("clinician_id", 1, INT64_MAX); c.present) s.clinician_id = c.value;
      auto version = in.optional_int("version", 1, INT64_MAX);
      in.finish();
      if (version && *version != before.version)
        throw common::conflict("the session was changed by someone else (version " + std::to_string(before.version) + "); reload and try again", "version");
      if (s.teleoperator_id != before.teleoperator_id) check_user_role(*conn, "teleoperator_id", s.teleoperator_id, "teleoperator");
      if (s.clinician_id != before.clinician_id) check_user_role(*conn, "clinician_id", s.clinician_id, "clinician");
      break;
    }
    case Write::start: transition({"planned"}, "started"), s.started_at = now, action = "session.start"; break;
    case Write::finish: transition({"started"}, "finished"), s.finished_at = now, action = "session.finish"; break;
    case Write::abort: transition({"planned", "started"}, "aborted"), s.finished_at = now, action = "session.abort"; break;
    case Write::archive: s.archived = true, action = "session.archive"; break;
  }
  const auto changes = diff(before, s);
  if (!changes.empty()) {
    s.updated_at = now;
    if (!store::SessionRepository(*conn).update(s, before.version)) throw common::conflict("the session was changed concurrently; try again");
    s.version = before.version + 1;
    auto p = store::PatientRepository(*conn).find(s.patient_id);
    audit(*conn, app, ctx.who().user.id, {action, "session", s.id, p ? p->pseudonym : "", changes});
  }
  tx.commit();
  return api::record_response(http::status::ok, s);
}

}  // namespace

void register_session_routes(Router& r, App& app) {
  r.add(http::verb::get, "/api/v1/sessions", [&app](RequestContext& c) { return list_sessions(app, c, std::nullopt); });
  r.add(http::verb::get, "/api/v1/patients/{id}/sessions", [&app](RequestContext& c) { return list_sessions(app, c, c.param(0)); });
  r.add(http::verb::post, "/api/v1/sessions", [&app](RequestContext& c) { return create_session(app, c); });
  r.add(http::verb::get, "/api/v1/sessions/{id}", [&app](RequestContext& c) { return get_session(app, c); });
  r.add(http::verb::patch, "/api/v1/sessions/{id}", [&app](RequestContext& c) { return write_session(app, c, Write::edit); });
  r.add(http::verb::post, "/api/v1/sessions/{id}/start", [&app](RequestContext& c) { return write_session(app, c, Write::start); });
  r.add(http::verb::post, "/api/v1/sessions/{id}/finish", [&app](RequestContext& c) { return write_session(app, c, Write::finish); });
  r.add(http::verb::post, "/api/v1/sessions/{id}/abort", [&app](RequestContext& c) { return write_session(app, c, Write::abort); });
  r.add(http::verb::post, "/api/v1/sessions/{id}/archive", [&app](RequestContext& c) { return write_session(app, c, Write::archive); });
}

}  // namespace cuffwatch::server
