// The model, map-set and strain-settings tables (migrations/0002) on a real SQLite file: uniqueness by file
// hash and cache key, keyset pagination, status transitions of map-set jobs, versioned strain settings; and
// strain::validate of a patient's settings (every bad field named).
#include <cmath>
#include <filesystem>
#include <limits>

#include <gtest/gtest.h>

#include "cuffwatch/store/map_set_repository.hpp"
#include "cuffwatch/store/migrations.hpp"
#include "cuffwatch/store/model_repository.hpp"
#include "cuffwatch/store/patient_repository.hpp"
#include "cuffwatch/store/strain_settings_repository.hpp"
#include "cuffwatch/store/user_repository.hpp"
#include "cuffwatch/strain/patient_settings.hpp"

using namespace cuffwatch::store;
namespace strain = cuffwatch::strain;
using cuffwatch::common::Error;
using cuffwatch::common::ErrorKind;

namespace {

std::string hex64(char c) { return std::string(64, c); }

class ModelStoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = ::testing::TempDir() + "/cw_model_store_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name() + ".sqlite3";
    std::filesystem::remove(path_);
    conn_ = std::make_unique<Connection>(DatabaseOptions{path_, 1000, "full"});
    apply_migrations(*conn_);
  }
  void TearDown() override {
    conn_.reset();
    for (const char* suffix : {"", "-wal", "-shm"}) std::filesystem::remove(path_ + suffix);
  }
  Id add_user() {
    UserRecord u{0, "clin", "Clin", "clinician", "hash", false, "2026-01-01T00:00:00.000Z", "2026-01-01T00:00:00.000Z"};
    return UserRepository(*conn_).insert(u);
  }
  Id add_patient() {
    PatientRecord p;
    p.pseudonym = "P-1";
    p.name = "Name";
    p.date_of_birth = "1970-01-01";
    p.sex = "unknown";
    p.affected_side = "left";
    p.created_at = p.updated_at = "2026-01-01T00:00:00.000Z";
    return PatientRepository(*conn_).insert(p);
  }
  ModelRecord model(char hash, const std::string& created_at, std::optional<Id> uploader = std::nullopt) {
    ModelRecord m;
    m.name = std::string("model ") + hash;
    m.kind = uploader ? "uploaded" : "builtin";
    m.format = "osim";
    m.sha256 = hex64(hash);
    m.file_name = std::string(1, hash) + ".osim";
    m.stored_path = "models/" + m.sha256 + ".osim";
    m.size_bytes = 100;
    m.licence = "CC BY 4.0";
    m.attribution = "someone";
    m.summary = R"({"muscles": []})";
    m.uploaded_by = uploader;
    m.created_at = created_at;
    return m;
  }
  MapSetRecord map_set(Id model_id, char key, const std::string& created_at) {
    MapSetRecord s;
    s.model_id = model_id;
    s.cache_key = hex64(key);
    s.spec = R"({"elements": ["Supraspinatus_A"]})";
    s.created_at = created_at;
    s.directory = "maps/" + s.cache_key;
    return s;
  }
  std::string path_;
  std::unique_ptr<Connection> conn_;
};

}  // namespace

TEST_F(ModelStoreTest, AModelRoundTripsAndItsHashIsUnique) {
  ModelRepository repo(*conn_);
  const Id user = add_user();
  ModelRecord m = model('a', "2026-01-01T00:00:01.000Z", user);
  m.id = repo.insert(m);
  auto back = repo.find(m.id);
  ASSERT_TRUE(back);
  EXPECT_EQ(back->name, m.name);
  EXPECT_EQ(back->kind, "uploaded");
  EXPECT_EQ(back->sha256, m.sha256);
  EXPECT_EQ(back->stored_path, m.stored_path);
  EXPECT_EQ(back->summary, m.summary);
  EXPECT_EQ(back->uploaded_by, user);
  EXPECT_FALSE(back->archived);
  ASSERT_TRUE(repo.find_by_sha256(m.sha256));
  EXPECT_EQ(repo.find_by_sha256(m.sha256)->id, m.id);
  EXPECT_FALSE(repo.find_by_sha256(hex64('b')));

  // The same file again (same hash) is refused as a conflict naming the hash; nothing is added.
  try {
    repo.insert(model('a', "2026-01-01T00:00:02.000Z", user));
    FAIL() << "a second row with the same hash was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::conflict);
    EXPECT_EQ(e.field(), "sha256");
  }
  EXPECT_EQ(repo.count(), 1);
}

TEST_F(ModelStoreTest, TheSchemaRefusesBadHashesKindsAndBuiltinsWithAnUploader) {
  ModelRepository repo(*conn_);
  const Id user = add_user();
  auto bad = model('c', "2026-01-01T00:00:00.000Z");
  bad.sha256 = std::string(63, 'c');
  EXPECT_THROW(repo.insert(bad), DatabaseError);
  bad.sha256 = std::string(63, 'c') + "G";
  EXPECT_THROW(repo.insert(bad), DatabaseError);
  auto builtin_with_uploader = model('d', "2026-01-01T00:00:00.000Z");
  builtin_with_uploader.uploaded_by = user;
  EXPECT_THROW(repo.insert(builtin_with_uploader), DatabaseError);
  auto bad_format = model('e', "2026-01-01T00:00:00.000Z");
  bad_format.format = "stl";
  EXPECT_THROW(repo.insert(bad_format), DatabaseError);
  EXPECT_EQ(repo.count(), 0);
}

TEST_F(ModelStoreTest, ModelListPagesInCreationOrderWithoutGapsOrRepeats) {
  ModelRepository repo(*conn_);
  const Id user = add_user();
  // Two rows share a timestamp: the id breaks the tie.
  const char hashes[] = {'1', '2', '3', '4', '5'};
  const char* times[] = {"2026-01-01T00:00:01.000Z", "2026-01-01T00:00:02.000Z", "2026-01-01T00:00:02.000Z",
                         "2026-01-01T00:00:03.000Z", "2026-01-01T00:00:04.000Z"};
  std::vector<Id> ids;
  for (int i = 0; i < 5; ++i) ids.push_back(repo.insert(model(hashes[i], times[i], i % 2 ? std::optional<Id>(user) : std::nullopt)));
  repo.set_archived(ids[4], true);

  std::vector<Id> seen;
  ModelQuery q;
  q.limit = 2;
  for (int pages = 0; pages < 10; ++pages) {
    auto page = repo.list(q);
    for (auto& m : page.items) seen.push_back(m.id);
    if (!page.next) break;
    q.after = page.next;
  }
  EXPECT_EQ(seen, (std::vector<Id>{ids[0], ids[1], ids[2], ids[3]}));   // the archived one is hidden by default

  ModelQuery uploaded;
  uploaded.kind = "uploaded";
  uploaded.archived = std::nullopt;
  std::vector<Id> up;
  for (auto& m : repo.list(uploaded).items) up.push_back(m.id);
  EXPECT_EQ(up, (std::vector<Id>{ids[1], ids[3]}));
  EXPECT_EQ(repo.builtins_named("1.osim").size(), 1u);
  EXPECT_TRUE(repo.builtins_named("2.osim").empty());   // an upload, not a builtin
}

TEST_F(ModelStoreTest, AMapSetIsFoundByItsCacheKeyAndItsKeyIsUnique) {
  const Id m = ModelRepository(*conn_).insert(model('a', "2026-01-01T00:00:00.000Z"));
  MapSetRepository sets(*conn_);
  const Id s = sets.create(map_set(m, 'f', "2026-01-01T00:00:01.000Z"));
  auto back = sets.find(s);
  ASSERT_TRUE(back);
  EXPECT_EQ(back->status, "queued");
  EXPECT_EQ(back->model_id, m);
  EXPECT_EQ(back->spec, R"({"elements": ["Supraspinatus_A"]})");
  EXPECT_FALSE(back->started_at);
  ASSERT_TRUE(sets.find_by_cache_key(hex64('f')));
  EXPECT_EQ(sets.find_by_cache_key(hex64('f'))->id, s);
  EXPECT_FALSE(sets.find_by_cache_key(hex64('0')));
  try {
    sets.create(map_set(m, 'f', "2026-01-01T00:00:02.000Z"));
    FAIL() << "a second set with the same cache key was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::conflict);
    EXPECT_EQ(e.field(), "cache_key");
  }
  // A set of a model that does not exist is refused by the foreign key.
  EXPECT_THROW(sets.create(map_set(m + 100, 'e', "2026-01-01T00:00:03.000Z")), DatabaseError);
}

TEST_F(ModelStoreTest, MapSetStatusMovesLikeAJobAndCompareAndSetRefusesAStaleStatus) {
  const Id m = ModelRepository(*conn_).insert(model('a', "2026-01-01T00:00:00.000Z"));
  MapSetRepository sets(*conn_);
  const Id s = sets.create(map_set(m, 'f', "2026-01-01T00:00:01.000Z"));
  EXPECT_TRUE(sets.update_status(s, {"building", "queued", std::nullopt, "2026-01-01T00:00:02.000Z"}));
  // A second worker taking the same queued job loses.
  EXPECT_FALSE(sets.update_status(s, {"building", "queued", std::nullopt, "2026-01-01T00:00:03.000Z"}));
  auto building = sets.find(s);
  EXPECT_EQ(building->status, "building");
  EXPECT_EQ(building->started_at, "2026-01-01T00:00:02.000Z");
  EXPECT_FALSE(building->finished_at);

  EXPECT_TRUE(sets.update_status(s, {"failed", "building", "model has no Supraspinatus_A", "2026-01-01T00:00:04.000Z"}));
  auto failed = sets.find(s);
  EXPECT_EQ(failed->status, "failed");
  EXPECT_EQ(failed->error, "model has no Supraspinatus_A");
  EXPECT_EQ(failed->started_at, "2026-01-01T00:00:02.000Z");
  EXPECT_EQ(failed->finished_at, "2026-01-01T00:00:04.000Z");

  EXPECT_THROW(sets.update_status(s, {"done", std::nullopt, std::nullopt, "2026-01-01T00:00:05.000Z"}), Error);
  EXPECT_FALSE(sets.update_status(s + 1, {"ready", std::nullopt, std::nullopt, "2026-01-01T00:00:05.000Z"}));
}

TEST_F(ModelStoreTest, UnfinishedMapSetsAreInterruptedAfterARestartAndFinishedOnesStay) {
  const Id m = ModelRepository(*conn_).insert(model('a', "2026-01-01T00:00:00.000Z"));
  MapSetRepository sets(*conn_);
  const Id queued = sets.create(map_set(m, '1', "2026-01-01T00:00:01.000Z"));
  const Id building = sets.create(map_set(m, '2', "2026-01-01T00:00:02.000Z"));
  const Id ready = sets.create(map_set(m, '3', "2026-01-01T00:00:03.000Z"));
  sets.update_status(building, {"building", std::nullopt, std::nullopt, "2026-01-01T00:00:04.000Z"});
  sets.update_status(ready, {"ready", std::nullopt, std::nullopt, "2026-01-01T00:00:05.000Z"});
  EXPECT_EQ(sets.interrupt_unfinished("2026-01-01T00:01:00.000Z"), 2);
  EXPECT_EQ(sets.find(queued)->status, "interrupted");
  EXPECT_EQ(sets.find(building)->status, "interrupted");
  EXPECT_EQ(sets.find(building)->finished_at, "2026-01-01T00:01:00.000Z");
  EXPECT_EQ(sets.find(ready)->status, "ready");
  EXPECT_EQ(sets.find(ready)->finished_at, "2026-01-01T00:00:05.000Z");
}

TEST_F(ModelStoreTest, MapSetListIsNewestFirstFilteredAndPaged) {
  const Id m1 = ModelRepository(*conn_).insert(model('a', "2026-01-01T00:00:00.000Z"));
  const Id m2 = ModelRepository(*conn_).insert(model('b', "2026-01-01T00:00:00.000Z"));
  MapSetRepository sets(*conn_);
  std::vector<Id> ids;
  const char keys[] = {'1', '2', '3', '4', '5'};
  for (int i = 0; i < 5; ++i)
    ids.push_back(sets.create(map_set(i < 4 ? m1 : m2, keys[i], "2026-01-01T00:00:0" + std::to_string(i % 3) + ".000Z")));
  std::vector<Id> seen;
  MapSetQuery q;
  q.model_id = m1;
  q.limit = 3;
  for (int pages = 0; pages < 10; ++pages) {
    auto page = sets.list(q);
    for (auto& s : page.items) seen.push_back(s.id);
    if (!page.next) break;
    q.after = page.next;
  }
  // created_at 0,1,2,0 for ids[0..3]: newest first, ties by id descending.
  EXPECT_EQ(seen, (std::vector<Id>{ids[2], ids[1], ids[3], ids[0]}));
  MapSetQuery by_status;
  by_status.status = "ready";
  EXPECT_TRUE(sets.list(by_status).items.empty());
}

TEST_F(ModelStoreTest, StrainSettingsAreVersionedLikePatientRecords) {
  const Id patient = add_patient();
  const Id m = ModelRepository(*conn_).insert(model('a', "2026-01-01T00:00:00.000Z"));
  StrainSettingsRepository repo(*conn_);
  EXPECT_FALSE(repo.find(patient));   // none stored: the defaults apply

  StrainSettingsRecord s;
  s.patient_id = patient;
  s.thresholds = R"({"supraspinatus": {"unsafe": 1.5, "damped": 1}})";
  s.multipliers = R"({"supraspinatus": 2})";
  s.updated_at = "2026-01-01T00:00:01.000Z";
  EXPECT_EQ(repo.put(s, 0), 1);
  EXPECT_FALSE(repo.put(s, 0));          // someone else created it first: a version mismatch
  auto back = repo.find(patient);
  ASSERT_TRUE(back);
  EXPECT_EQ(back->version, 1);
  EXPECT_FALSE(back->model_id);
  EXPECT_EQ(back->thresholds, s.thresholds);

  s.model_id = m;
  s.multipliers = R"({"supraspinatus": 3})";
  EXPECT_EQ(repo.put(s, 1), 2);
  EXPECT_FALSE(repo.put(s, 1));          // stale version: refused, nothing written
  back = repo.find(patient);
  EXPECT_EQ(back->version, 2);
  EXPECT_EQ(back->model_id, m);
  EXPECT_EQ(back->multipliers, R"({"supraspinatus": 3})");

  // The foreign keys hold: no settings for a patient or with a model that does not exist.
  s.patient_id = patient + 10;
  EXPECT_THROW(repo.put(s, 0), DatabaseError);
  s.patient_id = patient;
  s.model_id = m + 10;
  EXPECT_THROW(repo.put(s, 2), DatabaseError);
}

// ---- strain::validate ----------------------------------------------------------------------------------

namespace {

std::string field_of_failure(const strain::PatientStrainSettings& s) {
  try {
    strain::validate(s);
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::invalid_input);
    EXPECT_EQ(e.code(), "invalid_field");
    return e.field();
  }
  return "";
}

}  // namespace

TEST(PatientStrainSettings, DefaultsAreTheZoneDefaultsAndValid) {
  const strain::PatientStrainSettings s;
  for (auto t : strain::all_tendons) {
    EXPECT_EQ(s.thresholds_of(t).unsafe, 2.0);
    EXPECT_EQ(s.thresholds_of(t).damped, 1.5);
    EXPECT_EQ(s.multiplier_of(t), 1.0);
  }
  EXPECT_NO_THROW(strain::validate(s));
}

TEST(PatientStrainSettings, EveryBadValueIsNamedByItsField) {
  using strain::Tendon;
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  auto with = [](auto change) {
    strain::PatientStrainSettings s;
    change(s);
    return s;
  };
  const auto sup = strain::index_of(Tendon::supraspinatus), tm = strain::index_of(Tendon::teres_minor);
  EXPECT_EQ(field_of_failure(with([&](auto& s) { s.thresholds[sup].damped = 2.0; })), "thresholds.supraspinatus.damped");
  EXPECT_EQ(field_of_failure(with([&](auto& s) { s.thresholds[sup].damped = 2.5; })), "thresholds.supraspinatus.damped");
  EXPECT_EQ(field_of_failure(with([&](auto& s) { s.thresholds[tm].damped = 0.0; })), "thresholds.teres_minor.damped");
  EXPECT_EQ(field_of_failure(with([&](auto& s) { s.thresholds[tm].damped = -1.0; })), "thresholds.teres_minor.damped");
  EXPECT_EQ(field_of_failure(with([&](auto& s) { s.thresholds[tm].unsafe = nan; })), "thresholds.teres_minor.unsafe");
  EXPECT_EQ(field_of_failure(with([&](auto& s) { s.thresholds[tm].damped = inf; })), "thresholds.teres_minor.damped");
  EXPECT_EQ(field_of_failure(with([&](auto& s) { s.thresholds[sup].unsafe = 20.5, s.thresholds[sup].damped = 10; })),
            "thresholds.supraspinatus.unsafe");
  EXPECT_EQ(field_of_failure(with([&](auto& s) { s.multiplier[tm] = 0.2; })), "multipliers.teres_minor");
  EXPECT_EQ(field_of_failure(with([&](auto& s) { s.multiplier[tm] = 4.01; })), "multipliers.teres_minor");
  EXPECT_EQ(field_of_failure(with([&](auto& s) { s.multiplier[sup] = nan; })), "multipliers.supraspinatus");
  // The limits themselves are allowed.
  EXPECT_EQ(field_of_failure(with([&](auto& s) {
              s.thresholds[sup] = {20.0, 0.01};
              s.multiplier[sup] = 0.25;
              s.multiplier[tm] = 4.0;
            })),
            "");
}

TEST(PatientStrainSettings, JsonFormRoundTripsAndIsReadStrictly) {
  strain::PatientStrainSettings s;
  s.thresholds[strain::index_of(strain::Tendon::subscapularis)] = {3.0, 2.25};
  s.multiplier[strain::index_of(strain::Tendon::supraspinatus)] = 1.5;
  strain::PatientStrainSettings back;
  strain::read_thresholds_json(strain::thresholds_to_json(s), back);
  strain::read_multipliers_json(strain::multipliers_to_json(s), back);
  EXPECT_EQ(back.thresholds_of(strain::Tendon::subscapularis).unsafe, 3.0);
  EXPECT_EQ(back.thresholds_of(strain::Tendon::subscapularis).damped, 2.25);
  EXPECT_EQ(back.multiplier_of(strain::Tendon::supraspinatus), 1.5);

  auto field_of = [](nlohmann::json t, nlohmann::json m) {
    strain::PatientStrainSettings x;
    try {
      strain::read_thresholds_json(t, x);
      strain::read_multipliers_json(m, x);
    } catch (const Error& e) {
      return e.code() + " " + e.field();
    }
    return std::string();
  };
  const auto t = strain::thresholds_to_json(s);
  const auto m = strain::multipliers_to_json(s);
  auto missing = t;
  missing.erase("teres_minor");
  EXPECT_EQ(field_of(missing, m), "missing_field thresholds.teres_minor");
  auto extra = m;
  extra["deltoid"] = 1;
  EXPECT_EQ(field_of(t, extra), "unknown_field multipliers.deltoid");
  auto text = t;
  text["supraspinatus"]["unsafe"] = "2";
  EXPECT_EQ(field_of(text, m), "invalid_field thresholds.supraspinatus.unsafe");
  auto no_damped = t;
  no_damped["infraspinatus"].erase("damped");
  EXPECT_EQ(field_of(no_damped, m), "missing_field thresholds.infraspinatus.damped");
  auto extra_key = t;
  extra_key["infraspinatus"]["soft"] = 1;
  EXPECT_EQ(field_of(extra_key, m), "unknown_field thresholds.infraspinatus.soft");
  EXPECT_EQ(field_of(nlohmann::json::array(), m), "invalid_field thresholds");
}
