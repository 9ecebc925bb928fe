// cell-server configuration: defaults, TOML file, flags override the file, clear errors.

#include <filesystem>
#include <fstream>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "cellsrv/app/config.h"

namespace cellsrv::app {
namespace {

using ::testing::HasSubstr;

std::string WriteFile(const std::string& name, const std::string& text) {
  const auto path =
      std::filesystem::temp_directory_path() / (name + "-" + std::to_string(::getpid()) + ".toml");
  std::ofstream(path) << text;
  return path.string();
}

TEST(ServerConfig, DefaultsAreDocumented) {
  ServerConfig config;
  int exit_code = -1;
  const char* argv[] = {"cell-server"};
  ASSERT_TRUE(ParseConfig(1, argv, config, exit_code));
  EXPECT_EQ(config.listen_address, "127.0.0.1:50051");
  EXPECT_EQ(config.data_dir, "./var");
  EXPECT_EQ(config.cell_kind, "mock");
  EXPECT_EQ(config.log_level, "info");
  EXPECT_EQ(config.shutdown_drain_ms, 5000);
}

TEST(ServerConfig, FlagsOverrideTheFile) {
  const auto file = WriteFile("cfg",
                              "listen_address = \"127.0.0.1:6000\"\ndata_dir = \"/tmp/x\"\n"
                              "log_level = \"debug\"\n");
  ServerConfig config;
  int exit_code = -1;
  const char* argv[] = {"cell-server", "--config", file.c_str(), "--listen", "127.0.0.1:7000"};
  ASSERT_TRUE(ParseConfig(5, argv, config, exit_code));
  EXPECT_EQ(config.listen_address, "127.0.0.1:7000");
  EXPECT_EQ(config.data_dir, "/tmp/x");
  EXPECT_EQ(config.log_level, "debug");
  std::filesystem::remove(file);
}

TEST(ServerConfig, UnknownKeyNamesFileAndKey) {
  const auto file = WriteFile("bad", "listen_adress = \"x\"\n");
  ServerConfig config;
  try {
    LoadConfigFile(file, config);
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(file));
    EXPECT_THAT(e.what(), HasSubstr("unknown key 'listen_adress'"));
  }
  std::filesystem::remove(file);
}

TEST(ServerConfig, WrongTypeAndSyntaxErrorsAreClear) {
  const auto typed = WriteFile("typed", "shutdown_drain_ms = \"soon\"\n");
  ServerConfig config;
  try {
    LoadConfigFile(typed, config);
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("'shutdown_drain_ms' must be an integer"));
  }
  const auto broken = WriteFile("broken", "listen_address = \n");
  try {
    LoadConfigFile(broken, config);
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(broken + ":1:"));
  }
  std::filesystem::remove(typed);
  std::filesystem::remove(broken);
}

TEST(ServerConfig, BadFlagValueIsRefused) {
  ServerConfig config;
  int exit_code = 0;
  const char* argv[] = {"cell-server", "--cell-kind", "robotless"};
  EXPECT_FALSE(ParseConfig(3, argv, config, exit_code));
  EXPECT_NE(exit_code, 0);
}

}  // namespace
}  // namespace cellsrv::app

namespace cellsrv::app {
namespace {

// The example installed into /etc must stay loadable as the code changes.
TEST(ServerConfig, TheShippedExampleLoads) {
  ServerConfig config;
  LoadConfigFile(CELL_EXAMPLE_SERVER_TOML, config);
  EXPECT_EQ(config.listen_address, "127.0.0.1:50051");
  EXPECT_EQ(config.data_dir, "/var/lib/cell-server");
  EXPECT_EQ(config.cell_kind, "mock");
  EXPECT_EQ(config.shutdown_drain_ms, 5000);
}

}  // namespace
}  // namespace cellsrv::app
