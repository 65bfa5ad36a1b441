// How each stored record looks in the API (the JSON shapes of docs/api.md).
#pragma once

#include <nlohmann/json.hpp>

#include "cuffwatch/store/records.hpp"

namespace cuffwatch::server::api {

nlohmann::json user_json(const store::UserRecord& u);
nlohmann::json service_token_json(const store::TokenRecord& t);
nlohmann::json patient_json(const store::PatientRecord& p);
nlohmann::json session_json(const store::SessionRecord& s);
nlohmann::json audit_json(const store::AuditRecord& a);

template <class T, class F>
nlohmann::json page_json(const std::vector<T>& items, F&& to_json, const std::optional<std::string>& next_cursor) {
  nlohmann::json arr = nlohmann::json::array();
  for (const auto& i : items) arr.push_back(to_json(i));
  return {{"items", std::move(arr)}, {"next_cursor", next_cursor ? nlohmann::json(*next_cursor) : nlohmann::json(nullptr)}};
}

}  // namespace cuffwatch::server::api
