#include "test_support.hpp"

#include <sys/wait.h>

#include <fstream>
#include <sstream>

namespace waymark::test {

const char* source_dir() {
  return WAYMARK_TEST_SOURCE_DIR;
}
const char* cli_path() {
  return WAYMARK_TEST_CLI_PATH;
}
const char* waymarkd_path() {
#ifdef WAYMARK_TEST_WAYMARKD_PATH
  return WAYMARK_TEST_WAYMARKD_PATH;
#else
  return "";
#endif
}

CommandResult run_cli(const std::string& args, const std::string& env) {
  TempDir dir;
  const std::string out = dir.file("out");
  const std::string err = dir.file("err");
  // `timeout` turns a hang (a FIFO opened for reading, say) into a failure
  // (exit 124) instead of a stuck test run.
  const std::string cmd = "env " + env + " timeout 300 '" + std::string(cli_path()) + "' " + args +
                          " >'" + out + "' 2>'" + err + "' </dev/null";
  const int status = std::system(cmd.c_str());
  CommandResult result;
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  const auto slurp = [](const std::string& path) {
    std::ifstream in(path);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  };
  result.out = slurp(out);
  result.err = slurp(err);
  return result;
}

}  // namespace waymark::test
