#include "http/responses.hpp"

namespace cuffwatch::server {

namespace {
constexpr const char* kCsp =
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; connect-src 'self'; "
    "font-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'";
}

void add_security_headers(Response& r, bool api) {
  r.set(http::field::server, "cuffwatch");
  r.set("Content-Security-Policy", kCsp);
  r.set("X-Content-Type-Options", "nosniff");
  r.set("X-Frame-Options", "DENY");
  r.set("Referrer-Policy", "no-referrer");
  r.set("Cross-Origin-Opener-Policy", "same-origin");
  r.set("Cross-Origin-Resource-Policy", "same-origin");
  r.set("Permissions-Policy", "camera=(), microphone=(), geolocation=(), payment=()");
  if (api) r.set(http::field::cache_control, "no-store");
}

Response json_response(http::status status, const nlohmann::json& body, unsigned version) {
  Response r{status, version};
  r.set(http::field::content_type, "application/json; charset=utf-8");
  r.body() = body.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  r.prepare_payload();
  return r;
}

Response no_content(unsigned version) {
  Response r{http::status::no_content, version};
  r.prepare_payload();
  return r;
}

http::status status_of(common::ErrorKind kind) {
  using common::ErrorKind;
  switch (kind) {
    case ErrorKind::invalid_input: return http::status::bad_request;
    case ErrorKind::unauthorized: return http::status::unauthorized;
    case ErrorKind::forbidden: return http::status::forbidden;
    case ErrorKind::not_found: return http::status::not_found;
    case ErrorKind::conflict: return http::status::conflict;
    case ErrorKind::too_large: return http::status::payload_too_large;
    case ErrorKind::unsupported_media_type: return http::status::unsupported_media_type;
    case ErrorKind::unavailable: return http::status::service_unavailable;
    case ErrorKind::internal: return http::status::internal_server_error;
  }
  return http::status::internal_server_error;
}

Response error_response(http::status status, const std::string& code, const std::string& message, const std::string& field,
                        unsigned version) {
  nlohmann::json err = {{"code", code}, {"message", message}};
  if (!field.empty()) err["field"] = field;
  return json_response(status, {{"error", err}}, version);
}

Response error_response(const common::Error& e, unsigned version) {
  return error_response(status_of(e.kind()), e.code(), e.what(), e.field(), version);
}

}  // namespace cuffwatch::server
