#include "cuffwatch/maps/map_file.hpp"

#include "cuffwatch/common/atomic_file.hpp"
#include "cuffwatch/maps/cache_key.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <sodium.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <bit>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <initializer_list>

#include <nlohmann/json.hpp>

#include "cuffwatch/maps/npy.hpp"

namespace cuffwatch::maps {

namespace {

using nlohmann::json;

// Magic: a non-ASCII first byte (so no text tool mistakes the file for text) and CR LF (catches a text-mode copy).
constexpr char kMagic[8] = {'\x89', 'C', 'W', 'M', 'A', 'P', '\r', '\n'};
// A fit file's: the same shape, FIT for MAP (a reader of either kind refuses the other by its first bytes).
constexpr char kFitMagic[8] = {'\x89', 'C', 'W', 'F', 'I', 'T', '\r', '\n'};
constexpr std::size_t kPreamble = 8 + 4 + 8;   // magic, version (u32), header length (u64)
constexpr std::size_t kChecksum = 32;          // BLAKE2b-256 (libsodium crypto_generichash)

void put_u32(std::string& out, std::uint32_t v) {
  for (int b = 0; b < 4; ++b) out.push_back(static_cast<char>((v >> (8 * b)) & 0xff));
}
void put_u64(std::string& out, std::uint64_t v) {
  for (int b = 0; b < 8; ++b) out.push_back(static_cast<char>((v >> (8 * b)) & 0xff));
}
std::uint64_t get_le(const std::string& in, std::size_t at, int bytes) {
  std::uint64_t v = 0;
  for (int b = 0; b < bytes; ++b) v |= static_cast<std::uint64_t>(static_cast<unsigned char>(in[at + b])) << (8 * b);
  return v;
}

void checksum(const unsigned char* data, std::size_t n, unsigned char out[kChecksum]) {
  if (sodium_init() < 0) throw MapError("libsodium could not be initialised");
  crypto_generichash(out, kChecksum, data, n, nullptr, 0);
}

json axis_json(const common::PoseAxis& a) { return {{"start_deg", a.start_deg}, {"step_deg", a.step_deg}, {"count", a.count}}; }

// What names a map: its grid, activation levels and info (the map file's header has these; a fit file's too).
json identity_json(const ScalarMap& map) {
  return {
      {"grid", {{"ar", axis_json(map.grid.ar)}, {"pe", axis_json(map.grid.pe)}, {"se", axis_json(map.grid.se)}}},
      {"activation_levels", map.activation_levels},
      {"info",
       {{"quantity", map.info.quantity},
        {"units", map.info.units},
        {"element", map.info.element},
        {"aggregate", map.info.aggregate},
        {"model_sha256", map.info.model_sha256},
        {"build_parameters", map.info.build_parameters}}},
  };
}

// An object's keys dump in sorted order, so these are the bytes the header always had.
json header_json(const ScalarMap& map) {
  json shape = json::array({map.grid.ar.count, map.grid.pe.count, map.grid.se.count});
  json order = json::array({"ar", "pe", "se"});
  if (map.is_active()) shape.push_back(map.activation_levels.size()), order.push_back("activation");
  json h = identity_json(map);
  h["format"] = "cuffwatch.scalar_map";
  h["index_order"] = order;
  h["shape"] = shape;
  h["value_count"] = map.values.size();
  h["value_type"] = "float64_le";
  return h;
}

// The fit section: one row per slice ([AR][level] order) of 5K + 5 float64s: per component A, x0, y0, sx, sy;
// then the offset, rmse_pp, max_abs_pp, iterations, converged (0/1).
constexpr int kFitExtraColumns = 5;
int fit_columns(int K) { return 5 * K + kFitExtraColumns; }

json fit_options_json(const GaussianFitOptions& o) {
  return {{"amplitude_bound", o.amplitude_bound}, {"sigma_min", o.sigma_min}, {"sigma_max", o.sigma_max},
          {"centre_margin", o.centre_margin}, {"max_iterations", o.max_iterations},
          {"max_seconds_per_solve", o.max_seconds_per_solve}, {"function_tolerance", o.function_tolerance},
          {"gradient_tolerance", o.gradient_tolerance}, {"parameter_tolerance", o.parameter_tolerance},
          {"initial_sigma", o.initial_sigma}};
}

json fit_header_json(const MapFit& f, const ScalarMap& map) {
  json columns = json::array();
  for (int k = 1; k <= f.K; ++k)
    for (const char* c : {"A", "x0", "y0", "sx", "sy"}) columns.push_back(std::string(c) + "_" + std::to_string(k));
  for (const char* c : {"offset", "rmse", "max_abs", "iterations", "converged"}) columns.push_back(c);
  json h = {{"format", "cuffwatch.gaussian_fit"},
          {"K", f.K},
          {"normalisation", {{"pe_scale_deg", f.pe_scale_deg}, {"se_scale_deg", f.se_scale_deg}}},
          {"slice_order", json::array({"ar", "activation"})},
          {"slice_count", f.slices.size()},
          {"columns", columns},
          {"value_count", f.slices.size() * static_cast<std::size_t>(fit_columns(f.K))},
          {"options", fit_options_json(f.options)}};
  // Only a fit of some of the map's levels says which (a fit of all of them has the bytes it always had).
  if (f.activation_levels != map.activation_levels) h["activation_levels"] = f.activation_levels;
  return h;
}

std::vector<double> fit_block(const MapFit& f) {
  std::vector<double> out;
  out.reserve(f.slices.size() * static_cast<std::size_t>(fit_columns(f.K)));
  for (const SliceFit& s : f.slices) {
    for (const auto& c : s.g) out.insert(out.end(), {c.A, c.x0, c.y0, c.sx, c.sy});
    out.insert(out.end(), {s.offset, s.rmse_pp, s.max_abs_pp, static_cast<double>(s.iterations), s.converged ? 1.0 : 0.0});
  }
  return out;
}

void check_fit_belongs(const MapFit& f, const ScalarMap& map, const std::string& where) {
  f.validate(where + ": fit");
  if (!(f.ar == map.grid.ar)) throw MapError(where + ": fit: its AR axis is not the map's", "fit");
  // Its levels are the map's, or some of them (validate(): increasing) — a fit of an active map may cover a subset.
  const auto& ml = map.activation_levels;
  const bool subset = !f.activation_levels.empty() && !ml.empty() &&
                      std::all_of(f.activation_levels.begin(), f.activation_levels.end(),
                                  [&](double a) { return std::find(ml.begin(), ml.end(), a) != ml.end(); });
  if (f.activation_levels != ml && !subset)
    throw MapError(where + ": fit: its activation levels are not the map's (nor some of them)", "fit");
}

// Field readers for the header: each failure names the file and the JSON path.
struct HeaderReader {
  const std::string& source;

  [[noreturn]] void fail(const std::string& what) const { throw MapError(source + ": header: " + what); }

  const json& member(const json& obj, const char* key, const std::string& path) const {
    if (!obj.is_object()) fail("'" + path + "' must be an object");
    const auto it = obj.find(key);
    if (it == obj.end()) fail("'" + (path.empty() ? "" : path + ".") + key + "' is missing");
    return *it;
  }
  double number(const json& obj, const char* key, const std::string& path) const {
    const json& v = member(obj, key, path);
    if (!v.is_number()) fail("'" + path + "." + key + "' must be a number (got " + v.dump() + ")");
    return v.get<double>();
  }
  std::int64_t integer(const json& obj, const char* key, const std::string& path) const {
    const json& v = member(obj, key, path);
    if (!v.is_number_integer()) fail("'" + (path.empty() ? "" : path + ".") + key + "' must be an integer (got " + v.dump() + ")");
    return v.get<std::int64_t>();
  }
  std::string text(const json& obj, const char* key, const std::string& path) const {
    const json& v = member(obj, key, path);
    if (!v.is_string()) fail("'" + path + "." + key + "' must be a string (got " + v.dump() + ")");
    return v.get<std::string>();
  }
  common::PoseAxis axis(const json& grid, const char* name) const {
    const json& a = member(grid, name, "grid");
    const std::string path = std::string("grid.") + name;
    const std::int64_t count = integer(a, "count", path);
    if (count < 2 || count > 1'000'000) fail("'" + path + ".count' must be between 2 and 1000000 (got " + std::to_string(count) + ")");
    return {number(a, "start_deg", path), number(a, "step_deg", path), static_cast<int>(count)};
  }
};

void append_values(std::string& out, const std::vector<double>& values) {
  const std::size_t at = out.size();
  out.resize(at + values.size() * sizeof(double));
  if constexpr (std::endian::native == std::endian::little) {
    std::memcpy(out.data() + at, values.data(), values.size() * sizeof(double));
  } else {
    for (std::size_t n = 0; n < values.size(); ++n) {
      const auto bits = std::bit_cast<std::uint64_t>(values[n]);
      for (int b = 0; b < 8; ++b) out[at + 8 * n + b] = static_cast<char>((bits >> (8 * b)) & 0xff);
    }
  }
}

void read_values(const std::string& in, std::size_t at, std::vector<double>& values) {
  if constexpr (std::endian::native == std::endian::little) {
    std::memcpy(values.data(), in.data() + at, values.size() * sizeof(double));
  } else {
    for (std::size_t n = 0; n < values.size(); ++n) values[n] = std::bit_cast<double>(get_le(in, at + 8 * n, 8));
  }
}

std::string errno_text() { return std::strerror(errno); }

void fsync_directory_of(const std::filesystem::path& path) { common::fsync_directory(path.parent_path()); }

std::string temp_path_for(const std::string& path) {
  static std::atomic<unsigned> counter{0};
  return path + ".tmp." + std::to_string(::getpid()) + "." + std::to_string(counter++);
}

// The map area's errors are MapError: the common writer's failure keeps its message under that type.
void write_atomically(const std::string& path, const std::string& bytes) {
  try {
    common::write_file_atomically(path, bytes);
  } catch (const common::Error& e) {
    throw MapError(e.what());
  }
}

std::string read_whole_file(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw MapError(path + ": cannot open the file: " + errno_text());
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    throw MapError(path + ": not a regular file");
  }
  // Read into a buffer of the file's size in one go (growing a string by chunks cost most of a read); a file
  // that grows or shrinks meanwhile is caught by the checks on the bytes.
  std::string bytes(static_cast<std::size_t>(st.st_size), '\0');
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::read(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const std::string why = errno_text();
      ::close(fd);
      throw MapError(path + ": read failed: " + why);
    }
    if (n == 0) break;
    done += static_cast<std::size_t>(n);
  }
  ::close(fd);
  bytes.resize(done);
  return bytes;
}

// The envelope of every file here: magic, version (u32), header length H (u64), the JSON header space-padded so
// that the numbers start at a multiple of 8 bytes, the float64 blocks, then the BLAKE2b-256 of all of it.
std::string seal(const char (&magic)[8], std::uint32_t version, std::string header,
                 std::initializer_list<const std::vector<double>*> blocks) {
  while ((kPreamble + header.size()) % 8 != 0) header.push_back(' ');
  std::size_t values = 0;
  for (const auto* b : blocks) values += b->size();
  std::string out;
  out.reserve(kPreamble + header.size() + values * sizeof(double) + kChecksum);
  out.append(magic, 8);
  put_u32(out, version);
  put_u64(out, header.size());
  out += header;
  for (const auto* b : blocks) append_values(out, *b);
  unsigned char sum[kChecksum];
  checksum(reinterpret_cast<const unsigned char*>(out.data()), out.size(), sum);
  out.append(reinterpret_cast<const char*>(sum), kChecksum);
  return out;
}

// A sealed file opened: its header parsed, where its numbers start and how many bytes they take. `kind` ("map
// file", "fit file") names what it should be in the errors.
struct Envelope {
  json header;
  std::size_t data_at = 0, data_bytes = 0;
};

Envelope open_envelope(const std::string& bytes, const std::string& source, const char (&magic)[8], std::uint32_t version,
                       const std::string& kind) {
  if (bytes.size() < kPreamble + kChecksum)
    throw MapError(source + ": truncated: " + std::to_string(bytes.size()) + " bytes, shorter than any " + kind + " (" +
                   std::to_string(kPreamble + kChecksum) + ")");
  if (std::memcmp(bytes.data(), magic, 8) != 0) throw MapError(source + ": not a cuffwatch " + kind + " (bad magic)");
  const std::uint64_t got = get_le(bytes, 8, 4);
  if (got != version)
    throw MapError(source + ": " + kind + " version " + std::to_string(got) + " is not supported (this build reads " +
                   std::to_string(version) + ")");
  const std::uint64_t header_len = get_le(bytes, 12, 8);
  if (header_len > bytes.size() - kPreamble - kChecksum)
    throw MapError(source + ": truncated: the header length (" + std::to_string(header_len) + " bytes) runs past the end of the file");
  Envelope e;
  e.data_at = kPreamble + header_len;
  e.data_bytes = bytes.size() - kChecksum - e.data_at;
  if (e.data_bytes % sizeof(double) != 0)
    throw MapError(source + ": truncated or padded: the data is not a whole number of float64 values");

  // The checksum first: random damage anywhere is reported as such, before any field is interpreted.
  unsigned char sum[kChecksum];
  checksum(reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size() - kChecksum, sum);
  if (std::memcmp(sum, bytes.data() + bytes.size() - kChecksum, kChecksum) != 0)
    throw MapError(source + ": checksum mismatch (the file is damaged or truncated)");
  try {
    e.header = json::parse(bytes.begin() + kPreamble, bytes.begin() + static_cast<std::ptrdiff_t>(e.data_at));
  } catch (const json::exception& x) {
    throw MapError(source + ": header is not JSON: " + x.what());
  }
  if (!e.header.is_object()) HeaderReader{source}.fail("must be a JSON object");
  return e;
}

// The map's grid, levels and info from a header (identity_json); no values.
ScalarMap read_identity(const json& h, const HeaderReader& r) {
  ScalarMap map;
  const json& grid = r.member(h, "grid", "");
  map.grid.ar = r.axis(grid, "ar");
  map.grid.pe = r.axis(grid, "pe");
  map.grid.se = r.axis(grid, "se");
  const json& levels = r.member(h, "activation_levels", "");
  if (!levels.is_array()) r.fail("'activation_levels' must be an array");
  for (const json& l : levels) {
    if (!l.is_number()) r.fail("'activation_levels' must hold numbers only (got " + l.dump() + ")");
    map.activation_levels.push_back(l.get<double>());
  }
  const json& info = r.member(h, "info", "");
  map.info.quantity = r.text(info, "quantity", "info");
  map.info.units = r.text(info, "units", "info");
  map.info.element = r.text(info, "element", "info");
  map.info.aggregate = r.text(info, "aggregate", "info");
  map.info.model_sha256 = r.text(info, "model_sha256", "info");
  const json& params = r.member(info, "build_parameters", "info");
  if (!params.is_object()) r.fail("'info.build_parameters' must be an object");
  for (const auto& [key, value] : params.items()) {
    if (!value.is_string()) r.fail("'info.build_parameters." + key + "' must be a string");
    map.info.build_parameters[key] = value.get<std::string>();
  }
  map.validate(r.source, false);   // grid, levels, info
  return map;
}

// The fit section's header (fit_header_json) of a fit of `map`: the fit with its slices allocated, not yet read.
MapFit read_fit_header(const json& fh, const HeaderReader& r, const ScalarMap& map) {
  if (!fh.is_object()) r.fail("'fit' must be an object");
  if (r.text(fh, "format", "fit") != "cuffwatch.gaussian_fit") r.fail("'fit.format' must be \"cuffwatch.gaussian_fit\"");
  MapFit f;
  const std::int64_t K = r.integer(fh, "K", "fit");
  if (K < 1 || K > 1000) r.fail("'fit.K' must be between 1 and 1000 (got " + std::to_string(K) + ")");
  f.K = static_cast<int>(K);
  const json& norm = r.member(fh, "normalisation", "fit");
  f.pe_scale_deg = r.number(norm, "pe_scale_deg", "fit.normalisation");
  f.se_scale_deg = r.number(norm, "se_scale_deg", "fit.normalisation");
  if (r.member(fh, "slice_order", "fit") != json::array({"ar", "activation"})) r.fail("'fit.slice_order' must be [\"ar\", \"activation\"]");
  f.ar = map.grid.ar;
  f.ar_count = map.grid.ar.count;
  f.activation_levels = map.activation_levels;
  if (const auto fl = fh.find("activation_levels"); fl != fh.end()) {   // a fit of some of the levels
    if (!fl->is_array() || fl->empty()) r.fail("'fit.activation_levels' must be a non-empty array of numbers");
    f.activation_levels.clear();
    for (const json& l : *fl) {
      if (!l.is_number()) r.fail("'fit.activation_levels' must hold numbers only (got " + l.dump() + ")");
      f.activation_levels.push_back(l.get<double>());
    }
  }
  f.level_count = f.activation_levels.empty() ? 1 : static_cast<int>(f.activation_levels.size());
  const std::size_t slices = static_cast<std::size_t>(f.ar_count) * f.level_count;
  if (r.integer(fh, "slice_count", "fit") != static_cast<std::int64_t>(slices))
    r.fail("'fit.slice_count' must be " + std::to_string(slices) + " (AR × activation levels)");
  const std::size_t values = slices * static_cast<std::size_t>(fit_columns(f.K));
  if (r.integer(fh, "value_count", "fit") != static_cast<std::int64_t>(values))
    r.fail("'fit.value_count' must be " + std::to_string(values) + " (slice_count × (5K + 5))");
  const json& opt = r.member(fh, "options", "fit");
  f.options.amplitude_bound = r.number(opt, "amplitude_bound", "fit.options");
  f.options.sigma_min = r.number(opt, "sigma_min", "fit.options");
  f.options.sigma_max = r.number(opt, "sigma_max", "fit.options");
  f.options.centre_margin = r.number(opt, "centre_margin", "fit.options");
  const std::int64_t iters = r.integer(opt, "max_iterations", "fit.options");
  if (iters < 1 || iters > 1'000'000'000) r.fail("'fit.options.max_iterations' must be between 1 and 1e9");
  f.options.max_iterations = static_cast<int>(iters);
  f.options.max_seconds_per_solve = r.number(opt, "max_seconds_per_solve", "fit.options");
  f.options.function_tolerance = r.number(opt, "function_tolerance", "fit.options");
  f.options.gradient_tolerance = r.number(opt, "gradient_tolerance", "fit.options");
  f.options.parameter_tolerance = r.number(opt, "parameter_tolerance", "fit.options");
  f.options.initial_sigma = r.number(opt, "initial_sigma", "fit.options");
  f.slices.resize(slices);
  return f;
}

std::size_t fit_value_count(const MapFit& f) { return f.slices.size() * static_cast<std::size_t>(fit_columns(f.K)); }

// The fit's float64 block (fit_block) at `at` into the slices read_fit_header allocated; then checked against `map`.
void read_fit_rows(const std::string& bytes, std::size_t at, MapFit& f, const ScalarMap& map, const std::string& source) {
  std::vector<double> block(fit_value_count(f));
  read_values(bytes, at, block);
  const std::size_t cols = static_cast<std::size_t>(fit_columns(f.K));
  for (std::size_t n = 0; n < f.slices.size(); ++n) {
    const double* row = block.data() + n * cols;
    SliceFit& s = f.slices[n];
    for (int k = 0; k < f.K; ++k) {
      const double* c = row + 5 * k;
      s.g.push_back({c[0], c[1], c[2], c[3], c[4]});
    }
    const double* e = row + 5 * f.K;
    s.offset = e[0], s.rmse_pp = e[1], s.max_abs_pp = e[2];
    if (!(e[3] >= 0 && e[3] <= 1e9 && e[3] == std::floor(e[3])) || !(e[4] == 0 || e[4] == 1))
      throw MapError(source + ": fit: slice " + std::to_string(n) + ": iterations must be a whole number >= 0 and converged 0 or 1", "fit");
    s.iterations = static_cast<int>(e[3]);
    s.converged = e[4] == 1;
  }
  check_fit_belongs(f, map, source);
}

bool is_lower_hex64(const std::string& s) {
  return s.size() == 64 && std::all_of(s.begin(), s.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

}  // namespace

std::string encode_map(const ScalarMap& map, const MapFit* fit) {
  map.validate("map " + map.info.element);
  json h = header_json(map);
  std::vector<double> block;
  if (fit) {
    check_fit_belongs(*fit, map, "map " + map.info.element);
    h["fit"] = fit_header_json(*fit, map);
    block = fit_block(*fit);
  }
  return seal(kMagic, kMapFileVersion, h.dump(), {&map.values, &block});
}

MapFileContents decode_map_file(const std::string& bytes, const std::string& source) {
  const Envelope env = open_envelope(bytes, source, kMagic, kMapFileVersion, "map file");
  const json& h = env.header;
  const HeaderReader r{source};
  if (r.text(h, "format", "") != "cuffwatch.scalar_map") r.fail("'format' must be \"cuffwatch.scalar_map\"");
  if (r.text(h, "value_type", "") != "float64_le") r.fail("'value_type' must be \"float64_le\"");
  ScalarMap map = read_identity(h, r);

  const std::int64_t count = r.integer(h, "value_count", "");
  if (count < 0) r.fail("'value_count' must not be negative");
  if (static_cast<std::uint64_t>(count) != map.expected_size())
    r.fail("'value_count' is " + std::to_string(count) + " but the grid and activation levels need " +
           std::to_string(map.expected_size()));
  const json& shape = r.member(h, "shape", "");
  json want = json::array({map.grid.ar.count, map.grid.pe.count, map.grid.se.count});
  if (map.is_active()) want.push_back(map.activation_levels.size());
  if (shape != want) r.fail("'shape' is " + shape.dump() + " but the grid and activation levels make it " + want.dump());
  // The optional fit section (docs/maps.md): its layout from the header, its numbers after the map's values.
  MapFileContents out;
  std::size_t fit_values = 0;
  if (const auto fit_it = h.find("fit"); fit_it != h.end()) {
    out.fit = read_fit_header(*fit_it, r, map);
    fit_values = fit_value_count(*out.fit);
  }
  if (env.data_bytes != (map.expected_size() + fit_values) * sizeof(double))
    throw MapError(source + ": the file holds " + std::to_string(env.data_bytes / sizeof(double)) + " values, the header says " +
                   std::to_string(count) + (fit_values ? " + " + std::to_string(fit_values) + " of the fit" : std::string()));
  map.values.resize(map.expected_size());
  read_values(bytes, env.data_at, map.values);
  map.validate(source, true);   // every value finite
  if (out.fit) read_fit_rows(bytes, env.data_at + map.values.size() * sizeof(double), *out.fit, map, source);
  out.map = std::move(map);
  return out;
}

std::string encode_map_fit(const ScalarMap& map, const MapFit& fit, const std::string& map_checksum) {
  const std::string where = "map " + map.info.element;
  map.validate(where, false);   // its values, if it has them, are not stored
  check_fit_belongs(fit, map, where);
  if (!is_lower_hex64(map_checksum))
    throw MapError(where + ": fit: the map file's checksum must be 64 lower-case hex digits (got \"" + map_checksum + "\")",
                   "map_checksum");
  json h = identity_json(map);
  h["format"] = "cuffwatch.map_fit";
  h["map_checksum"] = map_checksum;
  h["fit"] = fit_header_json(fit, map);
  const std::vector<double> block = fit_block(fit);
  return seal(kFitMagic, kMapFitFileVersion, h.dump(), {&block});
}

MapFitFileContents decode_map_fit(const std::string& bytes, const std::string& source) {
  const Envelope env = open_envelope(bytes, source, kFitMagic, kMapFitFileVersion, "fit file");
  const json& h = env.header;
  const HeaderReader r{source};
  if (r.text(h, "format", "") != "cuffwatch.map_fit") r.fail("'format' must be \"cuffwatch.map_fit\"");
  MapFitFileContents out;
  out.map = read_identity(h, r);
  out.map_checksum = r.text(h, "map_checksum", "");
  if (!is_lower_hex64(out.map_checksum)) r.fail("'map_checksum' must be 64 lower-case hex digits");
  out.fit = read_fit_header(r.member(h, "fit", ""), r, out.map);
  const std::size_t n = fit_value_count(out.fit);
  if (env.data_bytes != n * sizeof(double))
    throw MapError(source + ": the file holds " + std::to_string(env.data_bytes / sizeof(double)) + " values, the header says " +
                   std::to_string(n) + " of the fit");
  read_fit_rows(bytes, env.data_at, out.fit, out.map, source);
  return out;
}

ScalarMap decode_map(const std::string& bytes, const std::string& source) { return decode_map_file(bytes, source).map; }

void write_map_file(const std::string& path, const ScalarMap& map, const MapFit* fit) {
  std::string bytes;
  try {
    bytes = encode_map(map, fit);
  } catch (const MapError& e) {
    throw MapError(path + ": not written: " + e.what(), e.field());
  }
  write_atomically(path, bytes);
}

ScalarMap read_map_file(const std::string& path) { return decode_map(read_whole_file(path), path); }
MapFileContents read_map_file_with_fit(const std::string& path) { return decode_map_file(read_whole_file(path), path); }

void write_map_fit_file(const std::string& path, const ScalarMap& map, const MapFit& fit, const std::string& map_checksum) {
  std::string bytes;
  try {
    bytes = encode_map_fit(map, fit, map_checksum);
  } catch (const MapError& e) {
    throw MapError(path + ": not written: " + e.what(), e.field());
  }
  write_atomically(path, bytes);
}

MapFitFileContents read_map_fit_file(const std::string& path) { return decode_map_fit(read_whole_file(path), path); }

void export_npy(const ScalarMap& map, const std::string& path) {
  map.validate(path + ": not exported: map " + map.info.element);
  NpyArray a;
  a.shape = {static_cast<std::size_t>(map.grid.ar.count), static_cast<std::size_t>(map.grid.pe.count),
             static_cast<std::size_t>(map.grid.se.count)};
  if (map.is_active()) a.shape.push_back(map.activation_levels.size());
  a.values = map.values;
  const std::string tmp = temp_path_for(path);
  try {
    write_npy(tmp, a);
  } catch (const std::exception& e) {
    ::unlink(tmp.c_str());
    throw MapError(path + ": not exported: " + e.what());
  }
  const int fd = ::open(tmp.c_str(), O_RDONLY | O_CLOEXEC);
  const bool synced = fd >= 0 && ::fsync(fd) == 0;
  if (fd >= 0) ::close(fd);
  if (!synced || ::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string why = errno_text();
    ::unlink(tmp.c_str());
    throw MapError(path + ": not exported: " + why);
  }
  fsync_directory_of(path);
}

ScalarMap import_npy(const std::string& path, const common::PoseGrid& grid, std::vector<double> activation_levels,
                     MapInfo info) {
  ScalarMap map(grid, std::move(activation_levels), std::move(info));
  // The size first: a damaged header cannot make the reader allocate for a shape the file does not hold.
  std::error_code ec;
  const auto file_size = std::filesystem::file_size(path, ec);
  if (ec) throw MapError(path + ": cannot read the file: " + ec.message());
  const std::uintmax_t data_size = map.expected_size() * sizeof(double);
  if (file_size < data_size + 10 || file_size > data_size + (1u << 20))
    throw MapError(path + ": " + std::to_string(file_size) + " bytes cannot hold the " + std::to_string(map.expected_size()) +
                   " float64 values the grid and activation levels need");
  NpyArray a;
  try {
    a = read_npy(path);
  } catch (const std::exception& e) {
    const std::string what = e.what();
    throw MapError(what.rfind(path, 0) == 0 ? what : path + ": " + what);
  }
  std::vector<std::size_t> want = {static_cast<std::size_t>(grid.ar.count), static_cast<std::size_t>(grid.pe.count),
                                   static_cast<std::size_t>(grid.se.count)};
  if (map.is_active()) want.push_back(map.activation_levels.size());
  if (a.shape != want) {
    const auto text = [](const std::vector<std::size_t>& s) {
      std::string t = "[";
      for (std::size_t n = 0; n < s.size(); ++n) t += (n ? ", " : "") + std::to_string(s[n]);
      return t + "]";
    };
    throw MapError(path + ": shape " + text(a.shape) + " does not match the grid and activation levels " + text(want));
  }
  map.values = std::move(a.values);
  map.validate(path, true);
  return map;
}

std::string map_cache_key(const MapInfo& info, const common::PoseGrid& grid, const std::vector<double>& activation_levels) {
  CacheKeyEncoder k("cuffwatch.map_cache_key/1");
  k.field(info.quantity).field(info.units).field(info.element).field(info.aggregate).field(info.model_sha256);
  k.count(info.build_parameters.size());
  for (const auto& [key, value] : info.build_parameters) k.field(key).field(value);   // std::map: sorted by key
  return k.grid(grid).numbers(activation_levels).hex();
}

}  // namespace cuffwatch::maps
