// Therapy session records (planned, started, finished, aborted), listed per patient or by time,
// filtered by who is asking (Visibility). Live sessions add their recordings beside these rows later.
#pragma once

#include "cuffwatch/store/database.hpp"
#include "cuffwatch/store/records.hpp"

namespace cuffwatch::store {

enum class SessionSort { created_at, scheduled_at };

struct SessionQuery {
  Visibility visibility;
  std::optional<Id> patient_id;
  std::optional<std::string> status;
  std::optional<std::string> from, to;   // on COALESCE(scheduled_at, created_at), inclusive from, exclusive to
  std::optional<bool> archived = false;
  SessionSort sort = SessionSort::created_at;
  bool descending = true;
  std::optional<Keyset> after;
  int limit = 50;
};

class SessionRepository {
 public:
  explicit SessionRepository(Connection& c) : c_(c) {}

  Id insert(const SessionRecord& s);
  bool update(const SessionRecord& s, std::int64_t expected_version);
  std::optional<SessionRecord> find(Id id);
  Page<SessionRecord> list(const SessionQuery& q);
  std::int64_t count();

  static std::string sort_key(const SessionRecord& s, SessionSort sort);

 private:
  Connection& c_;
};

class AuditRepository {
 public:
  explicit AuditRepository(Connection& c) : c_(c) {}

  Id append(const AuditRecord& a);
  struct Filter {
    std::optional<Id> actor_id, target_id;
    std::optional<std::string> target_type, action, from, to;
  };
  // Newest first; the keyset is the last id returned.
  Page<AuditRecord> list(const Filter& f, const std::optional<Keyset>& after, int limit);
  std::int64_t count();

 private:
  Connection& c_;
};

}  // namespace cuffwatch::store
