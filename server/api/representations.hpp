// How each stored record looks in the API (the JSON shapes of docs/api.md), written straight into a
// response body with JsonWriter; lists share one page envelope {"items": [...], "next_cursor": ...}.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "api/json_writer.hpp"
#include "cuffwatch/store/records.hpp"
#include "http/types.hpp"

namespace cuffwatch::server::api {

// Each writes one object; `extra` lets a caller append fields before the object closes.
void write(JsonWriter& w, const store::UserRecord& u);
void write_service_token(JsonWriter& w, const store::TokenRecord& t);
void write(JsonWriter& w, const store::PatientRecord& p);
void write(JsonWriter& w, const store::SessionRecord& s);
void write(JsonWriter& w, const store::AuditRecord& a);

// A 200/201 response holding one record.
template <class T>
Response record_response(http::status status, const T& record);

template <class T, class F>
Response page_response(const std::vector<T>& items, F&& write_item, const std::optional<std::string>& next_cursor);

Response raw_json_response(http::status status, std::string body);

template <class T>
Response record_response(http::status status, const T& record) {
  std::string body;
  JsonWriter w(body);
  write(w, record);
  return raw_json_response(status, std::move(body));
}

template <class T, class F>
Response page_response(const std::vector<T>& items, F&& write_item, const std::optional<std::string>& next_cursor) {
  std::string body;
  body.reserve(256 + items.size() * 400);
  JsonWriter w(body);
  w.begin_object().key("items").begin_array();
  for (const auto& i : items) write_item(w, i);
  w.end_array().field("next_cursor", next_cursor).end_object();
  return raw_json_response(http::status::ok, std::move(body));
}

}  // namespace cuffwatch::server::api
