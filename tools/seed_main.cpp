// cuffwatch-seed DB --patients N [--prefix P] [--clinician USERNAME]: adds N synthetic patients (pseudonyms
// P00001…) in one transaction, with their audit rows, to an existing cuffwatch database (the server may run).
#include <cstdio>
#include <cstdlib>
#include <string>

#include "cuffwatch/common/time_format.hpp"
#include "cuffwatch/store/migrations.hpp"
#include "cuffwatch/store/patient_repository.hpp"
#include "cuffwatch/store/session_repository.hpp"
#include "cuffwatch/store/user_repository.hpp"

using namespace cuffwatch;

int main(int argc, char** argv) {
  if (argc < 4 || std::string(argv[2]) != "--patients") {
    std::fprintf(stderr, "usage: cuffwatch-seed DB --patients N [--prefix P] [--clinician USERNAME]\n");
    return 2;
  }
  const std::string db = argv[1];
  const long n = std::strtol(argv[3], nullptr, 10);
  std::string prefix = "SEED-", clinician;
  for (int i = 4; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--prefix") prefix = argv[i + 1];
    else if (a == "--clinician") clinician = argv[i + 1];
    else return std::fprintf(stderr, "unknown option %s\n", a.c_str()), 2;
  }
  if (n <= 0 || n > 10'000'000) return std::fprintf(stderr, "--patients must be 1..10000000\n"), 2;
  try {
    store::Connection conn(store::DatabaseOptions{db, 10000, "normal"});
    store::apply_migrations(conn);
    std::optional<store::Id> clinician_id;
    if (!clinician.empty()) {
      auto u = store::UserRepository(conn).find_by_username(clinician);
      if (!u) return std::fprintf(stderr, "no user %s\n", clinician.c_str()), 1;
      clinician_id = u->id;
    }
    static const char* sexes[] = {"female", "male", "other", "unknown"};
    static const char* sides[] = {"left", "right", "both"};
    static const char* tendons[] = {"supraspinatus", "infraspinatus", "subscapularis", "teres_minor", "multiple", "none"};
    store::Transaction tx(conn);
    store::PatientRepository patients(conn);
    store::AuditRepository audit(conn);
    const std::string now = common::format_utc(std::chrono::system_clock::now());
    for (long i = 1; i <= n; ++i) {
      char pseudonym[64];
      std::snprintf(pseudonym, sizeof pseudonym, "%s%06ld", prefix.c_str(), i);
      store::PatientRecord p;
      p.pseudonym = pseudonym;
      p.name = "Synthetic Patient " + std::to_string(i);
      p.date_of_birth = common::format_date({1940 + static_cast<int>(i % 60), 1 + static_cast<int>(i % 12), 1 + static_cast<int>(i % 28)});
      p.sex = sexes[i % 4];
      p.affected_side = sides[i % 3];
      p.diagnosis_tendon = tendons[i % 6];
      p.notes = "Seeded for benchmarks.";
      if (clinician_id) p.clinician_ids = {*clinician_id};
      p.created_at = p.updated_at = now;
      p.id = patients.insert(p);
      store::AuditRecord a;
      a.at = now;
      a.action = "patient.create";
      a.target_type = "patient";
      a.target_id = p.id;
      a.target_ref = p.pseudonym;
      a.changes = R"({"source": {"to": "cuffwatch-seed"}})";
      audit.append(a);
    }
    tx.commit();
    std::printf("seeded %ld patients into %s\n", n, db.c_str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "cuffwatch-seed: %s\n", e.what());
    return 1;
  }
  return 0;
}
