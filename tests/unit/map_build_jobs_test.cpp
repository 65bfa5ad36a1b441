// Strain-map set builds as jobs, and the on-disk cache of finished sets (issue 5, "Jobs"): a job's maps are a
// direct build's bit for bit (also when built element by element under the memory bound); identical starts
// share one job; cancelling stores nothing; a finished set is found again by a new cache over the same
// directory; what a killed build leaves is not a set; a damaged file is reported by name; progress is monotone
// and reaches 100 %; bad specs fail at start and create nothing. The generic shoulder model, on coarse grids.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <set>
#include <thread>

#include "cuffwatch/common/time_format.hpp"
#include "cuffwatch/maps/map_file.hpp"
#include "cuffwatch/model/model_file.hpp"
#include "cuffwatch/strain/map_build_jobs.hpp"
#include "cuffwatch/strain/map_builder.hpp"
#include "cuffwatch/strain/map_set_build.hpp"

using namespace cuffwatch;
using namespace cuffwatch::strain;
namespace fs = std::filesystem;
using namespace std::chrono_literals;

namespace {

const std::string model_path = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/ThoracoscapularShoulderModel.osim";

std::string file_bytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}

const std::shared_ptr<const model::Model>& generic() {
  static const auto m = std::make_shared<const model::Model>(model::read_model_file(model_path));
  return m;
}
const std::string& generic_sha() {
  static const std::string s = model::sha256_hex(file_bytes(model_path));
  return s;
}

// 10 × 9 × 8 = 720 poses over the whole range of the standard grid (as strain_maps_test's property tests).
common::PoseGrid coarse_grid() { return common::PoseGrid({-90, 20, 10}, {-20, 20, 9}, {0, 20, 8}); }
// All 48 AR slices of the standard grid (so a cancel lands between many slices), coarse in PE and SE: 48 × 12 × 10.
common::PoseGrid slice_rich_grid() { return common::PoseGrid({-90, 4, 48}, {-20, 15, 12}, {0, 15, 10}); }

MapSetSpec spec_of(std::vector<Element> elements, common::PoseGrid grid = coarse_grid(), std::vector<double> levels = {},
                   Aggregate aggregate = Aggregate::max) {
  MapSetSpec s;
  s.model_sha256 = generic_sha();
  s.elements = std::move(elements);
  s.aggregate = aggregate;
  s.grid = grid;
  s.activation_levels = std::move(levels);
  return s;
}
std::vector<Element> all() { return {all_elements.begin(), all_elements.end()}; }

MapBuildResult direct_build(const MapSetSpec& s) {
  MapBuildOptions o;
  o.grid = s.grid;
  o.elements = s.elements;
  o.aggregate = s.aggregate;
  o.activation_levels = s.activation_levels;
  o.model_sha256 = s.model_sha256;
  o.threads = 2;
  return build_strain_maps(*generic(), o);
}

// A fresh directory per test, removed afterwards.
class TempDir {
 public:
  TempDir() {
    std::string t = (fs::temp_directory_path() / "cuffwatch-map-sets-XXXXXX").string();
    path_ = ::mkdtemp(t.data());
  }
  ~TempDir() { fs::remove_all(path_); }
  const std::string& path() const { return path_; }
  std::vector<std::string> entries() const {
    std::vector<std::string> out;
    for (const auto& e : fs::directory_iterator(path_)) out.push_back(e.path().filename().string());
    return out;
  }

 private:
  std::string path_;
};

// State changes seen by the callback, per key.
struct Recorder {
  std::mutex mutex;
  std::vector<JobStatus> events;
  void operator()(const JobStatus& s) {
    std::lock_guard lock(mutex);
    events.push_back(s);
  }
  int count(const std::string& key, JobState state) {
    std::lock_guard lock(mutex);
    return static_cast<int>(std::count_if(events.begin(), events.end(), [&](const JobStatus& e) { return e.key == key && e.state == state; }));
  }
  std::size_t size() {
    std::lock_guard lock(mutex);
    return events.size();
  }
};

MapBuildJobsOptions options_with(Recorder& r, std::size_t budget = std::size_t{256} << 20) {
  MapBuildJobsOptions o;
  o.threads = 2;
  o.memory_budget_bytes = budget;
  o.on_change = [&r](const JobStatus& s) { r(s); };
  return o;
}

void expect_same_bits(const maps::ScalarMap& a, const maps::ScalarMap& b) {
  EXPECT_EQ(a.info, b.info) << a.info.element;
  EXPECT_EQ(a.grid, b.grid) << a.info.element;
  EXPECT_EQ(a.activation_levels, b.activation_levels) << a.info.element;
  ASSERT_EQ(a.values.size(), b.values.size()) << a.info.element;
  EXPECT_EQ(std::memcmp(a.values.data(), b.values.data(), a.values.size() * sizeof(double)), 0) << a.info.element << ": values differ";
}

// Every map of the cached set equals the direct build's, in the same order.
void expect_set_equals_direct_build(const MapSetCache& cache, const std::string& key, const MapSetSpec& spec) {
  const MapSet set = cache.load(key);
  const MapBuildResult direct = direct_build(spec);
  ASSERT_EQ(set.names().size(), direct.maps.size());
  for (std::size_t n = 0; n < direct.maps.size(); ++n) {
    EXPECT_EQ(set.names()[n], direct.maps[n].info.element);
    expect_same_bits(*set.map(direct.maps[n].info.element), direct.maps[n]);
  }
}

void flip_byte(const std::string& path, std::uint64_t at) {
  std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
  f.seekg(static_cast<std::streamoff>(at));
  char c = 0;
  f.read(&c, 1);
  c = static_cast<char>(c ^ 0x5a);
  f.seekp(static_cast<std::streamoff>(at));
  f.write(&c, 1);
}

}  // namespace

TEST(MapSetKey, StableAcrossRunsAndChangedByEveryPart) {
  const MapSetSpec base = spec_of({Element::supraspinatus_a, Element::supraspinatus_p}, coarse_grid(), {0.0, 0.25});
  const std::string k = map_set_key(base);
  ASSERT_EQ(k.size(), 64u);
  EXPECT_EQ(k.find_first_not_of("0123456789abcdef"), std::string::npos);
  EXPECT_EQ(map_set_key(base), k);
  // Element order is no part of what is built (maps come in vocabulary order), so not of the key either.
  MapSetSpec reordered = base;
  std::reverse(reordered.elements.begin(), reordered.elements.end());
  EXPECT_EQ(map_set_key(reordered), k);
  // −0 is the same level as +0.
  MapSetSpec neg_zero = base;
  neg_zero.activation_levels[0] = -0.0;
  EXPECT_EQ(map_set_key(neg_zero), k);

  // Pinned: the key names sets on disk and rows in the database; if it drifted, every cached set would be
  // orphaned and rebuilt. Changing the encoding on purpose means bumping kMapSetBuilderVersion and this value.
  MapSetSpec pinned;
  pinned.model_sha256 = std::string(64, 'a');
  pinned.elements = {Element::supraspinatus_a};
  EXPECT_EQ(map_set_key(pinned), "10113a8fd937c453bc9e27cafe8a71225675bd22f7a595b0658a778d9845a577");

  std::vector<MapSetSpec> changed(12, base);
  changed[0].model_sha256[63] = changed[0].model_sha256[63] == '0' ? '1' : '0';
  changed[1].elements.push_back(Element::teres_minor);
  changed[2].elements.pop_back();
  changed[3].aggregate = Aggregate::sum;
  changed[4].grid.ar.start_deg = -88;
  changed[5].grid.pe.step_deg = 21;
  changed[6].grid.se.count = 7;
  changed[7].activation_levels.clear();                       // passive
  changed[8].activation_levels.push_back(0.5);
  changed[9].activation_levels[1] = std::nextafter(0.25, 1.0);   // one ulp
  changed[10].elements = {Element::supraspinatus_a, Element::infraspinatus_s};
  changed[11].activation_levels = {0.0};                       // one level is not passive
  std::set<std::string> keys{k};
  for (const auto& s : changed) keys.insert(map_set_key(s));
  EXPECT_EQ(keys.size(), changed.size() + 1) << "two different specs share a key";
}

TEST(MapSetSpec, JsonRoundTripAndClearErrors) {
  const MapSetSpec s = spec_of({Element::teres_minor, Element::supraspinatus_p}, coarse_grid(), {0.0, 0.1}, Aggregate::sum);
  const MapSetSpec back = map_set_spec_from_json(map_set_spec_json(s));
  EXPECT_EQ(back, s.canonical());
  EXPECT_EQ(map_set_key(back), map_set_key(s));
  // Names as the API takes them: a tendon or "cuff" means its elements; grid/aggregate/levels default.
  const MapSetSpec cuff = map_set_spec_from_json({{"model_sha256", generic_sha()}, {"elements", {"cuff"}}});
  EXPECT_EQ(cuff.elements, all());
  EXPECT_EQ(cuff.grid, common::PoseGrid::standard());
  EXPECT_TRUE(cuff.activation_levels.empty());
  EXPECT_EQ(map_set_spec_from_json({{"model_sha256", generic_sha()}, {"elements", {"subscapularis"}}}).elements.size(), 3u);
  const auto field_of = [](const nlohmann::json& j) {
    try {
      (void)map_set_spec_from_json(j);
    } catch (const common::Error& e) {
      EXPECT_NE(std::string(e.what()).size(), 0u);
      return e.field();
    }
    return std::string("(accepted)");
  };
  EXPECT_EQ(field_of({{"elements", {"cuff"}}}), "model_sha256");
  EXPECT_EQ(field_of({{"model_sha256", generic_sha()}, {"elements", {"Supraspinatus"}}}), "elements");
  EXPECT_EQ(field_of({{"model_sha256", generic_sha()}, {"elements", {"cuff"}}, {"aggregate", "mean"}}), "aggregate");
  EXPECT_EQ(field_of({{"model_sha256", generic_sha()}, {"elements", {"cuff"}}, {"levels", {0.1}}}), "levels");
  EXPECT_EQ(field_of({{"model_sha256", generic_sha()}, {"elements", {"cuff"}}, {"activation_levels", {0.2, 0.1}}}), "activation_levels");
  EXPECT_EQ(field_of({{"model_sha256", generic_sha()},
                      {"elements", {"cuff"}},
                      {"grid", {{"ar", {{"start_deg", 0}, {"step_deg", 4}, {"count", 1}}}, {"pe", {{"start_deg", 0}, {"step_deg", 4}, {"count", 2}}},
                                {"se", {{"start_deg", 0}, {"step_deg", 4}, {"count", 2}}}}}}),
            "grid.ar.count");
}

TEST(MapBuildJobs, PassiveJobEqualsDirectBuildBitForBit) {
  TempDir dir;
  MapSetCache cache(dir.path());
  Recorder rec;
  MapBuildJobs jobs(cache, options_with(rec));
  const MapSetSpec spec = spec_of(all());
  const JobStatus started = jobs.start(generic(), spec);
  EXPECT_EQ(started.key, map_set_key(spec));
  EXPECT_EQ(started.state, JobState::queued);
  EXPECT_FALSE(started.from_cache);
  const auto done = jobs.wait(started.key, 60s);
  ASSERT_TRUE(done.has_value());
  ASSERT_EQ(done->state, JobState::ready) << done->error;
  EXPECT_EQ(done->percent, 100);
  EXPECT_EQ(done->passes, 1u);
  EXPECT_EQ(done->poses_done, 720u);
  ASSERT_TRUE(cache.contains(started.key));
  const auto manifest = cache.find(started.key);
  EXPECT_EQ(manifest->maps.size(), 13u);   // 8 elements, 4 tendons, cuff
  expect_set_equals_direct_build(cache, started.key, spec);
  EXPECT_EQ(rec.count(started.key, JobState::queued), 1);
  EXPECT_EQ(rec.count(started.key, JobState::building), 1);
  EXPECT_EQ(rec.count(started.key, JobState::ready), 1);
}

TEST(MapBuildJobs, ActiveSetBuiltElementByElementUnderTheMemoryBoundEqualsDirectBuild) {
  TempDir dir;
  MapSetCache cache(dir.path());
  Recorder rec;
  // A budget of one byte forces one pass per element, aggregates made from the written element maps.
  MapBuildJobs jobs(cache, options_with(rec, 1));
  const std::vector<double> levels{0.0, 0.05, 0.2, 0.495};
  const MapSetSpec max_all = spec_of(all(), coarse_grid(), levels);
  // The sum is order-sensitive in floating point: the subscapularis (3 elements) and teres minor (1) by sum.
  const MapSetSpec sum_some = spec_of({Element::subscapularis_i, Element::teres_minor, Element::subscapularis_s, Element::subscapularis_m},
                                      coarse_grid(), levels, Aggregate::sum);
  EXPECT_EQ(map_set_build_passes(max_all, 1), 8u);
  EXPECT_EQ(map_set_build_passes(max_all, std::size_t{256} << 20), 1u);
  // The standard active set of 8 elements (13 × 59 MiB) does not fit the default budget of 256 MiB.
  EXPECT_EQ(map_set_build_passes(spec_of(all(), common::PoseGrid::standard(), maps::default_activation_levels()), std::size_t{256} << 20), 8u);
  for (const MapSetSpec& spec : {max_all, sum_some}) {
    const JobStatus s = jobs.start(generic(), spec);
    EXPECT_EQ(s.passes, spec.elements.size());
    EXPECT_EQ(s.poses_total, 720u * spec.elements.size());
    const auto done = jobs.wait(s.key, 120s);
    ASSERT_EQ(done->state, JobState::ready) << done->error;
    EXPECT_EQ(done->poses_done, done->poses_total);
    expect_set_equals_direct_build(cache, s.key, spec);
  }
  EXPECT_EQ(cache.find(map_set_key(sum_some))->maps.size(), 6u);   // 4 elements, subscapularis, teres_minor
}

TEST(MapBuildJobs, IdenticalStartsShareOneJobAndOneBuild) {
  TempDir dir;
  MapSetCache cache(dir.path());
  Recorder rec;
  const MapSetSpec spec = spec_of({Element::infraspinatus_s, Element::infraspinatus_i}, slice_rich_grid());
  MapSetSpec reordered = spec;
  std::swap(reordered.elements[0], reordered.elements[1]);
  std::string key;
  {
    MapBuildJobs jobs(cache, options_with(rec));
    // Four threads start the same build at once (two of them spelling the elements in another order).
    std::vector<JobStatus> got(4);
    std::vector<std::thread> threads;
    for (int t = 0; t < 4; ++t) threads.emplace_back([&, t] { got[t] = jobs.start(generic(), t % 2 ? reordered : spec); });
    for (auto& t : threads) t.join();
    key = got[0].key;
    for (const auto& g : got) {
      EXPECT_EQ(g.key, key);
      EXPECT_EQ(g.job, got[0].job) << "a second job for the same key";
      EXPECT_FALSE(g.from_cache);
    }
    ASSERT_EQ(jobs.wait(key, 60s)->state, JobState::ready);
    EXPECT_EQ(rec.count(key, JobState::building), 1) << "the set was built more than once";
    // Started again once ready: the same set, no new build.
    const JobStatus again = jobs.start(generic(), spec);
    EXPECT_EQ(again.state, JobState::ready);
    EXPECT_EQ(again.job, got[0].job);
    EXPECT_EQ(jobs.list().size(), 1u);
  }
  // A new process over the same cache: ready at once, from the cache, no job, no callback.
  const std::size_t events_before = rec.size();
  MapSetCache reopened(dir.path());
  MapBuildJobs jobs(reopened, options_with(rec));
  const JobStatus cached = jobs.start(generic(), spec);
  EXPECT_EQ(cached.state, JobState::ready);
  EXPECT_TRUE(cached.from_cache);
  EXPECT_EQ(cached.job, 0u);
  EXPECT_EQ(cached.percent, 100);
  EXPECT_TRUE(cached.finished_at.has_value());
  EXPECT_EQ(jobs.status(key)->state, JobState::ready);
  std::this_thread::sleep_for(50ms);
  EXPECT_EQ(rec.size(), events_before);
  EXPECT_EQ(rec.count(key, JobState::building), 1);
}

TEST(MapBuildJobs, DifferentSpecsAreDifferentSets) {
  TempDir dir;
  MapSetCache cache(dir.path());
  Recorder rec;
  MapBuildJobs jobs(cache, options_with(rec));
  const MapSetSpec a = spec_of(all());
  MapSetSpec b = a;
  b.aggregate = Aggregate::sum;
  const JobStatus sa = jobs.start(generic(), a), sb = jobs.start(generic(), b);
  EXPECT_NE(sa.key, sb.key);
  EXPECT_NE(sa.job, sb.job);
  ASSERT_EQ(jobs.wait(sa.key, 60s)->state, JobState::ready);
  ASSERT_EQ(jobs.wait(sb.key, 60s)->state, JobState::ready);
  ASSERT_EQ(cache.list().size(), 2u);
  // The element maps are the same, the aggregates are not.
  const MapSet ma = cache.load(sa.key), mb = cache.load(sb.key);
  expect_same_bits(*ma.map("TeresMinor"), *mb.map("TeresMinor"));
  EXPECT_EQ(mb.map("cuff")->info.aggregate, "sum");
  EXPECT_GT(mb.manifest().entry("cuff")->max, ma.manifest().entry("cuff")->max);
}

TEST(MapBuildJobs, CancelStoresNothing) {
  TempDir dir;
  MapSetCache cache(dir.path());
  Recorder rec;
  MapBuildJobs jobs(cache, options_with(rec));
  const MapSetSpec long_spec = spec_of(all(), common::PoseGrid::standard());   // ~2.5 s on 2 cores
  const MapSetSpec queued_spec = spec_of({Element::teres_minor});
  const JobStatus a = jobs.start(generic(), long_spec);
  const JobStatus b = jobs.start(generic(), queued_spec);
  EXPECT_EQ(b.state, JobState::queued);
  // The queued one is dropped at once and never built.
  ASSERT_TRUE(jobs.cancel(b.key));
  EXPECT_EQ(jobs.status(b.key)->state, JobState::cancelled);
  // The building one stops at its next AR slice, mid-build.
  for (int n = 0; n < 20000; ++n) {
    const auto s = jobs.status(a.key);
    if (s->state == JobState::building && s->poses_done > 0) break;
    std::this_thread::sleep_for(1ms);
  }
  ASSERT_TRUE(jobs.cancel(a.key));
  const auto end = jobs.wait(a.key, 60s);
  ASSERT_EQ(end->state, JobState::cancelled);
  EXPECT_GT(end->poses_done, 0u);
  EXPECT_LT(end->poses_done, end->poses_total) << "the build was not cancelled mid-way";
  EXPECT_TRUE(end->finished_at.has_value());
  EXPECT_FALSE(jobs.cancel(a.key)) << "a finished job cannot be cancelled again";
  EXPECT_FALSE(cache.contains(a.key));
  EXPECT_FALSE(cache.contains(b.key));
  EXPECT_TRUE(dir.entries().empty()) << "the cancelled build left " << dir.entries().front();
  EXPECT_EQ(rec.count(b.key, JobState::building), 0);
  EXPECT_EQ(rec.count(b.key, JobState::cancelled), 1);
  EXPECT_EQ(rec.count(a.key, JobState::cancelled), 1);
  EXPECT_EQ(rec.count(a.key, JobState::ready), 0);
}

TEST(MapBuildJobs, DestructorCancelsQueuedAndBuildingJobs) {
  TempDir dir;
  Recorder rec;
  std::string ka, kb;
  {
    MapSetCache cache(dir.path());
    MapBuildJobs jobs(cache, options_with(rec));
    ka = jobs.start(generic(), spec_of(all(), common::PoseGrid::standard())).key;
    kb = jobs.start(generic(), spec_of({Element::teres_minor})).key;
    while (jobs.status(ka)->state != JobState::building) std::this_thread::sleep_for(1ms);
  }
  EXPECT_EQ(rec.count(ka, JobState::cancelled), 1);
  EXPECT_EQ(rec.count(kb, JobState::cancelled), 1);
  EXPECT_TRUE(dir.entries().empty());
}

TEST(MapSetCache, ReopenedCacheFindsAFinishedSetAndLoadsLazily) {
  TempDir dir;
  const MapSetSpec spec = spec_of({Element::supraspinatus_a, Element::supraspinatus_p}, coarse_grid(), {0.0, 0.3});
  std::string key;
  {
    MapSetCache cache(dir.path());
    MapSetBuildOptions o;
    o.threads = 2;
    const auto out = build_map_set(*generic(), spec, cache, o);
    ASSERT_FALSE(out.cancelled);
    key = out.manifest->key;
  }
  MapSetCache cache(dir.path());
  EXPECT_EQ(cache.cleaned_on_open(), 0u);
  ASSERT_TRUE(cache.check(key).complete) << cache.check(key).problem;
  ASSERT_EQ(cache.list().size(), 1u);
  EXPECT_EQ(cache.list()[0].key, key);
  EXPECT_TRUE(fs::exists(fs::path(dir.path()) / key / "manifest.json"));
  const MapSet set = cache.load(key);
  EXPECT_EQ(set.names(), (std::vector<std::string>{"Supraspinatus_A", "Supraspinatus_P", "supraspinatus"}));
  EXPECT_EQ(set.spec(), spec.canonical());
  // Nothing is read until asked for; a map stays in memory while someone holds it, and only that map.
  EXPECT_FALSE(set.is_loaded("supraspinatus"));
  {
    const auto tendon = set.map("supraspinatus");
    EXPECT_TRUE(set.is_loaded("supraspinatus"));
    EXPECT_FALSE(set.is_loaded("Supraspinatus_A"));
    EXPECT_EQ(set.map("supraspinatus").get(), tendon.get());
    const MapBuildResult direct = direct_build(spec);
    expect_same_bits(*tendon, direct.map("supraspinatus"));
    EXPECT_EQ(set.manifest().entry("supraspinatus")->min, *std::min_element(tendon->values.begin(), tendon->values.end()));
  }
  EXPECT_FALSE(set.is_loaded("supraspinatus"));
  // Names: outside the vocabulary → unknown_element; in it but not built → not_found.
  try {
    (void)set.map("Supraspinatus");
    ADD_FAILURE() << "no error";
  } catch (const common::Error& e) {
    EXPECT_EQ(e.code(), "unknown_element");
  }
  try {
    (void)set.map("cuff");
    ADD_FAILURE() << "no error";
  } catch (const common::Error& e) {
    EXPECT_EQ(e.kind(), common::ErrorKind::not_found);
    EXPECT_NE(std::string(e.what()).find("supraspinatus"), std::string::npos) << e.what();
  }
  // Removing it: gone for find, list and a new cache.
  EXPECT_TRUE(cache.remove(key));
  EXPECT_FALSE(cache.contains(key));
  EXPECT_TRUE(dir.entries().empty());
}

TEST(MapSetCache, WhatAKilledBuildLeavesIsNotASetAndIsCleanedOnOpen) {
  TempDir dir;
  const MapSetSpec spec = spec_of({Element::supraspinatus_a});
  const std::string key = map_set_key(spec);
  const MapBuildResult direct = direct_build(spec);
  // A killed build of the old kind: the key's directory with a map file but no manifest.
  fs::create_directories(fs::path(dir.path()) / key);
  maps::write_map_file((fs::path(dir.path()) / key / "Supraspinatus_A.cwmap").string(), direct.maps[0]);
  // A killed build of ours: a staging directory whose lock nobody holds.
  const fs::path dead = fs::path(dir.path()) / (".staging-" + key + "-999999-0-0");
  fs::create_directories(dead);
  std::ofstream(dead / ".lock").put('\n');
  maps::write_map_file((dead / "Supraspinatus_A.cwmap").string(), direct.maps[0]);
  {
    MapSetCache writer_cache(dir.path());
    EXPECT_EQ(writer_cache.cleaned_on_open(), 2u);
    EXPECT_FALSE(fs::exists(dead));
    EXPECT_FALSE(fs::exists(fs::path(dir.path()) / key));
  }
  fs::create_directories(fs::path(dir.path()) / key);
  maps::write_map_file((fs::path(dir.path()) / key / "Supraspinatus_A.cwmap").string(), direct.maps[0]);
  MapSetCache cache(dir.path());   // cleans it again
  fs::create_directories(fs::path(dir.path()) / key);
  maps::write_map_file((fs::path(dir.path()) / key / "Supraspinatus_A.cwmap").string(), direct.maps[0]);
  const auto c = cache.check(key);
  EXPECT_FALSE(c.complete);
  EXPECT_NE(c.problem.find("manifest.json is missing"), std::string::npos) << c.problem;
  EXPECT_FALSE(cache.find(key).has_value());
  EXPECT_TRUE(cache.list().empty());
  EXPECT_THROW((void)cache.load(key), common::Error);

  // A live writer's staging directory is kept (another cache object opening: another process, as far as flock
  // is concerned).
  MapSetCache::Writer w = cache.begin(spec);
  w.add(direct.maps[0]);
  EXPECT_EQ(MapSetCache(dir.path()).cleaned_on_open(), 1u);   // the manifest-less <key>/, not the live staging
  EXPECT_FALSE(cache.contains(key));
  const MapSetManifest m = w.commit({});
  EXPECT_TRUE(cache.contains(key));
  EXPECT_EQ(m.maps.size(), 1u);
  EXPECT_EQ(dir.entries(), std::vector<std::string>{key});
}

TEST(MapSetCache, ADamagedMapFileIsReportedByName) {
  TempDir dir;
  MapSetCache cache(dir.path());
  const MapSetSpec spec = spec_of({Element::supraspinatus_a, Element::supraspinatus_p});
  const std::string key = build_map_set(*generic(), spec, cache).manifest->key;
  const std::string file = (fs::path(dir.path()) / key / "Supraspinatus_P.cwmap").string();
  // One byte flipped among the values: the size and the stored checksum still match, the content does not.
  flip_byte(file, fs::file_size(file) / 2);
  ASSERT_TRUE(cache.check(key).complete);
  const MapSet set = cache.load(key);
  EXPECT_NO_THROW((void)set.map("Supraspinatus_A"));
  try {
    (void)set.map("Supraspinatus_P");
    ADD_FAILURE() << "a damaged map loaded";
  } catch (const maps::MapError& e) {
    EXPECT_NE(std::string(e.what()).find(file), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("checksum"), std::string::npos) << e.what();
  }
  EXPECT_THROW(cache.verify(key), maps::MapError);
  // A truncated file is seen without reading it: the set is not complete, and the problem names the file.
  fs::resize_file(file, fs::file_size(file) - 100);
  const auto c = cache.check(key);
  EXPECT_FALSE(c.complete);
  EXPECT_NE(c.problem.find(file), std::string::npos) << c.problem;
  EXPECT_FALSE(cache.find(key).has_value());
  // Started again, the set is rebuilt in its place.
  Recorder rec;
  MapBuildJobs jobs(cache, options_with(rec));
  const JobStatus s = jobs.start(generic(), spec);
  EXPECT_FALSE(s.from_cache);
  ASSERT_EQ(jobs.wait(key, 60s)->state, JobState::ready);
  EXPECT_NO_THROW(cache.verify(key));
  expect_set_equals_direct_build(cache, key, spec);
}

TEST(MapBuildJobs, ProgressIsMonotoneAndReaches100Percent) {
  TempDir dir;
  MapSetCache cache(dir.path());
  Recorder rec;
  MapBuildJobsOptions o = options_with(rec);
  common::ManualClock clock(common::parse_utc("2026-12-13T10:00:00Z").value());
  o.clock = &clock;
  // Simulated time moves 5 s when the build starts (the build itself takes a few hundred ms of real time).
  o.on_change = [&](const JobStatus& st) {
    if (st.state == JobState::building) clock.advance(5);
  };
  MapBuildJobs jobs(cache, o);
  const JobStatus s = jobs.start(generic(), spec_of(all(), slice_rich_grid()));
  EXPECT_EQ(s.eta_seconds, -1);
  EXPECT_EQ(common::format_utc(*s.queued_at), "2026-12-13T10:00:00.000Z");
  std::vector<JobStatus> seen;
  for (;;) {
    const auto now = jobs.status(s.key);
    seen.push_back(*now);
    if (is_final(now->state)) break;
    std::this_thread::sleep_for(2ms);
  }
  ASSERT_EQ(seen.back().state, JobState::ready) << seen.back().error;
  EXPECT_EQ(seen.back().percent, 100);
  EXPECT_EQ(seen.back().poses_done, seen.back().poses_total);
  EXPECT_EQ(seen.back().poses_total, 5760u);
  EXPECT_EQ(seen.back().eta_seconds, 0);
  int midway = 0;
  for (std::size_t n = 1; n < seen.size(); ++n) {
    EXPECT_GE(seen[n].percent, seen[n - 1].percent);
    EXPECT_GE(seen[n].poses_done, seen[n - 1].poses_done);
    if (seen[n].state == JobState::building && seen[n].percent > 0 && seen[n].percent < 100) {
      ++midway;
      EXPECT_GT(seen[n].poses_per_second, 0);
      EXPECT_GE(seen[n].eta_seconds, 0);
    }
  }
  EXPECT_GT(midway, 0) << "no status was seen mid-build (" << seen.size() << " polls)";
  std::printf("progress: %zu polls, %d mid-build, last rate %.0f poses/s\n", seen.size(), midway, seen[seen.size() - 2].poses_per_second);
  // Timestamps are the injected clock's: started before the 5 s advance, finished after it.
  EXPECT_EQ(common::format_utc(*seen.back().started_at), "2026-12-13T10:00:00.000Z");
  EXPECT_EQ(common::format_utc(*seen.back().finished_at), "2026-12-13T10:00:05.000Z");
  // As the API shows it: ISO times, null for what is unknown.
  const nlohmann::json j = job_status_json(seen.back());
  EXPECT_EQ(j["state"], "ready");
  EXPECT_EQ(j["finished_at"], "2026-12-13T10:00:05.000Z");
  EXPECT_EQ(j["percent"], 100.0);
  EXPECT_TRUE(j["error"].is_null());
  EXPECT_EQ(j["spec"]["elements"].size(), 8u);
  EXPECT_TRUE(job_status_json(s)["eta_seconds"].is_null());   // queued: no rate yet
}

TEST(MapBuildJobs, BadSpecsFailAtStartAndCreateNothing) {
  TempDir dir;
  MapSetCache cache(dir.path());
  Recorder rec;
  MapBuildJobs jobs(cache, options_with(rec));
  const auto field_of = [&](const MapSetSpec& s, std::shared_ptr<const model::Model> m = generic()) {
    try {
      (void)jobs.start(std::move(m), s);
    } catch (const common::Error& e) {
      EXPECT_GT(std::strlen(e.what()), 10u);
      return e.field().empty() ? e.code() : e.field();
    }
    return std::string("(accepted)");
  };
  EXPECT_EQ(field_of(spec_of({})), "elements");
  EXPECT_EQ(field_of(spec_of({Element::teres_minor, Element::teres_minor})), "elements");
  EXPECT_EQ(field_of(spec_of({Element::teres_minor}, coarse_grid(), {0.2, 0.1})), "activation_levels");
  EXPECT_EQ(field_of(spec_of({Element::teres_minor}, coarse_grid(), {0.0, 1.5})), "activation_levels");
  EXPECT_EQ(field_of(spec_of({Element::teres_minor}, coarse_grid(), {std::nan("")})), "activation_levels");
  // One map of 77,760 poses × 500 levels (311 MB) is over the bound per map.
  std::vector<double> many(500);
  for (std::size_t n = 0; n < many.size(); ++n) many[n] = static_cast<double>(n) / 1000;
  EXPECT_EQ(field_of(spec_of({Element::teres_minor}, common::PoseGrid::standard(), many)), "activation_levels");
  MapSetSpec bad_grid = spec_of({Element::teres_minor});
  bad_grid.grid.ar.step_deg = 0;
  EXPECT_EQ(field_of(bad_grid), "grid.ar");
  MapSetSpec bad_sha = spec_of({Element::teres_minor});
  bad_sha.model_sha256 = "ABC";
  EXPECT_EQ(field_of(bad_sha), "model_sha256");
  EXPECT_EQ(field_of(spec_of({Element::teres_minor}), nullptr), "model");
  // A model without the rotator-cuff muscles: ModelError naming the element, at start.
  const auto skeleton = std::make_shared<const model::Model>(
      model::read_model_file(std::string(CUFFWATCH_SOURCE_DIR) + "/data/models/right_arm_scaled_skeleton.cwmodel.json"));
  try {
    (void)jobs.start(skeleton, spec_of({Element::teres_minor}));
    ADD_FAILURE() << "a model without TeresMinor was accepted";
  } catch (const model::ModelError& e) {
    EXPECT_NE(std::string(e.what()).find("TeresMinor"), std::string::npos) << e.what();
  }
  EXPECT_TRUE(jobs.list().empty());
  EXPECT_EQ(rec.size(), 0u);
  EXPECT_TRUE(dir.entries().empty());
  EXPECT_FALSE(jobs.status(map_set_key(spec_of({Element::teres_minor}))).has_value());
}
