// The fit phase of a map-set job (issue 5, "Differentiable fit" and "Jobs"; docs/strain.md, "Fits of a set"): a
// set is ready as soon as its maps are stored, before any fit; the fits follow in the same job and are stored one
// file per map; cancelling the fit keeps the maps and the fits made so far, and a later start fits the rest; a
// new process over the same cache resumes the fits without rebuilding the maps; a damaged fit file is not a fit.
// The generic shoulder model, on coarse grids.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <stdexcept>
#include <thread>

#include <nlohmann/json.hpp>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/maps/map_file.hpp"
#include "cuffwatch/maps/render.hpp"
#include "cuffwatch/model/model_file.hpp"
#include "cuffwatch/strain/map_build_jobs.hpp"
#include "cuffwatch/strain/map_set_fits.hpp"

using namespace cuffwatch;
using namespace cuffwatch::strain;
namespace fs = std::filesystem;
using namespace std::chrono_literals;

namespace {

const std::string model_path = std::string(CUFFWATCH_SOURCE_DIR) + "/../shared/models/ThoracoscapularShoulderModel.osim";

const std::shared_ptr<const model::Model>& generic() {
  static const auto m = std::make_shared<const model::Model>(model::read_model_file(model_path));
  return m;
}
const std::string& generic_sha() {
  static const std::string s = [] {
    std::ifstream f(model_path, std::ios::binary);
    return model::sha256_hex(std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()));
  }();
  return s;
}

// 10 × 9 × 8 = 720 poses over the standard grid's range; and all 48 AR slices, coarse in PE and SE (a cancel
// lands between many slice fits).
common::PoseGrid coarse_grid() { return common::PoseGrid({-90, 20, 10}, {-20, 20, 9}, {0, 20, 8}); }
common::PoseGrid slice_rich_grid() { return common::PoseGrid({-90, 4, 48}, {-20, 15, 12}, {0, 15, 10}); }

MapSetSpec spec_of(std::vector<Element> elements, common::PoseGrid grid) {
  MapSetSpec s;
  s.model_sha256 = generic_sha();
  s.elements = std::move(elements);
  s.grid = grid;
  return s;
}
std::vector<Element> all() { return {all_elements.begin(), all_elements.end()}; }
std::vector<Element> supraspinatus() { return {Element::supraspinatus_a, Element::supraspinatus_p}; }

class TempDir {
 public:
  TempDir() {
    std::string t = (fs::temp_directory_path() / "cuffwatch-map-fits-XXXXXX").string();
    path_ = ::mkdtemp(t.data());
  }
  ~TempDir() { fs::remove_all(path_); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

MapBuildJobsOptions two_threads() {
  MapBuildJobsOptions o;
  o.threads = 2;
  return o;
}

JobStatus wait_until_fitting(const MapBuildJobs& jobs, const std::string& key) {
  for (int n = 0; n < 6000; ++n) {
    const auto s = jobs.status(key);
    if (s && (s->fits.status == "fitting" && s->fits.slices_done > 0)) return *s;
    if (s && s->fits.status == "ready") break;
    std::this_thread::sleep_for(5ms);
  }
  ADD_FAILURE() << "the fit phase never ran";
  return {};
}

// The set built and fitted in `cache` (a job run to its end): its manifest.
MapSetManifest built_and_fitted(MapSetCache& cache, const MapSetSpec& spec) {
  MapBuildJobs jobs(cache, two_threads());
  jobs.start(generic(), spec);
  const auto s = jobs.wait_fits(map_set_key(spec), 300s);
  if (!s || s->fits.status != "ready") throw std::runtime_error("map set " + map_set_key(spec) + ": the fits did not finish");
  return *cache.find(map_set_key(spec));
}

}  // namespace

TEST(MapSetFits, SetIsReadyBeforeItsFitsAndTheFitsFollow) {
  TempDir dir;
  MapSetCache cache(dir.path());
  const MapSetSpec spec = spec_of(all(), coarse_grid());
  const std::string key = map_set_key(spec);
  std::mutex m;
  bool saw_ready = false;
  std::size_t fits_at_ready = 99;
  MapBuildJobsOptions o = two_threads();
  // The callback runs on the worker before it goes on, so the fit phase cannot have begun while it looks.
  o.on_change = [&](const JobStatus& s) {
    if (s.state != JobState::ready) return;
    std::lock_guard lock(m);
    saw_ready = true;
    fits_at_ready = read_map_set_fits(cache, key).maps.size();
    EXPECT_EQ(cache.load(key).map("cuff")->grid, spec.grid) << "a ready set's maps are readable at once";
    EXPECT_EQ(s.percent, 100) << "the top-level progress is the maps'";
    EXPECT_EQ(s.fits.status, "pending");
  };
  MapBuildJobs jobs(cache, o);
  jobs.start(generic(), spec);
  const auto maps_ready = jobs.wait(key, 120s);
  ASSERT_TRUE(maps_ready);
  EXPECT_EQ(maps_ready->state, JobState::ready);
  {
    std::lock_guard lock(m);
    EXPECT_TRUE(saw_ready);
    EXPECT_EQ(fits_at_ready, 0u) << "ready with no fit stored: the maps do not wait for the fits";
  }
  const auto done = jobs.wait_fits(key, 300s);
  ASSERT_TRUE(done);
  EXPECT_EQ(done->fits.status, "ready");
  EXPECT_EQ(done->fits.percent, 100);
  EXPECT_EQ(done->fits.maps_done, 13u);
  EXPECT_EQ(done->fits.maps_total, 13u);
  const MapSetManifest mf = *cache.find(key);
  EXPECT_TRUE(read_map_set_fits(cache, key).complete(mf));
  // Each stored fit is fit_map_along_ar of its map with the set's options, bit for bit (here on 1 thread: the
  // chains give the same bits whatever the thread count), with K = 3.
  for (const char* name : {"Supraspinatus_A", "supraspinatus", "cuff"}) {
    const maps::MapFit stored = load_map_set_fit(cache, mf, name);
    maps::MapFitOptions fo;
    fo.fit = map_set_fit_options();
    fo.threads = 1;
    const maps::MapFitRun again = fit_map_along_ar(*cache.load(key).map(name), kMapSetFitK, fo);
    EXPECT_EQ(stored, again.fit) << name;
    EXPECT_EQ(stored.K, 3);
  }
}

TEST(MapSetFits, CancelDuringFittingKeepsTheMapsAndAStartFitsTheRest) {
  TempDir dir;
  MapSetCache cache(dir.path());
  const MapSetSpec spec = spec_of(supraspinatus(), slice_rich_grid());
  const std::string key = map_set_key(spec);
  std::atomic<int> builds{0};
  MapBuildJobsOptions o = two_threads();
  o.on_change = [&](const JobStatus& s) { builds += s.state == JobState::building; };
  MapBuildJobs jobs(cache, o);
  jobs.start(generic(), spec);
  wait_until_fitting(jobs, key);
  EXPECT_TRUE(jobs.cancel(key)) << "a running fit can be cancelled";
  const auto cancelled = jobs.wait_fits(key, 120s);
  ASSERT_TRUE(cancelled);
  EXPECT_EQ(cancelled->state, JobState::ready) << "cancelling the fit leaves the maps ready";
  EXPECT_EQ(cancelled->fits.status, "cancelled");
  const MapSetManifest mf = *cache.find(key);
  const MapSetFits part = read_map_set_fits(cache, key);
  EXPECT_FALSE(part.complete(mf)) << "never a set that claims fits it does not have";
  EXPECT_LT(cancelled->fits.maps_done, 3u);
  EXPECT_EQ(cancelled->fits.maps_done, part.maps.size());
  // A map without its fit: the fit is refused as pending, its map still served.
  const std::string missing = [&] {
    for (const auto& e : mf.maps)
      if (!part.entry(e.name)) return e.name;
    return std::string();
  }();
  try {
    load_map_set_fit(cache, mf, missing);
    ADD_FAILURE() << "a fit that is not stored was served";
  } catch (const common::Error& e) {
    EXPECT_STREQ(e.code().c_str(), "fits_pending");
  }
  EXPECT_NO_THROW(cache.load(key).map(missing));
  EXPECT_FALSE(jobs.cancel(key)) << "nothing left to cancel";

  // A later start fits the rest; the maps are not built again.
  const JobStatus restarted = jobs.start(generic(), spec);
  EXPECT_EQ(restarted.state, JobState::ready);
  EXPECT_EQ(restarted.fits.status, "pending");
  const auto done = jobs.wait_fits(key, 300s);
  ASSERT_TRUE(done);
  EXPECT_EQ(done->fits.status, "ready");
  EXPECT_TRUE(read_map_set_fits(cache, key).complete(mf));
  EXPECT_EQ(builds.load(), 1) << "the maps were built once";
  EXPECT_EQ(cache.find(key)->created_at, mf.created_at) << "the set's maps are the ones stored first";
}

TEST(MapSetFits, ANewProcessResumesTheFitsWithoutRebuildingTheMaps) {
  TempDir dir;
  const MapSetSpec spec = spec_of(supraspinatus(), slice_rich_grid());
  const std::string key = map_set_key(spec);
  std::string created;
  {
    MapSetCache cache(dir.path());
    MapBuildJobs jobs(cache, two_threads());
    jobs.start(generic(), spec);
    ASSERT_EQ(jobs.wait(key, 120s)->state, JobState::ready);
    created = cache.find(key)->created_at;
  }   // stopped with the fits pending or under way
  MapSetCache cache(dir.path());
  EXPECT_TRUE(cache.contains(key)) << "the maps survive the stop";
  std::atomic<int> builds{0};
  MapBuildJobsOptions o = two_threads();
  o.on_change = [&](const JobStatus& s) { builds += s.state == JobState::building; };
  MapBuildJobs jobs(cache, o);
  const auto before = jobs.status(key);
  ASSERT_TRUE(before);
  EXPECT_EQ(before->state, JobState::ready);
  if (before->fits.status != "ready") {
    EXPECT_EQ(before->fits.status, "none") << "not fitted and nothing fitting until a start";
    const JobStatus s = jobs.start(generic(), spec);
    EXPECT_EQ(s.state, JobState::ready);
    EXPECT_TRUE(s.from_cache);
    EXPECT_EQ(s.fits.status, "pending");
  }
  const auto done = jobs.wait_fits(key, 300s);
  ASSERT_TRUE(done);
  EXPECT_EQ(done->fits.status, "ready");
  EXPECT_EQ(builds.load(), 0) << "no map was rebuilt";
  EXPECT_EQ(cache.find(key)->created_at, created);
  EXPECT_TRUE(read_map_set_fits(cache, key).complete(*cache.find(key)));
}

TEST(MapSetFits, ADamagedFitFileIsNotAFitAndIsMadeAgain) {
  TempDir dir;
  MapSetCache cache(dir.path());
  const MapSetSpec spec = spec_of({Element::teres_minor}, coarse_grid());
  const std::string key = map_set_key(spec);
  const MapSetManifest mf = built_and_fitted(cache, spec);
  const MapSetFitEntry e = *read_map_set_fits(cache, key).entry("TeresMinor");
  const fs::path file = fs::path(cache.directory_of(key)) / e.file;
  {
    std::fstream f(file, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(e.bytes - 5));
    f.put('\x5a');
  }
  EXPECT_EQ(read_map_set_fits(cache, key).entry("TeresMinor"), nullptr) << "a fit whose checksum differs is not listed";
  EXPECT_TRUE(cache.contains(key)) << "the maps are not affected";
  MapBuildJobs jobs(cache, two_threads());
  EXPECT_NE(jobs.status(key)->fits.status, "ready");
  jobs.start(generic(), spec);
  EXPECT_EQ(jobs.wait_fits(key, 120s)->fits.status, "ready");
  EXPECT_NO_THROW(load_map_set_fit(cache, mf, "TeresMinor"));
}

TEST(MapSetFits, AnchorLevelsAreTheOldFittedLevels) {
  EXPECT_EQ(fit_anchor_levels(5), (std::vector<std::size_t>{0, 1, 2, 3, 4}));
  EXPECT_EQ(fit_anchor_levels(kFitAnchorLevels).size(), kFitAnchorLevels);
  EXPECT_EQ(fit_anchor_levels(12), (std::vector<std::size_t>{0, 2, 4, 6, 8, 10, 11}));
  EXPECT_EQ(fit_anchor_levels(100), (std::vector<std::size_t>{0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 99}));
  MapSetSpec passive = spec_of({Element::teres_minor}, coarse_grid());
  EXPECT_TRUE(map_set_fit_levels(passive).empty());
}

// Every level of an active set has its own stored fit (issue 5: "per AR slice and per activation level ... the
// fit error per slice stored with it"), and the fit's answer at a level is that level's fit, not a blend of
// fitted levels around it. 25 levels: 9 anchor levels fitted along AR, two levels between each pair of anchors
// chained along the levels.
TEST(MapSetFits, EveryLevelOfAnActiveSetHasItsFitTheSameOnOneAndTwoThreads) {
  TempDir dir;
  MapSetCache cache(dir.path());
  MapSetSpec spec = spec_of({Element::teres_minor}, coarse_grid());
  for (int l = 0; l < 25; ++l) spec.activation_levels.push_back(0.025 * l);
  const std::size_t L = spec.activation_levels.size();
  std::vector<std::size_t> every(L);
  for (std::size_t l = 0; l < L; ++l) every[l] = l;
  EXPECT_EQ(map_set_fit_levels(spec), every);
  const std::vector<std::size_t> anchors = fit_anchor_levels(L);
  ASSERT_EQ(anchors, (std::vector<std::size_t>{0, 3, 6, 9, 12, 15, 18, 21, 24}));
  MapBuildJobs jobs(cache, two_threads());
  const std::string key = map_set_key(spec);
  jobs.start(generic(), spec);
  ASSERT_EQ(jobs.wait_fits(key, 300s)->fits.status, "ready");
  const MapSetManifest mf = *cache.find(key);
  const maps::MapFit stored = load_map_set_fit(cache, mf, "TeresMinor");
  const std::shared_ptr<const maps::ScalarMap> map = cache.load(key).map("TeresMinor");
  EXPECT_EQ(stored.activation_levels, spec.activation_levels);
  ASSERT_EQ(stored.slices.size(), static_cast<std::size_t>(spec.grid.ar.count) * L);

  // Each slice's stored RMSE is its fit's error over that slice's nodes; the listing's figures are over them all.
  double max_rmse = 0;
  for (int i = 0; i < spec.grid.ar.count; ++i)
    for (std::size_t l = 0; l < L; ++l) {
      const maps::SliceFit& f = stored.at(i, static_cast<int>(l));
      const maps::MapSlice s = maps::slice_of(*map, i, static_cast<int>(l));
      double sum2 = 0;
      for (int j = 0; j < s.pe_count; ++j)
        for (int k = 0; k < s.se_count; ++k) sum2 += std::pow(f.value(s.pe_deg(j), s.se_deg(k)) - s.at(j, k), 2);
      EXPECT_NEAR(f.rmse_pp, std::sqrt(sum2 / static_cast<double>(s.values.size())), 1e-12) << "AR " << i << ", level " << l;
      EXPECT_EQ(f.g.size(), 3u);
      max_rmse = std::max(max_rmse, f.rmse_pp);
      // The fit asked at an AR node and at this level is this slice's fit, on and off the PE/SE nodes.
      for (const auto& [pe, se] : {std::pair{s.pe_deg(2), s.se_deg(3)}, std::pair{s.pe_deg(4) + 7.0, s.se_deg(5) + 3.0}}) {
        const maps::FitSample at = stored.evaluate(spec.grid.ar.node(i), pe, se, spec.activation_levels[l]);
        EXPECT_NEAR(at.value, f.value(pe, se), 1e-9) << "AR " << i << ", level " << l;
      }
    }
  EXPECT_EQ(read_map_set_fits(cache, key).entry("TeresMinor")->max_rmse, max_rmse);
  EXPECT_EQ(stored.max_rmse_pp(), max_rmse);

  maps::MapFitOptions fo;
  fo.fit = map_set_fit_options();
  fo.threads = 1;
  EXPECT_EQ(fit_map_along_ar(*map, kMapSetFitK, fo).fit, stored) << "1 thread vs the job's 2";

  // The anchor levels get exactly the fit a map of those levels alone gets (the fit sets had before every level
  // was fitted), so no slice there is worse than it was.
  std::vector<double> lv;
  for (std::size_t l : anchors) lv.push_back(spec.activation_levels[l]);
  maps::ScalarMap sub(map->grid, lv, map->info);
  for (std::size_t p = 0; p < map->grid.size(); ++p)
    for (std::size_t q = 0; q < anchors.size(); ++q) sub.values[p * anchors.size() + q] = map->values[p * L + anchors[q]];
  const maps::MapFit alone = fit_map_along_ar(sub, kMapSetFitK, fo).fit;
  for (int i = 0; i < spec.grid.ar.count; ++i)
    for (std::size_t q = 0; q < anchors.size(); ++q)
      EXPECT_EQ(stored.at(i, static_cast<int>(anchors[q])), alone.at(i, static_cast<int>(q))) << "AR " << i << ", anchor " << q;
}

namespace {

// Points the set's fits.json entry of `name` at `file` (its size and trailing checksum listed), as a listing of an
// earlier build would.
void list_fit_file(const MapSetCache& cache, const std::string& key, const std::string& name, const std::string& file) {
  const fs::path dir = cache.directory_of(key);
  std::ifstream in(dir / "fits.json");
  nlohmann::json j = nlohmann::json::parse(in);
  in.close();
  for (auto& e : j["maps"])
    if (e["name"] == name) {
      e["file"] = file;
      e["bytes"] = fs::file_size(dir / file);
      e["checksum"] = map_file_checksum(dir / file, fs::file_size(dir / file));
    }
  std::ofstream(dir / "fits.json") << j.dump(2);
}

template <class F>
std::string map_error_of(F&& f) {
  try {
    f();
  } catch (const maps::MapError& e) {
    return e.what();
  }
  return "no MapError";
}

}  // namespace

// A set's fit file holds the fit alone and names the map file it was fitted from (the manifest's checksum of it):
// on this 720-pose grid at 10 levels already a fraction of the map's bytes (on the standard grid at 100 levels,
// 0.77 MB instead of the 63 MB the map with its fit took: map_fit_file_test).
TEST(MapSetFits, AFitFileHoldsTheFitAloneNamingItsMapFile) {
  TempDir dir;
  MapSetCache cache(dir.path());
  MapSetSpec spec = spec_of({Element::teres_minor}, coarse_grid());
  for (int l = 0; l < 10; ++l) spec.activation_levels.push_back(0.05 * l);
  const std::string key = map_set_key(spec);
  const MapSetManifest mf = built_and_fitted(cache, spec);
  const MapSetFits fits = read_map_set_fits(cache, key);
  for (const MapSetEntry& m : mf.maps) {
    const MapSetFitEntry& e = *fits.entry(m.name);
    EXPECT_EQ(e.file, m.name + ".cwfit");
    const fs::path file = fs::path(cache.directory_of(key)) / e.file;
    const maps::MapFitFileContents c = maps::read_map_fit_file(file.string());
    EXPECT_EQ(c.map_checksum, m.checksum);
    EXPECT_EQ(c.map.info, cache.load(key).map(m.name)->info);
    EXPECT_TRUE(c.fit == load_map_set_fit(cache, mf, m.name));
    const std::size_t F = 10 * 10 * (5 * kMapSetFitK + 5);   // AR slices × levels × columns
    EXPECT_LT(e.bytes, 20 + 8 * F + 32 + 4096) << "the fit and a header";
    EXPECT_LT(e.bytes * 3, m.bytes) << "the map's values are not in it";
    EXPECT_FALSE(fs::exists(fs::path(cache.directory_of(key)) / (m.name + ".fit.cwmap")));
  }
}

// A listing written before fit files held the fit alone names <name>.fit.cwmap, the map with its fit: such a set
// keeps its fits (no refit), each still checked against the manifest; a damaged file of either kind is refused
// naming it; fitting that map again replaces the old file with a fit file.
TEST(MapSetFits, AnOldMapAndFitFileStillLoadsAndIsCheckedLikeAFitFile) {
  TempDir dir;
  MapSetCache cache(dir.path());
  const MapSetSpec spec = spec_of({Element::teres_minor}, coarse_grid());
  const std::string key = map_set_key(spec);
  const MapSetManifest mf = built_and_fitted(cache, spec);
  const fs::path set_dir = cache.directory_of(key);
  const maps::MapFit fit = load_map_set_fit(cache, mf, "TeresMinor");
  const std::shared_ptr<const maps::ScalarMap> map = cache.load(key).map("TeresMinor");
  const std::string old_file = "TeresMinor.fit.cwmap";
  maps::write_map_file((set_dir / old_file).string(), *map, &fit);
  list_fit_file(cache, key, "TeresMinor", old_file);
  fs::remove(set_dir / "TeresMinor.cwfit");
  ASSERT_NE(read_map_set_fits(cache, key).entry("TeresMinor"), nullptr);
  EXPECT_TRUE(load_map_set_fit(cache, mf, "TeresMinor") == fit) << "the old file's fit, bit for bit";
  {
    MapBuildJobs jobs(cache, two_threads());
    EXPECT_EQ(jobs.status(key)->fits.status, "ready") << "nothing to fit again";
  }

  // The old kind checked as before: a map of another model is not this set's fit.
  maps::ScalarMap foreign = *map;
  foreign.info.model_sha256 = std::string(64, 'e');
  maps::write_map_file((set_dir / old_file).string(), foreign, &fit);
  list_fit_file(cache, key, "TeresMinor", old_file);
  std::string e = map_error_of([&] { (void)load_map_set_fit(cache, mf, "TeresMinor"); });
  EXPECT_NE(e.find((set_dir / old_file).string()), std::string::npos) << e;
  EXPECT_NE(e.find("built from model eeee"), std::string::npos) << e;

  // A flipped byte inside either kind of file (the listing's size and trailing checksum still match): refused.
  maps::write_map_file((set_dir / old_file).string(), *map, &fit);
  list_fit_file(cache, key, "TeresMinor", old_file);
  const auto flip_middle = [&](const std::string& file) {
    std::fstream f(set_dir / file, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(fs::file_size(set_dir / file) / 2));
    f.put('\x5a');
  };
  flip_middle(old_file);
  ASSERT_NE(read_map_set_fits(cache, key).entry("TeresMinor"), nullptr);
  e = map_error_of([&] { (void)load_map_set_fit(cache, mf, "TeresMinor"); });
  EXPECT_NE(e.find((set_dir / old_file).string() + ": checksum mismatch"), std::string::npos) << e;

  // Fitting the map again stores a fit file and removes the old one.
  const MapSetFitEntry stored = store_map_set_fit(cache, mf, *map, fit, 1.0);
  EXPECT_EQ(stored.file, "TeresMinor.cwfit");
  EXPECT_FALSE(fs::exists(set_dir / old_file));
  EXPECT_TRUE(load_map_set_fit(cache, mf, "TeresMinor") == fit);
  flip_middle(stored.file);
  e = map_error_of([&] { (void)load_map_set_fit(cache, mf, "TeresMinor"); });
  EXPECT_NE(e.find((set_dir / stored.file).string() + ": checksum mismatch"), std::string::npos) << e;

  // A fit file of another file of the map (another checksum than the manifest's), or of another map: refused.
  maps::write_map_fit_file((set_dir / stored.file).string(), *map, fit, std::string(64, 'a'));
  list_fit_file(cache, key, "TeresMinor", stored.file);
  e = map_error_of([&] { (void)load_map_set_fit(cache, mf, "TeresMinor"); });
  EXPECT_NE(e.find((set_dir / stored.file).string() + ": not the fit set"), std::string::npos) << e;
  EXPECT_NE(e.find("fitted from another file of 'TeresMinor'"), std::string::npos) << e;
  maps::write_map_fit_file((set_dir / stored.file).string(), *cache.load(key).map("teres_minor"), fit, mf.entry("TeresMinor")->checksum);
  list_fit_file(cache, key, "TeresMinor", stored.file);
  e = map_error_of([&] { (void)load_map_set_fit(cache, mf, "TeresMinor"); });
  EXPECT_NE(e.find("it holds 'teres_minor'"), std::string::npos) << e;
}
