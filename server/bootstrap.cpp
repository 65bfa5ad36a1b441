#include "bootstrap.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include "auth/secrets.hpp"
#include "cuffwatch/common/time_format.hpp"
#include "cuffwatch/store/patient_repository.hpp"
#include "cuffwatch/store/session_repository.hpp"
#include "cuffwatch/store/user_repository.hpp"

namespace cuffwatch::server {

namespace {

// Written with mode 0600 from the first byte (no window where others could read it).
void write_secret_file(const std::filesystem::path& path, const std::string& content) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (fd < 0) throw std::runtime_error("cannot write " + path.string());
  ::fchmod(fd, 0600);
  const std::string line = content + "\n";
  const bool ok = ::write(fd, line.data(), line.size()) == static_cast<ssize_t>(line.size()) && ::fsync(fd) == 0;
  ::close(fd);
  if (!ok) throw std::runtime_error("cannot write " + path.string());
}

std::string now() { return common::format_utc(std::chrono::system_clock::now()); }

void audit_system(store::Connection& c, const char* action, const char* type, store::Id id, const std::string& ref) {
  store::AuditRecord a;
  a.at = now();
  a.action = action;
  a.target_type = type;
  a.target_id = id;
  a.target_ref = ref;
  a.changes = R"({"source": {"to": "bootstrap"}})";
  store::AuditRepository(c).append(a);
}

}  // namespace

BootstrapResult bootstrap(store::Connection& conn, const common::Config& config, const std::filesystem::path& data_dir,
                          const std::optional<std::string>& admin_password) {
  BootstrapResult result;
  store::UserRepository users(conn);
  if (users.count() > 0) return result;

  const auth::KdfLimits kdf{static_cast<unsigned long long>(config.auth.argon2_ops_limit),
                            static_cast<std::size_t>(config.auth.argon2_mem_limit_kib) * 1024};
  std::string password;
  if (admin_password) {
    if (admin_password->size() < static_cast<std::size_t>(config.auth.min_password_length))
      throw std::runtime_error("CUFFWATCH_ADMIN_PASSWORD must be at least " + std::to_string(config.auth.min_password_length) +
                               " characters long");
    password = *admin_password;
  } else {
    password = auth::random_password();
    result.admin_password_file = data_dir / "initial-admin-password";
  }
  std::string demo_password;
  if (config.demo_create) {
    demo_password = auth::random_password();
    result.demo_password_file = data_dir / "demo-clinician-password";
  }

  store::Transaction tx(conn);
  store::UserRecord admin;
  admin.username = "admin";
  admin.display_name = "Administrator";
  admin.role = "admin";
  admin.password_hash = auth::hash_password(password, kdf);
  admin.created_at = admin.updated_at = now();
  admin.id = users.insert(admin);
  audit_system(conn, "user.create", "user", admin.id, admin.username);
  result.created_admin = true;

  if (config.demo_create) {
    store::UserRecord clinician;
    clinician.username = "demo-clinician";
    clinician.display_name = "Demo Clinician";
    clinician.role = "clinician";
    clinician.password_hash = auth::hash_password(demo_password, kdf);
    clinician.created_at = clinician.updated_at = now();
    clinician.id = users.insert(clinician);
    audit_system(conn, "user.create", "user", clinician.id, clinician.username);

    store::PatientRecord p;
    p.pseudonym = "DEMO-001";
    p.name = "Demo Patient";
    p.date_of_birth = "1961-04-12";
    p.sex = "female";
    p.affected_side = "right";
    p.diagnosis_tendon = "supraspinatus";
    p.diagnosis_condition = "repaired";
    p.surgery_date = "2026-10-02";
    p.notes = "Demonstration record created on first start.";
    p.clinician_ids = {clinician.id};
    p.created_at = p.updated_at = now();
    p.id = store::PatientRepository(conn).insert(p);
    audit_system(conn, "patient.create", "patient", p.id, p.pseudonym);

    store::SessionRecord s;
    s.patient_id = p.id;
    s.clinician_id = clinician.id;
    s.protocol = "passive-range-of-motion";
    s.notes = "Demonstration session.";
    s.created_at = s.updated_at = now();
    s.id = store::SessionRepository(conn).insert(s);
    audit_system(conn, "session.create", "session", s.id, p.pseudonym);
  }
  // Files first, commit second: a crash in between leaves no account whose password nobody has.
  if (result.admin_password_file) write_secret_file(*result.admin_password_file, password);
  if (result.demo_password_file) write_secret_file(*result.demo_password_file, demo_password);
  tx.commit();
  return result;
}

}  // namespace cuffwatch::server
