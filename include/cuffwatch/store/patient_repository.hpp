// Patient records and their assigned clinicians; lists are filtered by who is asking (Visibility).
#pragma once

#include "cuffwatch/store/database.hpp"
#include "cuffwatch/store/records.hpp"

namespace cuffwatch::store {

enum class PatientSort { pseudonym, name, created_at };

struct PatientQuery {
  Visibility visibility;
  std::optional<std::string> search;        // substring of pseudonym or name, case-insensitive (ASCII folding)
  std::optional<bool> archived = false;     // nullopt: both
  std::optional<Id> clinician_id;
  PatientSort sort = PatientSort::pseudonym;
  bool descending = false;
  std::optional<Keyset> after;
  int limit = 50;
};

class PatientRepository {
 public:
  explicit PatientRepository(Connection& c) : c_(c) {}

  // Throws common::Error{conflict} when the pseudonym is taken. Returns the new id.
  Id insert(const PatientRecord& p);
  // Writes every field and the assignments; bumps version. False when `expected_version` no longer matches.
  bool update(const PatientRecord& p, std::int64_t expected_version);
  std::optional<PatientRecord> find(Id id);
  bool visible(Id id, const Visibility& v);
  Page<PatientRecord> list(const PatientQuery& q);
  std::int64_t count();

  static std::string sort_key(const PatientRecord& p, PatientSort sort);

 private:
  void write_assignments(Id patient_id, const std::vector<Id>& clinician_ids);
  void load_assignments(std::vector<PatientRecord>& patients);
  Connection& c_;
};

}  // namespace cuffwatch::store
