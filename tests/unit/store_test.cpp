// The storage layer on a real SQLite file in a temp dir: migrations, constraints, the append-only audit
// log, keyset pagination and visibility.
#include <filesystem>

#include <gtest/gtest.h>

#include "cuffwatch/store/migrations.hpp"
#include "cuffwatch/store/patient_repository.hpp"
#include "cuffwatch/store/session_repository.hpp"
#include "cuffwatch/store/user_repository.hpp"

using namespace cuffwatch::store;

class StoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = ::testing::TempDir() + "/cw_store_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name() + ".sqlite3";
    std::filesystem::remove(path_);
    conn_ = std::make_unique<Connection>(DatabaseOptions{path_, 1000, "full"});
    apply_migrations(*conn_);
  }
  void TearDown() override {
    conn_.reset();
    for (const char* suffix : {"", "-wal", "-shm"}) std::filesystem::remove(path_ + suffix);
  }
  Id add_user(const std::string& name, const std::string& role) {
    UserRecord u{0, name, name, role, "hash", false, "2026-01-01T00:00:00.000Z", "2026-01-01T00:00:00.000Z"};
    return UserRepository(*conn_).insert(u);
  }
  Id add_patient(const std::string& pseudonym, std::vector<Id> clinicians = {}) {
    PatientRecord p;
    p.pseudonym = pseudonym;
    p.name = "Name " + pseudonym;
    p.date_of_birth = "1970-01-01";
    p.sex = "unknown";
    p.affected_side = "left";
    p.clinician_ids = std::move(clinicians);
    p.created_at = p.updated_at = "2026-01-01T00:00:00.000Z";
    return PatientRepository(*conn_).insert(p);
  }
  std::string path_;
  std::unique_ptr<Connection> conn_;
};

TEST_F(StoreTest, MigrationsApplyOnceAndRecordThemselves) {
  EXPECT_EQ(current_schema_version(*conn_), embedded_migrations().back().version);
  EXPECT_TRUE(apply_migrations(*conn_).applied.empty());
}

TEST_F(StoreTest, RefusesADatabaseFromANewerSchema) {
  conn_->exec_script("INSERT INTO schema_migrations VALUES (9999, '9999_future', '2030-01-01T00:00:00.000Z')");
  try {
    apply_migrations(*conn_);
    FAIL() << "a newer schema was accepted";
  } catch (const cuffwatch::common::Error& e) {
    EXPECT_EQ(e.code(), "schema_too_new");
  }
}

TEST_F(StoreTest, AMigrationThatFailsLeavesNothingBehind) {
  std::vector<Migration> ms = embedded_migrations();
  ms.push_back({ms.back().version + 1, "broken", "CREATE TABLE half_done (x INTEGER); SELECT * FROM no_such_table;"});
  EXPECT_THROW(apply_migrations(*conn_, ms), DatabaseError);
  auto q = conn_->prepare("SELECT COUNT(*) FROM sqlite_master WHERE name = 'half_done'");
  q->step();
  EXPECT_EQ(q->int64(0), 0);
  EXPECT_EQ(current_schema_version(*conn_), embedded_migrations().back().version);
}

TEST_F(StoreTest, AuditLogIsAppendOnly) {
  AuditRecord a;
  a.at = "2026-01-01T00:00:00.000Z";
  a.action = "patient.create";
  a.target_type = "patient";
  AuditRepository(*conn_).append(a);
  EXPECT_THROW(conn_->exec_script("UPDATE audit_log SET action = 'x'"), DatabaseError);
  EXPECT_THROW(conn_->exec_script("DELETE FROM audit_log"), DatabaseError);
  EXPECT_EQ(AuditRepository(*conn_).count(), 1);
}

TEST_F(StoreTest, DuplicatePseudonymIsAConflictAndChangesNothing) {
  add_patient("P-1");
  try {
    add_patient("P-1");
    FAIL();
  } catch (const cuffwatch::common::Error& e) {
    EXPECT_EQ(e.kind(), cuffwatch::common::ErrorKind::conflict);
    EXPECT_EQ(e.field(), "pseudonym");
  }
  EXPECT_EQ(PatientRepository(*conn_).count(), 1);
}

TEST_F(StoreTest, KeysetPaginationVisitsEveryVisibleRowOnce) {
  const Id c1 = add_user("c1", "clinician"), c2 = add_user("c2", "clinician");
  for (int i = 0; i < 25; ++i) add_patient("P-" + std::to_string(100 + i), {i % 2 ? c1 : c2});
  for (bool desc : {false, true}) {
    PatientQuery q;
    q.visibility = {Visibility::Scope::clinician, c1};
    q.limit = 4;
    q.descending = desc;
    std::vector<std::string> seen;
    do {
      auto page = PatientRepository(*conn_).list(q);
      for (auto& p : page.items) {
        EXPECT_EQ(p.clinician_ids, std::vector<Id>{c1});
        seen.push_back(p.pseudonym);
      }
      q.after = page.next;
    } while (q.after);
    EXPECT_EQ(seen.size(), 12u);
    EXPECT_TRUE(std::is_sorted(seen.begin(), seen.end(), [&](auto& a, auto& b) { return desc ? a > b : a < b; }));
    EXPECT_EQ(std::adjacent_find(seen.begin(), seen.end()), seen.end());
  }
}

TEST_F(StoreTest, SearchTreatsLikeMetacharactersLiterally) {
  add_patient("P_100");
  add_patient("PX100");
  PatientQuery q;
  q.search = "p_1";
  auto page = PatientRepository(*conn_).list(q);
  ASSERT_EQ(page.items.size(), 1u);
  EXPECT_EQ(page.items[0].pseudonym, "P_100");
}

TEST_F(StoreTest, OptimisticUpdateRefusesAStaleVersion) {
  const Id id = add_patient("P-1");
  PatientRepository repo(*conn_);
  auto p = *repo.find(id);
  p.notes = "first";
  EXPECT_TRUE(repo.update(p, 1));
  p.notes = "second, from a stale copy";
  EXPECT_FALSE(repo.update(p, 1));
  EXPECT_EQ(repo.find(id)->notes, "first");
  EXPECT_EQ(repo.find(id)->version, 2);
}

TEST_F(StoreTest, ForeignKeysAreEnforced) {
  SessionRecord s;
  s.patient_id = 424242;
  s.protocol = "x";
  s.created_at = s.updated_at = "2026-01-01T00:00:00.000Z";
  EXPECT_THROW(SessionRepository(*conn_).insert(s), DatabaseError);
}
