// waymark: the command-line tool. Every command runs in-process unless it
// takes --server. See CLI.md in the project docs for the contract.
#include <exception>
#include <iostream>
#include <new>
#include <string>

#include "args.hpp"
#include "commands.hpp"
#include "common/error.hpp"
#include "version.hpp"

namespace waymark::cli {

const std::vector<Command>& commands() {
  static const std::vector<Command> kCommands = {
      {"info", "print the size, fields and bounds of a point cloud file", &run_info},
      {"align-aerial", "UAV cloud onto a LiDAR map: scale, rotation, shift", &run_align_aerial},
      {"map", "build maps from scan sequences, export them, write session poses", &run_map},
      {"tile-encode", "encode a cloud file as Draco map tiles; size, speed, max error",
       &run_tile_encode},
      {"odometry", "LiDAR odometry over a sequence of scans, one pose per scan", &run_odometry},
      {"eval", "KITTI t_rel/r_rel, ATE and RPE of a trajectory against ground truth", &run_eval},
      {"simulate", "simulate LiDAR scans with ground truth (KITTI layout)", &run_simulate},
      {"features", "LinK3D keypoints of a scan: keypoints, edge points, time", &run_features},
      {"segment", "label a scan: ground/water, wall, overhead, vegetation, noise; counts, time",
       &run_segment},
      {"register", "register SOURCE onto TARGET (link3d|bev|icp|gicp|fpfh|auto): T_target_source",
       &run_register},
      {"compare",
       "cloud-to-cloud distance of CLOUD to REFERENCE: mean, std, median, p95, histogram",
       &run_compare},
      {"admin", "tenants and API keys of a store: create-key, list-keys, revoke-key, grant-map",
       &run_admin},
#ifdef WAYMARK_WITH_CLIENT
      {"stream", "stream a scan folder to waymarkd (--server), a pose per scan back",
       [](const Args& a) { return run_remote("stream", a); }},
      {"upload", "upload a scan folder to waymarkd (--server), resumable",
       [](const Args& a) { return run_remote("upload", a); }},
      {"export", "export a map held by waymarkd (--server)",
       [](const Args& a) { return run_remote("export", a); }},
      {"watch", "print a map's events from waymarkd (--server) as JSON Lines",
       [](const Args& a) { return run_remote("watch", a); }},
#endif
  };
  return kCommands;
}

namespace {

void print_help(std::ostream& out) {
  out << "usage: waymark COMMAND [ARGS] [--json]\n\ncommands:\n";
  for (const Command& c : commands()) out << "  " << c.name << "\t" << c.summary << "\n";
  out << "\n`waymark COMMAND --help` describes one command.\n";
}

}  // namespace

}  // namespace waymark::cli

int main(int argc, char** argv) {
  using namespace waymark::cli;
  if (argc < 2) {
    print_help(std::cerr);
    return 2;
  }
  const std::string name = argv[1];
  if (name == "--version") {
    std::cout << "waymark " << waymark::version() << "\n";
    return 0;
  }
  if (name == "--help" || name == "-h" || name == "help") {
    print_help(std::cout);
    return 0;
  }
  const Args args(argv + 2, argv + argc);
  for (const Command& command : commands()) {
    if (name != command.name) continue;
    try {
      return command.run(args);
    } catch (const UsageError& e) {
      std::cerr << "waymark " << name << ": " << e.what() << " (see waymark " << name
                << " --help)\n";
      return 2;
    } catch (const waymark::InputError& e) {
      std::cerr << "error: " << e.what() << "\n";
      return 1;
    } catch (const std::bad_alloc&) {
      std::cerr << "error: out of memory\n";
      return 1;
    } catch (const std::exception& e) {
      std::cerr << "error: " << e.what() << "\n";
      return 1;
    }
  }
  std::cerr << "waymark: unknown command '" << name << "' (see waymark --help)\n";
  return 2;
}
