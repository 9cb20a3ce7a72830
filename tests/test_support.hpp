#pragma once
// Shared helpers for tests: where the real data lives, temporary folders,
// running the CLI.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <string>

namespace waymark::test {

// Absolute paths of this build: the sources, the CLI, and waymarkd ("" when
// the server is not built). They live in one translation unit
// (test_support.cpp) so every other test compiles to the same object in any
// clone and a fresh clone's build gets ccache hits.
const char* source_dir();
const char* cli_path();
const char* waymarkd_path();

#ifndef WAYMARK_SOURCE_DIR
#define WAYMARK_SOURCE_DIR ::waymark::test::source_dir()
#endif
#ifndef WAYMARK_CLI_PATH
#define WAYMARK_CLI_PATH ::waymark::test::cli_path()
#endif
#ifndef WAYMARKD_PATH
#define WAYMARKD_PATH ::waymark::test::waymarkd_path()
#endif

// ../shared/data beside the repository, or $WAYMARK_SHARED_DATA.
inline std::filesystem::path shared_data() {
  if (const char* env = std::getenv("WAYMARK_SHARED_DATA")) return env;
  return std::filesystem::weakly_canonical(std::filesystem::path(WAYMARK_SOURCE_DIR) / ".." /
                                           "shared" / "data");
}

// Path of a file under shared data; the calling test is skipped when the
// file is absent (the data is not part of the project).
#define WAYMARK_SHARED_FILE(var, relative)                                       \
  const std::filesystem::path var = ::waymark::test::shared_data() / (relative); \
  if (!std::filesystem::exists(var)) GTEST_SKIP() << "shared data absent: " << (relative)

// A fresh temporary directory removed when the object goes out of scope.
class TempDir {
 public:
  TempDir() {
    std::string tmpl = (std::filesystem::temp_directory_path() / "waymark-test-XXXXXX").string();
    if (!mkdtemp(tmpl.data())) throw std::runtime_error("mkdtemp failed");
    path_ = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }
  std::string file(const std::string& name) const { return (path_ / name).string(); }

 private:
  std::filesystem::path path_;
};

struct CommandResult {
  int exit_code = -1;
  std::string out;
  std::string err;
};

// Runs the waymark CLI with the given argument string (shell-quoted by the
// caller) and captures stdout and stderr; `env` is "NAME=VALUE ..." to set.
CommandResult run_cli(const std::string& args, const std::string& env = "");

}  // namespace waymark::test
