// Building responses: JSON bodies, the JSON error body of DESIGN.md §3 with its HTTP status, and the
// headers every response carries (security headers from the first page on; CORS stays closed).
#pragma once

#include <nlohmann/json.hpp>

#include "cuffwatch/common/error.hpp"
#include "http/types.hpp"

namespace cuffwatch::server {

Response json_response(http::status status, const nlohmann::json& body, unsigned version = 11);
Response no_content(unsigned version = 11);
Response error_response(http::status status, const std::string& code, const std::string& message, const std::string& field = {},
                        unsigned version = 11);
Response error_response(const common::Error& e, unsigned version = 11);
http::status status_of(common::ErrorKind kind);

// Security headers on every response; `api` adds Cache-Control: no-store.
void add_security_headers(Response& r, bool api);

}  // namespace cuffwatch::server
