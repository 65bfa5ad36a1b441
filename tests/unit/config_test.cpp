#include "cuffwatch/common/config.hpp"

#include <fstream>

#include <gtest/gtest.h>

using namespace cuffwatch::common;

namespace {
std::string write_temp(const std::string& content) {
  const std::string path = ::testing::TempDir() + "/cw_config_test.json";
  std::ofstream(path) << content;
  return path;
}
}  // namespace

TEST(Config, EmbeddedDefaultsLoad) {
  const Config c = load_config({});
  EXPECT_EQ(c.server.host, "127.0.0.1");
  EXPECT_EQ(c.server.port, 8080);
  EXPECT_EQ(c.database.synchronous, "full");
  EXPECT_EQ(c.data_dir, "var");
  EXPECT_TRUE(c.demo_create);
}

TEST(Config, LaterSourcesOverrideEarlierOnes) {
  ConfigSources s;
  s.file = write_temp(R"({"server": {"port": 9000, "host": "0.0.0.0"}})");
  s.environment = {{"CUFFWATCH_SERVER_PORT", "9100"}, {"PATH", "/usr/bin"}};
  s.flags["server"]["port"] = 9200;
  const Config c = load_config(s);
  EXPECT_EQ(c.server.host, "0.0.0.0");  // file
  EXPECT_EQ(c.server.port, 9200);       // flag beats environment beats file
}

TEST(Config, UnknownKeysAndWrongTypesNameTheKey) {
  ConfigSources s;
  s.file = write_temp(R"({"server": {"prot": 1}})");
  EXPECT_THROW(
      {
        try {
          load_config(s);
        } catch (const ConfigError& e) {
          EXPECT_NE(std::string(e.what()).find("server.prot"), std::string::npos) << e.what();
          throw;
        }
      },
      ConfigError);
  s.file = write_temp(R"({"auth": {"token_ttl_seconds": "long"}})");
  try {
    load_config(s);
    FAIL() << "a string for an integer key was accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("auth.token_ttl_seconds"), std::string::npos);
  }
}

TEST(Config, EnvironmentIsTypedAndChecked) {
  ConfigSources s;
  s.environment = {{"CUFFWATCH_LOG_REQUESTS", "false"}, {"CUFFWATCH_DATA_DIR", "/srv/cw"}};
  const Config c = load_config(s);
  EXPECT_FALSE(c.log.requests);
  EXPECT_EQ(c.data_dir, "/srv/cw");
  s.environment = {{"CUFFWATCH_SERVER_PORT", "80a"}};
  EXPECT_THROW(load_config(s), ConfigError);
  s.environment = {{"CUFFWATCH_SERVER_PROT", "80"}};
  EXPECT_THROW(load_config(s), ConfigError);
  // The bootstrap variable is not a key but is allowed.
  s.environment = {{"CUFFWATCH_ADMIN_PASSWORD", "whatever-it-is"}};
  EXPECT_NO_THROW(load_config(s));
}

TEST(Config, ValuesOutOfRangeAreRefused) {
  ConfigSources s;
  s.flags["server"]["port"] = 70000;
  EXPECT_THROW(load_config(s), ConfigError);
  s.flags = nlohmann::json::object();
  s.flags["database"]["synchronous"] = "sometimes";
  EXPECT_THROW(load_config(s), ConfigError);
}

TEST(Config, EnvironmentNames) { EXPECT_EQ(environment_name("server.max_connections"), "CUFFWATCH_SERVER_MAX_CONNECTIONS"); }

// docs/configuration.md documents every key of the defaults.
TEST(Config, EveryKeyIsDocumented) {
  std::ifstream in(std::string(CUFFWATCH_SOURCE_DIR) + "/docs/configuration.md");
  ASSERT_TRUE(in);
  const std::string doc((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::function<void(const nlohmann::json&, const std::string&)> walk = [&](const nlohmann::json& j, const std::string& prefix) {
    for (const auto& [k, v] : j.items()) {
      const std::string key = prefix.empty() ? k : prefix + "." + k;
      if (v.is_object()) walk(v, key);
      else EXPECT_NE(doc.find("`" + key + "`"), std::string::npos) << key << " is not in docs/configuration.md";
    }
  };
  walk(default_config_json(), "");
}
