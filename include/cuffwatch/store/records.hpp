// The stored aggregates as plain structs (one per table family), shared by the repositories and the API.
// Times are ISO-8601 UTC strings as stored; dates are YYYY-MM-DD.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace cuffwatch::store {

using Id = std::int64_t;

struct UserRecord {
  Id id = 0;
  std::string username;
  std::string display_name;
  std::string role;            // admin | clinician | teleoperator | device
  std::string password_hash;   // argon2id, libsodium's encoded form
  bool disabled = false;
  std::string created_at, updated_at;
};

struct TokenRecord {
  Id id = 0;
  std::string token_hash;      // hash of the secret; the secret itself is never stored
  std::string kind;            // session | service
  Id user_id = 0;
  std::string role;            // the role the token is scoped to
  std::string name;
  std::string created_at;
  std::optional<std::string> expires_at, revoked_at;
};

struct PatientRecord {
  Id id = 0;
  std::string pseudonym;
  std::string name;
  std::string date_of_birth;
  std::string sex;
  std::string affected_side;
  std::string diagnosis_tendon = "none";
  std::string diagnosis_condition = "intact";
  std::optional<std::string> surgery_date;
  std::string notes;
  std::vector<Id> clinician_ids;
  bool archived = false;
  std::string created_at, updated_at;
  std::int64_t version = 1;
};

struct SessionRecord {
  Id id = 0;
  Id patient_id = 0;
  std::optional<Id> clinician_id, teleoperator_id;
  std::string status = "planned";   // planned | started | finished | aborted
  std::string protocol;
  std::string notes;
  std::optional<std::string> scheduled_at, started_at, finished_at;
  bool archived = false;
  std::string created_at, updated_at;
  std::int64_t version = 1;
};

struct AuditRecord {
  Id id = 0;
  std::string at;
  std::optional<Id> actor_id;
  std::string actor_username;      // filled on read
  std::string action;              // e.g. patient.update
  std::string target_type;         // user | token | patient | session
  std::optional<Id> target_id;
  std::string target_ref;          // pseudonym for patients, username for users; never personal data
  std::string changes = "{}";      // JSON object
};

struct ModelRecord {
  Id id = 0;
  std::string name;
  std::string kind = "uploaded";   // builtin | uploaded
  std::string format;              // osim | cwmodel
  std::string sha256;              // of the file's bytes, 64 lower-case hex digits
  std::string file_name;           // as uploaded (or shipped)
  std::string stored_path;         // relative to the data dir
  std::int64_t size_bytes = 0;
  std::string licence, attribution;
  std::string summary = "{}";      // JSON object
  std::optional<Id> uploaded_by;   // null for builtin models
  std::string created_at;
  bool archived = false;
};

struct MapSetRecord {
  Id id = 0;
  Id model_id = 0;
  std::string cache_key;           // 64 lower-case hex digits
  std::string kind = "passive";    // passive | active
  std::string spec = "{}";         // JSON object
  std::string status = "queued";   // queued | building | ready | failed | cancelled | interrupted
  std::optional<std::string> error;
  std::optional<Id> created_by;
  std::string created_at;
  std::optional<std::string> started_at, finished_at;
  std::string directory;           // relative to the data dir
};

struct StrainSettingsRecord {
  Id patient_id = 0;
  std::optional<Id> model_id;      // null: the default model
  std::string thresholds = "{}";   // JSON object per tendon {unsafe, damped}
  std::string multipliers = "{}";  // JSON object per tendon
  std::string updated_at;
  std::int64_t version = 1;
};

// Keyset pagination: the sort key and id of the last row a page returned.
struct Keyset {
  std::string key;
  Id id = 0;
};

// Who is asking decides which patients and sessions a query can see.
struct Visibility {
  enum class Scope { all, clinician, teleoperator, none } scope = Scope::all;
  Id user_id = 0;
};

template <class T>
struct Page {
  std::vector<T> items;
  std::optional<Keyset> next;   // present when there may be more rows
};

// Lists query one row more than they return: if it came, drop it and point the next page at the last row kept.
template <class T, class KeyOf>
Page<T> make_page(std::vector<T> rows, int limit, KeyOf&& key_of) {
  Page<T> page;
  if (static_cast<int>(rows.size()) > limit) {
    rows.resize(static_cast<std::size_t>(limit));
    page.next = Keyset{key_of(rows.back()), rows.back().id};
  }
  page.items = std::move(rows);
  return page;
}

}  // namespace cuffwatch::store
