#include "cuffwatch/common/config.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <fstream>
#include <set>
#include <sstream>
#include <string_view>

namespace cuffwatch::common {

extern const std::string_view kDefaultConfigJson;

namespace {

using nlohmann::json;

std::string type_name(const json& v) {
  if (v.is_boolean()) return "a boolean";
  if (v.is_number_integer()) return "an integer";
  if (v.is_number()) return "a number";
  if (v.is_string()) return "a string";
  if (v.is_object()) return "an object";
  if (v.is_array()) return "an array";
  return "null";
}

bool same_type(const json& want, const json& got) {
  if (want.is_number_integer()) return got.is_number_integer();
  if (want.is_number()) return got.is_number();
  return want.type() == got.type();
}

// Merges `patch` into `target`, checking every key against the schema (the defaults).
void merge_checked(json& target, const json& schema, const json& patch, const std::string& prefix, const std::string& source) {
  if (!patch.is_object()) throw ConfigError(source + ": expected a JSON object" + (prefix.empty() ? "" : " at '" + prefix + "'"));
  for (const auto& [key, value] : patch.items()) {
    const std::string dotted = prefix.empty() ? key : prefix + "." + key;
    if (!schema.contains(key)) throw ConfigError(source + ": unknown configuration key '" + dotted + "'");
    const json& want = schema.at(key);
    if (want.is_object()) {
      merge_checked(target[key], want, value, dotted, source);
    } else if (!same_type(want, value)) {
      throw ConfigError(source + ": '" + dotted + "' must be " + type_name(want) + ", got " + type_name(value));
    } else {
      target[key] = value;
    }
  }
}

void collect_leaves(const json& node, const std::string& prefix, std::vector<std::string>& out) {
  for (const auto& [key, value] : node.items()) {
    const std::string dotted = prefix.empty() ? key : prefix + "." + key;
    if (value.is_object()) collect_leaves(value, dotted, out);
    else out.push_back(dotted);
  }
}

json::json_pointer pointer_of(const std::string& dotted) {
  std::string p;
  std::stringstream ss(dotted);
  for (std::string part; std::getline(ss, part, '.');) p += "/" + part;
  return json::json_pointer(p);
}

json parse_env_value(const json& want, const std::string& text, const std::string& name) {
  auto fail = [&] { return ConfigError("environment: " + name + " must be " + type_name(want) + ", got '" + text + "'"); };
  if (want.is_string()) return text;
  if (want.is_boolean()) {
    if (text == "true" || text == "1") return true;
    if (text == "false" || text == "0") return false;
    throw fail();
  }
  if (want.is_number_integer()) {
    long long v = 0;
    auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
    if (ec != std::errc() || end != text.data() + text.size() || text.empty()) throw fail();
    return v;
  }
  if (want.is_number()) {
    try {
      std::size_t used = 0;
      double v = std::stod(text, &used);
      if (used != text.size()) throw fail();
      return v;
    } catch (const std::logic_error&) {
      throw fail();
    }
  }
  throw fail();
}

int int_in(const json& c, const std::string& key, long long lo, long long hi) {
  const long long v = c.at(pointer_of(key)).get<long long>();
  if (v < lo || v > hi)
    throw ConfigError("configuration: '" + key + "' must be between " + std::to_string(lo) + " and " + std::to_string(hi) +
                      ", got " + std::to_string(v));
  return static_cast<int>(v);
}

std::string one_of(const json& c, const std::string& key, std::initializer_list<const char*> allowed) {
  const std::string v = c.at(pointer_of(key)).get<std::string>();
  std::string list;
  for (const char* a : allowed) {
    if (v == a) return v;
    list += (list.empty() ? "" : ", ") + std::string(a);
  }
  throw ConfigError("configuration: '" + key + "' must be one of " + list + ", got '" + v + "'");
}

}  // namespace

const json& default_config_json() {
  static const json defaults = json::parse(kDefaultConfigJson);
  return defaults;
}

std::string environment_name(const std::string& dotted_key) {
  std::string name = "CUFFWATCH_";
  for (char ch : dotted_key) name += ch == '.' ? '_' : static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
  return name;
}

Config load_config(const ConfigSources& sources) {
  const json& schema = default_config_json();
  json merged = schema;

  if (!sources.file.empty()) {
    std::ifstream in(sources.file);
    if (!in) throw ConfigError("--config " + sources.file + ": cannot read the file");
    json file_json;
    try {
      file_json = json::parse(in);
    } catch (const json::parse_error& e) {
      throw ConfigError("--config " + sources.file + ": not valid JSON (" + e.what() + ")");
    }
    merge_checked(merged, schema, file_json, "", sources.file);
  }

  std::vector<std::string> leaves;
  collect_leaves(schema, "", leaves);
  std::set<std::string> known_env(std::begin(kBootstrapVariables), std::end(kBootstrapVariables));
  for (const auto& key : leaves) {
    const std::string name = environment_name(key);
    known_env.insert(name);
    if (auto it = sources.environment.find(name); it != sources.environment.end())
      merged[pointer_of(key)] = parse_env_value(schema.at(pointer_of(key)), it->second, name);
  }
  for (const auto& [name, value] : sources.environment)
    if (name.rfind("CUFFWATCH_", 0) == 0 && !known_env.contains(name))
      throw ConfigError("environment: " + name + " names no configuration key (see docs/configuration.md)");

  merge_checked(merged, schema, sources.flags, "", "command line");

  Config c;
  c.server.host = merged.at(pointer_of("server.host")).get<std::string>();
  if (c.server.host.empty()) throw ConfigError("configuration: 'server.host' must not be empty");
  c.server.port = int_in(merged, "server.port", 0, 65535);
  c.server.threads = int_in(merged, "server.threads", 0, 256);
  c.server.web_root = merged.at(pointer_of("server.web_root")).get<std::string>();
  c.server.max_connections = int_in(merged, "server.max_connections", 1, 1000000);
  c.server.header_limit_bytes = int_in(merged, "server.header_limit_bytes", 1024, 1 << 20);
  c.server.body_limit_bytes = int_in(merged, "server.body_limit_bytes", 1024, 1 << 30);
  c.server.read_timeout_seconds = int_in(merged, "server.read_timeout_seconds", 1, 3600);
  c.server.shutdown_grace_seconds = int_in(merged, "server.shutdown_grace_seconds", 0, 600);
  c.database.file = merged.at(pointer_of("database.file")).get<std::string>();
  if (c.database.file.empty()) throw ConfigError("configuration: 'database.file' must not be empty");
  c.database.busy_timeout_ms = int_in(merged, "database.busy_timeout_ms", 0, 600000);
  c.database.synchronous = one_of(merged, "database.synchronous", {"off", "normal", "full", "extra"});
  c.data_dir = merged.at("data_dir").get<std::string>();
  if (c.data_dir.empty()) throw ConfigError("configuration: 'data_dir' must not be empty");
  c.auth.token_ttl_seconds = int_in(merged, "auth.token_ttl_seconds", 1, 90 * 24 * 3600);
  c.auth.min_password_length = int_in(merged, "auth.min_password_length", 8, 1024);
  c.auth.argon2_ops_limit = int_in(merged, "auth.argon2_ops_limit", 1, 100);
  c.auth.argon2_mem_limit_kib = int_in(merged, "auth.argon2_mem_limit_kib", 8192, 4 << 20);
  c.log.level = one_of(merged, "log.level", {"debug", "info", "warn", "error"});
  c.log.requests = merged.at(pointer_of("log.requests")).get<bool>();
  c.demo_create = merged.at(pointer_of("demo.create")).get<bool>();
  c.models.builtin_dir = merged.at(pointer_of("models.builtin_dir")).get<std::string>();
  c.models.upload_limit_bytes = int_in(merged, "models.upload_limit_bytes", 1024, 1 << 30);
  return c;
}

}  // namespace cuffwatch::common
