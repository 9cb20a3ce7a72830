#pragma once
// The `waymark` subcommands. Each lives in its own cmd_*.cpp and returns the
// process exit code: 0 success, 1 the work failed (main() maps InputError and
// other runtime errors to 1), 2 bad usage (UsageError).
#include <string>
#include <vector>

namespace waymark::cli {

using Args = std::vector<std::string>;

struct Command {
  const char* name;
  const char* summary;
  int (*run)(const Args& args);
};

int run_info(const Args& args);
int run_align_aerial(const Args& args);
int run_map(const Args& args);
int run_tile_encode(const Args& args);
int run_odometry(const Args& args);
int run_eval(const Args& args);
int run_simulate(const Args& args);
int run_features(const Args& args);
int run_segment(const Args& args);
int run_register(const Args& args);
int run_compare(const Args& args);
int run_admin(const Args& args);
// stream, upload, export, watch: the commands that talk to waymarkd.
int run_remote(const std::string& name, const Args& args);
// align-aerial --server: the UAV cloud aligned by waymarkd against a map's tiles.
int run_align_aerial_remote(const Args& args);

// All commands, in the order `waymark --help` lists them.
const std::vector<Command>& commands();

}  // namespace waymark::cli
