#include "cuffwatch/strain/map_set_cache.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sodium.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include "cuffwatch/common/error.hpp"
#include "cuffwatch/common/time_format.hpp"
#include "cuffwatch/maps/map_file.hpp"
#include "cuffwatch/common/atomic_file.hpp"

namespace cuffwatch::strain {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr const char* kManifest = "manifest.json";
constexpr const char* kLock = ".lock";
constexpr const char* kStagingPrefix = ".staging-";
constexpr const char* kRemovingPrefix = ".removing-";
constexpr const char* kManifestFormat = "cuffwatch.map_set";
constexpr int kManifestVersion = 1;
// A staging directory without its lock file is a writer that died between mkdir and flock, or one that is
// about to take the lock: only one older than this is taken for dead.
constexpr auto kUnlockedStagingAge = std::chrono::seconds(60);

bool is_key(const std::string& s) {
  return s.size() == 64 && std::all_of(s.begin(), s.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

std::string errno_text() { return std::strerror(errno); }

[[noreturn]] void io_error(const std::string& what) { throw common::Error(common::ErrorKind::internal, "map_cache_io", what); }

// A name no other writer in this or another process picks: pid, a counter and a random suffix.
std::string unique_suffix() {
  static std::atomic<unsigned> counter{0};
  static thread_local std::mt19937_64 rng{std::random_device{}()};
  return std::to_string(::getpid()) + "-" + std::to_string(counter++) + "-" + std::to_string(rng() % 1000000);
}

void write_file_atomically(const fs::path& path, const std::string& bytes) {
  try {
    common::write_file_atomically(path, bytes);
  } catch (const common::Error& e) {
    io_error(e.what());
  }
}

std::string read_text(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}


json manifest_json(const MapSetManifest& m) {
  json maps = json::array();
  for (const auto& e : m.maps)
    maps.push_back({{"name", e.name}, {"file", e.file}, {"aggregate", e.aggregate}, {"bytes", e.bytes}, {"checksum", e.checksum},
                    {"map_key", e.map_key}, {"min", e.min}, {"max", e.max}});
  return {{"format", kManifestFormat},
          {"version", kManifestVersion},
          {"key", m.key},
          {"spec", map_set_spec_json(m.spec)},
          {"created_at", m.created_at},
          {"build", {{"seconds", m.build_seconds}, {"threads", m.build_threads}, {"unconverged", m.unconverged}}},
          {"maps", maps}};
}

// The manifest of `dir`, or the reason it is not a complete set's.
std::optional<MapSetManifest> read_manifest(const fs::path& dir, const std::string& key, std::string& problem) {
  const fs::path mp = dir / kManifest;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return problem = "no map set " + key + " in the cache", std::nullopt;
  if (!fs::is_regular_file(mp, ec)) return problem = mp.string() + " is missing (an unfinished build)", std::nullopt;
  MapSetManifest m;
  try {
    const json j = json::parse(read_text(mp));
    if (j.value("format", "") != kManifestFormat || j.value("version", 0) != kManifestVersion)
      return problem = mp.string() + ": not a cuffwatch map-set manifest of version " + std::to_string(kManifestVersion), std::nullopt;
    m.key = j.at("key").get<std::string>();
    m.spec = map_set_spec_from_json(j.at("spec"));
    m.created_at = j.at("created_at").get<std::string>();
    const json& b = j.at("build");
    m.build_seconds = b.at("seconds").get<double>();
    m.build_threads = b.at("threads").get<unsigned>();
    m.unconverged = b.at("unconverged").get<int>();
    for (const json& e : j.at("maps")) {
      MapSetEntry x;
      x.name = e.at("name").get<std::string>();
      x.file = e.at("file").get<std::string>();
      x.aggregate = e.at("aggregate").get<std::string>();
      x.bytes = e.at("bytes").get<std::uint64_t>();
      x.checksum = e.at("checksum").get<std::string>();
      x.map_key = e.at("map_key").get<std::string>();
      x.min = e.at("min").get<double>();
      x.max = e.at("max").get<double>();
      m.maps.push_back(std::move(x));
    }
  } catch (const std::exception& e) {
    return problem = mp.string() + ": unreadable manifest: " + e.what(), std::nullopt;
  }
  if (m.key != key) return problem = mp.string() + ": lists key " + m.key + ", not its directory's", std::nullopt;
  if (map_set_key(m.spec) != key) return problem = mp.string() + ": its spec does not hash to " + key, std::nullopt;
  const auto names = map_set_map_names(m.spec);
  if (names.size() != m.maps.size()) return problem = mp.string() + ": lists " + std::to_string(m.maps.size()) + " maps, the spec makes " + std::to_string(names.size()), std::nullopt;
  for (std::size_t n = 0; n < names.size(); ++n) {
    const MapSetEntry& e = m.maps[n];
    if (e.name != names[n] || e.file != e.name + maps::kMapFileExtension)
      return problem = mp.string() + ": map " + std::to_string(n) + " is '" + e.name + "' (" + e.file + "), the spec makes '" + names[n] + "'", std::nullopt;
    const fs::path f = dir / e.file;
    const auto size = fs::file_size(f, ec);
    if (ec) return problem = f.string() + " is missing", std::nullopt;
    if (size != e.bytes)
      return problem = f.string() + ": " + std::to_string(size) + " bytes, the manifest says " + std::to_string(e.bytes) + " (truncated or replaced)", std::nullopt;
    if (map_file_checksum(f, size) != e.checksum) return problem = f.string() + ": checksum differs from the manifest's (replaced or damaged)", std::nullopt;
  }
  return m;
}

bool older_than(const fs::path& p, std::chrono::seconds age) {
  std::error_code ec;
  const auto t = fs::last_write_time(p, ec);
  return !ec && fs::file_time_type::clock::now() - t > age;
}

}  // namespace

MapSetCache::MapSetCache(std::string root, const common::Clock* clock) : root_(std::move(root)), clock_(clock) {
  std::error_code ec;
  fs::create_directories(root_, ec);
  if (!fs::is_directory(root_)) io_error("map-set cache: cannot create the directory " + root_ + (ec ? ": " + ec.message() : ""));
  std::vector<fs::path> entries;   // listed first: removing while iterating a directory is unspecified
  for (const auto& d : fs::directory_iterator(root_, ec))
    if (d.is_directory(ec)) entries.push_back(d.path());
  for (const fs::path& d : entries) {
    const std::string n = d.filename().string();
    bool dead = false;
    if (n.rfind(kRemovingPrefix, 0) == 0) {
      dead = true;
    } else if (n.rfind(kStagingPrefix, 0) == 0) {
      // The writer holds an flock on its lock file while it lives; the kernel drops it when the process dies.
      const fs::path lock = d / kLock;
      const int fd = ::open(lock.c_str(), O_RDWR | O_CLOEXEC);
      if (fd >= 0) {
        dead = ::flock(fd, LOCK_EX | LOCK_NB) == 0;
        ::close(fd);
      } else {
        dead = older_than(d, kUnlockedStagingAge);
      }
    } else if (is_key(n)) {
      dead = !fs::exists(d / kManifest, ec);   // sets are renamed into place with their manifest
    }
    if (dead) {
      fs::remove_all(d, ec);
      if (!ec) ++cleaned_;
    }
  }
}

std::string MapSetCache::directory_of(const std::string& key) const { return (fs::path(root_) / key).string(); }

MapSetCache::Check MapSetCache::check(const std::string& key) const {
  if (!is_key(key)) return {false, "'" + key.substr(0, 80) + "' is not a map-set key (64 lower-case hex digits)"};
  Check c;
  c.complete = read_manifest(directory_of(key), key, c.problem).has_value();
  return c;
}

std::optional<MapSetManifest> MapSetCache::find(const std::string& key) const {
  if (!is_key(key)) return std::nullopt;
  std::string problem;
  return read_manifest(directory_of(key), key, problem);
}

MapSet MapSetCache::load(const std::string& key) const {
  if (!is_key(key)) throw common::invalid_field("key", "'" + key.substr(0, 80) + "' is not a map-set key (64 lower-case hex digits)");
  std::string problem;
  auto m = read_manifest(directory_of(key), key, problem);
  if (!m) throw common::Error(common::ErrorKind::not_found, "not_found", "map set " + key + " is not in the cache: " + problem);
  return MapSet(directory_of(key), std::move(*m));
}

void MapSetCache::verify(const std::string& key) const {
  const MapSet set = load(key);
  for (const std::string& n : set.names()) (void)set.map(n);
}

std::vector<MapSetManifest> MapSetCache::list() const {
  std::vector<std::string> keys;
  std::error_code ec;
  for (const auto& d : fs::directory_iterator(root_, ec))
    if (is_key(d.path().filename().string())) keys.push_back(d.path().filename().string());
  std::sort(keys.begin(), keys.end());
  std::vector<MapSetManifest> out;
  for (const auto& k : keys)
    if (auto m = find(k)) out.push_back(std::move(*m));
  return out;
}

bool MapSetCache::remove(const std::string& key) {
  if (!is_key(key)) return false;
  const fs::path dir = directory_of(key), aside = fs::path(root_) / (std::string(kRemovingPrefix) + key + "-" + unique_suffix());
  if (::rename(dir.c_str(), aside.c_str()) != 0) {
    if (errno == ENOENT) return false;
    io_error("map-set cache: cannot remove " + dir.string() + ": " + errno_text());
  }
  common::fsync_directory(root_);
  std::error_code ec;
  fs::remove_all(aside, ec);   // a leftover is cleaned by the next open
  return true;
}

MapSetCache::Writer MapSetCache::begin(const MapSetSpec& spec_in) const {
  MapSetSpec spec = spec_in.canonical();
  spec.validate();
  std::string key = map_set_key(spec);
  return Writer(*this, std::move(spec), std::move(key));
}

MapSetManifest MapSetCache::store(const MapSetSpec& spec, const std::vector<maps::ScalarMap>& maps, const BuildFigures& figures) {
  Writer w = begin(spec);
  for (const auto& m : maps) w.add(m);
  return w.commit(figures);
}

MapSetCache::Writer::Writer(const MapSetCache& cache, MapSetSpec spec, std::string key)
    : cache_(&cache), spec_(std::move(spec)), key_(std::move(key)), names_(map_set_map_names(spec_)) {
  staging_ = (fs::path(cache.root_) / (std::string(kStagingPrefix) + key_ + "-" + unique_suffix())).string();
  if (::mkdir(staging_.c_str(), 0755) != 0) io_error("map-set cache: cannot create " + staging_ + ": " + errno_text());
  const fs::path lock = fs::path(staging_) / kLock;
  lock_fd_ = ::open(lock.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (lock_fd_ < 0 || ::flock(lock_fd_, LOCK_EX) != 0) {
    const std::string why = errno_text();
    abort();
    io_error("map-set cache: cannot lock " + lock.string() + ": " + why);
  }
}

MapSetCache::Writer::Writer(Writer&& o) noexcept
    : cache_(o.cache_), spec_(std::move(o.spec_)), key_(std::move(o.key_)), staging_(std::move(o.staging_)),
      names_(std::move(o.names_)), entries_(std::move(o.entries_)), lock_fd_(o.lock_fd_), done_(o.done_) {
  o.lock_fd_ = -1;
  o.done_ = true;
}

MapSetCache::Writer::~Writer() { abort(); }

void MapSetCache::Writer::abort() noexcept {
  if (!done_) {
    std::error_code ec;
    fs::remove_all(staging_, ec);
    done_ = true;
  }
  if (lock_fd_ >= 0) ::close(lock_fd_), lock_fd_ = -1;
}

std::string MapSetCache::Writer::staged_path(const std::string& name) const {
  for (const auto& e : entries_)
    if (e.name == name) return (fs::path(staging_) / e.file).string();
  throw common::not_found("staged map '" + name + "' of map set " + key_);
}

void MapSetCache::Writer::add(const maps::ScalarMap& map) {
  if (done_) throw maps::MapError("map set " + key_ + ": add() after commit or abort");
  const std::string where = "map set " + key_ + ": map '" + map.info.element + "'";
  const auto at = std::find(names_.begin(), names_.end(), map.info.element);
  if (at == names_.end()) {
    std::string list;
    for (const auto& n : names_) list += (list.empty() ? "" : ", ") + n;
    throw maps::MapError(where + ": not one of the set's maps (" + list + ")");
  }
  for (const auto& e : entries_)
    if (e.name == map.info.element) throw maps::MapError(where + ": added twice");
  const std::string& want = *at;
  const bool is_element = static_cast<std::size_t>(at - names_.begin()) < spec_.elements.size();
  const std::string aggregate = is_element ? "element" : std::string(name(spec_.aggregate));
  if (map.info.aggregate != aggregate) throw maps::MapError(where + ": aggregate '" + map.info.aggregate + "', the spec makes '" + aggregate + "'");
  if (!(map.grid == spec_.grid)) throw maps::MapError(where + ": another grid than the spec's");
  if (map.activation_levels != spec_.activation_levels) throw maps::MapError(where + ": other activation levels than the spec's");
  if (map.info.model_sha256 != spec_.model_sha256) throw maps::MapError(where + ": built from model " + map.info.model_sha256 + ", the spec names " + spec_.model_sha256);
  MapSetEntry e;
  e.name = want;
  e.file = want + maps::kMapFileExtension;
  e.aggregate = aggregate;
  const fs::path path = fs::path(staging_) / e.file;
  maps::write_map_file(path.string(), map);   // validates (finite values), atomic
  e.bytes = fs::file_size(path);
  e.checksum = map_file_checksum(path, e.bytes);
  e.map_key = maps::map_cache_key(map);
  const auto [lo, hi] = std::minmax_element(map.values.begin(), map.values.end());
  e.min = *lo, e.max = *hi;
  entries_.push_back(std::move(e));
}

MapSetManifest MapSetCache::Writer::commit(const BuildFigures& figures) {
  if (done_) throw maps::MapError("map set " + key_ + ": commit() after commit or abort");
  if (entries_.size() != names_.size())
    throw maps::MapError("map set " + key_ + ": commit() with " + std::to_string(entries_.size()) + " of its " + std::to_string(names_.size()) + " maps");
  MapSetManifest m;
  m.key = key_;
  m.spec = spec_;
  for (const auto& n : names_)   // in build order, however they were added
    for (const auto& e : entries_)
      if (e.name == n) m.maps.push_back(e);
  const common::SystemClock system;
  m.created_at = common::format_utc((cache_->clock_ ? cache_->clock_ : &system)->now());
  m.build_seconds = figures.seconds;
  m.build_threads = figures.threads;
  m.unconverged = figures.unconverged;
  const fs::path staging(staging_), target = cache_->directory_of(key_);
  write_file_atomically(staging / kManifest, manifest_json(m).dump(2) + "\n");   // last, after every map
  ::unlink((staging / kLock).c_str());   // still held through lock_fd_ until the rename is done
  common::fsync_directory(staging);
  for (int attempt = 0;; ++attempt) {
    if (::rename(staging.c_str(), target.c_str()) == 0) break;
    if ((errno != ENOTEMPTY && errno != EEXIST) || attempt > 0)
      io_error("map-set cache: cannot move " + staging_ + " to " + target.string() + ": " + errno_text());
    std::string problem;
    if (auto existing = read_manifest(target, key_, problem)) {   // another writer finished the same set first
      abort();
      return *existing;
    }
    // A damaged set of this key is in the way: set it aside and take its place.
    const fs::path aside = fs::path(cache_->root_) / (std::string(kRemovingPrefix) + key_ + "-" + unique_suffix());
    if (::rename(target.c_str(), aside.c_str()) == 0) {
      std::error_code ec;
      fs::remove_all(aside, ec);
    }
  }
  common::fsync_directory(cache_->root_);
  done_ = true;
  if (lock_fd_ >= 0) ::close(lock_fd_), lock_fd_ = -1;
  return m;
}

// The last 32 bytes of a map file: its BLAKE2b-256 over everything before (docs/maps.md), as hex.
std::string map_file_checksum(const std::filesystem::path& p, std::uint64_t size) {
  if (size < 32) return {};
  std::ifstream f(p, std::ios::binary);
  f.seekg(static_cast<std::streamoff>(size - 32));
  unsigned char sum[32];
  if (!f.read(reinterpret_cast<char*>(sum), 32)) return {};
  std::string hex(65, '\0');
  sodium_bin2hex(hex.data(), hex.size(), sum, 32);
  hex.pop_back();
  return hex;
}

}  // namespace cuffwatch::strain
