// Musculoskeletal models: list, read, and upload (.osim or the product's .cwmodel.json), plus the shipped
// builtins registered on start. A model is stored once per distinct file (SHA-256 of its bytes) under
// <data_dir>/models/<sha256>.<osim|cwmodel.json>; the file is written (fsync, rename) before its row commits,
// so a crash leaves at worst an orphan file (removed at the next start), never a row without its file.
#include "handlers/models.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>

#include <nlohmann/json.hpp>
#include <pugixml.hpp>

#include "api/cursor.hpp"
#include "api/json_body.hpp"
#include "cuffwatch/common/atomic_file.hpp"
#include "api/representations.hpp"
#include "cuffwatch/common/log.hpp"
#include "cuffwatch/model/model_file.hpp"
#include "cuffwatch/store/model_repository.hpp"
#include "cuffwatch/store/session_repository.hpp"
#include "cuffwatch/strain/vocabulary.hpp"
#include "handlers/common.hpp"
#include "handlers/handlers.hpp"
#include "http/responses.hpp"

namespace cuffwatch::server {

namespace fs = std::filesystem;
using common::Error;
using common::ErrorKind;

namespace {

// As main() resolves it (the process does not change directory).
fs::path data_dir(const App& app) { return fs::absolute(app.config().data_dir); }

const char* extension_of(const std::string& format) { return format == "osim" ? ".osim" : ".cwmodel.json"; }

// What the API shows of a model besides its row: enough to choose one for strain maps without loading it.
nlohmann::json summary_of(const model::Model& m) {
  nlohmann::json bodies = nlohmann::json::array(), coordinates = nlohmann::json::array(), muscles = nlohmann::json::array();
  for (std::size_t i = 1; i < m.bodies.size(); ++i) bodies.push_back(m.bodies[i].name);   // bodies[0] is ground
  for (const auto& c : m.coordinates) coordinates.push_back(c.name);
  for (const auto& mu : m.muscles) muscles.push_back(mu.name);
  nlohmann::json cuff = nlohmann::json::object();
  bool complete = true;
  for (auto e : strain::all_elements) {
    const bool has = m.muscle_index(std::string(strain::name(e))) >= 0;
    cuff[std::string(strain::name(e))] = has;
    complete = complete && has;
  }
  const bool shoulder = m.coordinate_index("plane_elv") >= 0 && m.coordinate_index("shoulder_elv") >= 0 &&
                        m.coordinate_index("axial_rot") >= 0;
  return {{"model_name", m.name},
          {"opensim_version", m.version},
          {"bodies", bodies},
          {"coordinates", coordinates},
          {"muscles", muscles},
          {"rotator_cuff", cuff},
          {"rotator_cuff_complete", complete},
          {"glenohumeral_coordinates", shoulder},
          {"warnings", m.warnings.size()}};
}

void write_model(api::JsonWriter& w, const store::ModelRecord& m, std::optional<store::Id> default_id) {
  w.begin_object()
      .field("id", m.id)
      .field("name", m.name)
      .field("kind", m.kind)
      .field("format", m.format)
      .field("sha256", m.sha256)
      .field("file_name", m.file_name)
      .field("size_bytes", m.size_bytes)
      .field("licence", m.licence)
      .field("attribution", m.attribution)
      .field("uploaded_by", m.uploaded_by)
      .field("created_at", m.created_at)
      .field("archived", m.archived)
      .field("default_for_strain", default_id == m.id);
  w.key("summary").raw(m.summary.empty() ? std::string_view("{}") : std::string_view(m.summary));
  w.end_object();
}

Response model_response(http::status status, const store::ModelRecord& m, std::optional<store::Id> default_id) {
  std::string body;
  api::JsonWriter w(body);
  write_model(w, m, default_id);
  return api::raw_json_response(status, std::move(body));
}

// Either absent or complete (common::write_file_atomically: temporary file beside it, fsync, rename, fsync of the
// folder), in a folder created on first use. Model files are the server's own: readable by its user only.
void write_file_atomically(const fs::path& final_path, const std::string& bytes) {
  std::error_code ec;
  fs::create_directories(final_path.parent_path(), ec);
  if (ec) throw Error(ErrorKind::internal, "storage_error", "cannot create " + final_path.parent_path().string() + ": " + ec.message());
  common::write_file_atomically(final_path, bytes, 0600);
}

std::string read_bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + p.string());
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// The row's file is there (a data dir restored without its files, or a file removed by hand, is repaired from
// the bytes at hand).
void ensure_file(const App& app, const store::ModelRecord& m, const std::string& bytes) {
  const fs::path p = data_dir(app) / m.stored_path;
  std::error_code ec;
  if (fs::exists(p, ec) && fs::file_size(p, ec) == static_cast<std::uintmax_t>(m.size_bytes)) return;
  write_file_atomically(p, bytes);
}

std::size_t first_content(const std::string& text) {
  std::size_t i = text.rfind("\xEF\xBB\xBF", 0) == 0 ? 3 : 0;   // a UTF-8 byte-order mark
  while (i < text.size() && std::isspace(static_cast<unsigned char>(text[i]))) ++i;
  return i;
}

std::string media_type(const Request& req) {
  std::string type(req[http::field::content_type].substr(0, req[http::field::content_type].find(';')));
  while (!type.empty() && (type.back() == ' ' || type.back() == '\t')) type.pop_back();
  for (auto& ch : type) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  return type;
}

Error bad_file(const std::string& code, const std::string& message) { return Error(ErrorKind::invalid_input, code, message); }

// Which format the body is, from its media type and its first character; a body that cannot be a model file at
// all is a 400 (415 for a media type the route does not take was decided before the handler ran).
std::string format_of(const std::string& type, const std::string& body) {
  const std::size_t i = first_content(body);
  const char first = i < body.size() ? body[i] : '\0';
  if (type == "application/json") {
    if (first != '{') throw bad_file("malformed_json", "a .cwmodel.json upload must be a JSON object");
    return "cwmodel";
  }
  if (type == "application/xml" || type == "text/xml") {
    if (first != '<') throw bad_file("malformed_xml", "the body is not an XML document (an .osim file starts with '<')");
    return "osim";
  }
  if (first == '<') return "osim";
  if (first == '{') return "cwmodel";
  throw bad_file("not_a_model_file", "the body is neither an OpenSim .osim (XML) nor a .cwmodel.json (JSON) document");
}

// Well-formedness first, so that "not XML/JSON at all" (400) is told apart from "not a model we can load" (422).
void check_well_formed(const std::string& format, const std::string& body) {
  if (format == "osim") {
    pugi::xml_document doc;
    const auto r = doc.load_buffer(body.data(), body.size(), pugi::parse_default | pugi::parse_ws_pcdata_single);
    if (!r) {
      const auto end = std::min<std::ptrdiff_t>(r.offset, static_cast<std::ptrdiff_t>(body.size()));
      const int line = 1 + static_cast<int>(std::count(body.begin(), body.begin() + end, '\n'));
      throw bad_file("malformed_xml", "the body is not well-formed XML: line " + std::to_string(line) + ": " + r.description());
    }
  } else if (!nlohmann::json::accept(body)) {
    throw bad_file("malformed_json", "the body is not valid JSON");
  }
}

void check_file_name(const std::string& f) {
  bool ok = !f.empty() && f.size() <= 255 && f != "." && f != "..";
  for (unsigned char c : f) ok = ok && c >= 0x20 && c != 0x7F && c != '/' && c != '\\';
  if (!ok) throw Error(ErrorKind::invalid_input, "invalid_query", "'file_name' must be 1 to 255 characters, without '/', '\\' or control characters", "file_name");
}

Response list_models(App& app, RequestContext& ctx) {
  require(ctx, auth::kModelsRead);
  ctx.allow_query({"kind", "archived", "limit", "cursor"});
  store::ModelQuery q;
  q.kind = ctx.query_string("kind");
  if (q.kind && *q.kind != "builtin" && *q.kind != "uploaded")
    throw Error(ErrorKind::invalid_input, "invalid_query", "'kind' must be builtin or uploaded", "kind");
  if (auto a = ctx.query_string("archived")) q.archived = *a == "all" ? std::nullopt : ctx.query_bool("archived");
  q.after = ctx.query_cursor("models");
  q.limit = ctx.query_limit();
  auto conn = app.pool().acquire();
  auto page = store::ModelRepository(*conn).list(q);
  const auto default_id = default_strain_model_id(*conn);
  return api::page_response(page.items, [&](api::JsonWriter& w, const store::ModelRecord& m) { write_model(w, m, default_id); },
                            api::next_cursor(page.next, "models"));
}

Response get_model(App& app, RequestContext& ctx) {
  require(ctx, auth::kModelsRead);
  ctx.allow_query({});
  auto conn = app.pool().acquire();
  auto m = store::ModelRepository(*conn).find(ctx.param(0));
  if (!m) throw common::not_found("model " + std::to_string(ctx.param(0)));
  return model_response(http::status::ok, *m, default_strain_model_id(*conn));
}

Response upload_model(App& app, RequestContext& ctx) {
  require(ctx, auth::kModelsWrite);
  ctx.allow_query({"name", "file_name", "licence", "attribution"});
  const std::string& body = ctx.request.body();
  if (body.empty()) throw bad_file("missing_body", "send the model file as the request body");
  if (!api::valid_utf8(body)) throw bad_file("invalid_encoding", "the model file must be UTF-8 text");
  const std::string format = format_of(media_type(ctx.request), body);
  const auto name_q = ctx.query_string("name", 200), file_q = ctx.query_string("file_name", 255);
  const auto licence_q = ctx.query_string("licence", 200), attribution_q = ctx.query_string("attribution", 2000);
  if (file_q) check_file_name(*file_q);
  for (const auto& [key, v] : {std::pair{"name", name_q}, {"licence", licence_q}, {"attribution", attribution_q}})
    if (v) {
      if (v->empty()) throw Error(ErrorKind::invalid_input, "invalid_query", "'" + std::string(key) + "' must not be empty", key);
      api::check_text(key, *v);
    }
  if (format == "cwmodel" && (licence_q || attribution_q))
    throw Error(ErrorKind::invalid_input, "invalid_query",
                "a .cwmodel.json file carries its own licence and attribution in its header", licence_q ? "licence" : "attribution");
  check_well_formed(format, body);

  // Loading is the validation: what loads here computes (the readers check every reference and number).
  const std::string source = file_q.value_or(format == "osim" ? "upload.osim" : "upload.cwmodel.json");
  model::ModelFile loaded;
  try {
    loaded = model::load_model_string(body, source);
    if (format == "cwmodel" && !loaded.header) throw model::ModelError(source + ": the file has no header (licence, attribution)");
  } catch (const model::ModelError& e) {
    return error_response(http::status::unprocessable_entity, "invalid_model", e.what());
  }

  store::ModelRecord m;
  m.kind = "uploaded";
  m.format = format;
  m.sha256 = model::sha256_hex(body);
  m.name = name_q.value_or(loaded.model.name.empty() ? source : loaded.model.name);
  if (m.name.size() > 200) {   // a model's own name can be long: cut on a UTF-8 character boundary
    std::size_t n = 200;
    while (n > 0 && (static_cast<unsigned char>(m.name[n]) & 0xC0) == 0x80) --n;
    m.name.resize(n);
  }
  m.file_name = file_q.value_or((loaded.model.name.empty() ? std::string("model") : loaded.model.name) + extension_of(format));
  m.stored_path = "models/" + m.sha256 + extension_of(format);
  m.size_bytes = static_cast<std::int64_t>(body.size());
  if (loaded.header) {
    m.licence = loaded.header->licence;
    m.attribution = loaded.header->attribution;
  } else {
    m.licence = licence_q.value_or("unknown");
    m.attribution = attribution_q.value_or("unknown — supplied by " + ctx.who().user.username);
  }
  m.summary = summary_of(loaded.model).dump();
  m.uploaded_by = ctx.who().user.id;
  m.created_at = app.now();

  auto conn = app.pool().acquire();
  store::ModelRepository repo(*conn);
  // The same file again is the same model (whoever sent it, whatever it is called now).
  if (auto existing = repo.find_by_sha256(m.sha256)) {
    ensure_file(app, *existing, body);
    return model_response(http::status::ok, *existing, default_strain_model_id(*conn));
  }
  const fs::path file = data_dir(app) / m.stored_path;
  write_file_atomically(file, body);
  try {
    store::Transaction tx(*conn);
    if (auto raced = repo.find_by_sha256(m.sha256)) {   // uploaded concurrently: that row holds the same file
      tx.commit();
      return model_response(http::status::ok, *raced, default_strain_model_id(*conn));
    }
    m.id = repo.insert(m);
    nlohmann::json changes = {{"name", {{"to", m.name}}}, {"format", {{"to", m.format}}}, {"sha256", {{"to", m.sha256}}},
                              {"licence", {{"to", m.licence}}}};
    audit(*conn, app, ctx.who().user.id, {"model.upload", "model", m.id, m.name, changes});
    tx.commit();
  } catch (...) {
    // No row refers to the file: remove it (a row committed by a concurrent upload of the same bytes keeps it).
    try {
      if (!store::ModelRepository(*conn).find_by_sha256(m.sha256)) fs::remove(file);
    } catch (...) {
    }
    throw;
  }
  return model_response(http::status::created, m, default_strain_model_id(*conn));
}

// Before the server listens no upload is in flight, so a temporary file, or a model file no row names, was left
// by a crash between writing the file and committing its row: nobody was told it was stored. Remove them.
void remove_orphans(const App& app, store::ModelRepository& repo) {
  const fs::path dir = data_dir(app) / "models";
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return;
  std::vector<fs::path> orphans;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string n = entry.path().filename().string();
    // common::write_file_atomically's temporary files ("<name>.tmp.<pid>.<n>.<r>"), and those of earlier versions.
    const bool temporary = n.find(".tmp.") != std::string::npos || (n.rfind(".upload-", 0) == 0 && n.ends_with(".tmp"));
    const auto dot = n.find('.');
    const bool model_file = dot == 64 && (n.substr(dot) == ".osim" || n.substr(dot) == ".cwmodel.json");
    if (temporary || (model_file && !repo.find_by_sha256(n.substr(0, 64)))) orphans.push_back(entry.path());
  }
  for (const auto& p : orphans) {
    fs::remove(p, ec);
    common::log_warn("removed a model file no row refers to (left by an interrupted upload)", {{"file", p.filename().string()}});
  }
}

}  // namespace

std::optional<store::Id> default_strain_model_id(store::Connection& conn) {
  for (const auto& m : store::ModelRepository(conn).builtins_named(kDefaultStrainModelFile))
    if (!m.archived) return m.id;
  return std::nullopt;
}

std::vector<std::string> missing_cuff_elements(const store::ModelRecord& m) {
  const auto s = nlohmann::json::parse(m.summary, nullptr, false);
  std::vector<std::string> missing;
  for (auto e : strain::all_elements) {
    const std::string n(strain::name(e));
    const bool has = s.is_object() && s.contains("rotator_cuff") && s["rotator_cuff"].is_object() &&
                     s["rotator_cuff"].value(n, false);
    if (!has) missing.push_back(n);
  }
  return missing;
}

void register_builtin_models(App& app) {
  const auto& configured = app.config().models.builtin_dir;
  const fs::path dir = configured.empty() ? fs::path(CUFFWATCH_MODELS_DIR) : fs::path(configured);
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    if (!configured.empty())
      throw std::runtime_error("models.builtin_dir: " + dir.string() + " is not a folder");
    common::log_warn("no builtin models: the compiled-in folder is missing", {{"folder", dir.string()}});
    return;
  }
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(dir)) {
    const std::string n = entry.path().filename().string();
    if (entry.is_regular_file() && n.size() > 13 && n.ends_with(".cwmodel.json")) files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());
  auto conn = app.pool().acquire();
  store::ModelRepository repo(*conn);
  remove_orphans(app, repo);
  for (const auto& path : files) {
    const std::string bytes = read_bytes(path);
    const std::string sha = model::sha256_hex(bytes);
    if (auto existing = repo.find_by_sha256(sha)) {
      ensure_file(app, *existing, bytes);
      continue;
    }
    // A shipped file that does not load is a broken installation: refuse to start, naming the file.
    const model::ModelFile loaded = model::load_model_string(bytes, path.string());
    if (!loaded.header) throw std::runtime_error(path.string() + ": a shipped model file needs its header (licence, attribution)");
    store::ModelRecord m;
    m.kind = "builtin";
    m.format = "cwmodel";
    m.sha256 = sha;
    m.name = loaded.model.name;
    m.file_name = path.filename().string();
    m.stored_path = "models/" + sha + ".cwmodel.json";
    m.size_bytes = static_cast<std::int64_t>(bytes.size());
    m.licence = loaded.header->licence;
    m.attribution = loaded.header->attribution;
    m.summary = summary_of(loaded.model).dump();
    m.created_at = app.now();
    write_file_atomically(data_dir(app) / m.stored_path, bytes);
    store::Transaction tx(*conn);
    // A regenerated shipped file replaces its older version as the builtin of that name; the old row stays
    // (map sets and settings may refer to it), archived.
    for (const auto& old : repo.builtins_named(m.file_name))
      if (!old.archived) repo.set_archived(old.id, true);
    m.id = repo.insert(m);
    audit(*conn, app, std::nullopt,
          {"model.register", "model", m.id, m.name, {{"file_name", {{"to", m.file_name}}}, {"sha256", {{"to", m.sha256}}}}});
    tx.commit();
    common::log_info("builtin model registered", {{"id", m.id}, {"file", m.file_name}});
  }
}

void register_model_routes(Router& r, App& app) {
  r.add(http::verb::get, "/api/v1/models", [&app](RequestContext& c) { return list_models(app, c); });
  r.add(http::verb::get, "/api/v1/models/{id}", [&app](RequestContext& c) { return get_model(app, c); });
  auto& upload = r.add(http::verb::post, "/api/v1/models", [&app](RequestContext& c) { return upload_model(app, c); });
  upload.blocking = true;   // parsing and loading a model takes tens of milliseconds
  upload.media_types = {"application/xml", "text/xml", "application/octet-stream", "application/json"};
  upload.body_limit_bytes = static_cast<std::uint64_t>(app.config().models.upload_limit_bytes);
}

}  // namespace cuffwatch::server
