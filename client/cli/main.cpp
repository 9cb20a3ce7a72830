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

// Length of the valid UTF-8 sequence at s[i], or 0 when it is not one.
std::size_t utf8_length(const std::string& s, std::size_t i) {
  const auto c = static_cast<unsigned char>(s[i]);
  const std::size_t n = c >= 0xF0 && c <= 0xF4 ? 4 : c >= 0xE0 ? 3 : c >= 0xC2 && c < 0xE0 ? 2 : 0;
  if (n == 0 || i + n > s.size()) return 0;
  for (std::size_t k = 1; k < n; ++k) {
    if ((static_cast<unsigned char>(s[i + k]) & 0xC0) != 0x80) return 0;
  }
  return n;
}

// Messages reach a terminal as one line: line breaks (libpq's two-line
// errors, say) become "; ", and bytes that are neither printable ASCII nor
// valid UTF-8 (a binary file's header quoted back) are shown as \xNN.
std::string one_line(const std::string& message) {
  std::string out;
  for (std::size_t i = 0; i < message.size(); ++i) {
    const auto c = static_cast<unsigned char>(message[i]);
    if (c == '\n' || c == '\r') {
      while (!out.empty() && out.back() == ' ') out.pop_back();
      if (!out.empty() && out.back() != ';' && i + 1 < message.size()) out += "; ";
      continue;
    }
    if (c >= 0x20 && c < 0x7F) {
      out += static_cast<char>(c);
      continue;
    }
    if (const std::size_t n = c >= 0x80 ? utf8_length(message, i) : 0; n > 0) {
      out.append(message, i, n);
      i += n - 1;
      continue;
    }
    static const char* kHex = "0123456789abcdef";
    out += c == '\t' ? std::string(" ") : std::string{'\\', 'x', kHex[c >> 4], kHex[c & 15]};
  }
  while (!out.empty() && (out.back() == ' ' || out.back() == ';')) out.pop_back();
  return out;
}

// A core error about a command-line value names the flag as its source
// ("--preview-frame: ..."): that is bad usage, exit 2, like the parser's.
bool names_a_flag(const waymark::InputError& e) {
  return e.source().rfind("--", 0) == 0;
}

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
      std::cerr << "waymark " << name << ": " << one_line(e.what()) << " (see waymark " << name
                << " --help)\n";
      return 2;
    } catch (const waymark::InputError& e) {
      if (names_a_flag(e)) {
        std::cerr << "waymark " << name << ": " << one_line(e.what()) << "\n";
        return 2;
      }
      std::cerr << "error: " << one_line(e.what()) << "\n";
      return 1;
    } catch (const std::bad_alloc&) {
      std::cerr << "error: out of memory (waymark " << name
                << "; a cap such as WAYMARK_MAX_POINTS may help)\n";
      return 1;
    } catch (const std::exception& e) {
      std::cerr << "error: " << one_line(e.what()) << "\n";
      return 1;
    }
  }
  std::cerr << "waymark: unknown command '" << name << "' (see waymark --help)\n";
  return 2;
}
