// The command line as a hostile user tries it. Every option of every command
// is found from the commands' own --help, so a new option is covered (or
// this test fails and asks for a decision) without editing a list of cases:
// a numeric option must declare its range and refuse values outside it, a
// choice must refuse a value it does not list, and every other option must
// be named below as free text. Then the classes of bad input found in wave
// 1: streams and devices as input files, clouds that promise more points
// than can be held, results that claim what they are not.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <atomic>
#include <cmath>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <regex>
#include <set>
#include <sstream>
#include <thread>

#include "test_support.hpp"

namespace waymark::test {
namespace {

using nlohmann::json;

struct OptionHelp {
  std::string name;
  std::string kind;  // "number", "integer", "choice", "text" or "flag"
  double min = 0.0;
  double max = 0.0;
};

// Options that take free text (paths, names, lists, addresses): no range to
// check. A new option must be added here or declared with a range/choices.
const std::set<std::string> kFreeText = {
    "out",    "format", "store",  "map",      "trajectory", "origin",   "preview", "init",
    "gt",     "est",    "calib",  "segments", "bbox",       "sessions", "time",    "prior",
    "server", "key",    "tls-ca", "tls-cert", "tls-key",    "session",  "tenant",  "role",
    "id",     "plot",   "method", "frame",    "poses",      "imu"};

std::vector<std::string> split(const std::string& text, char sep) {
  std::vector<std::string> out;
  std::stringstream in(text);
  for (std::string item; std::getline(in, item, sep);) out.push_back(item);
  return out;
}

// Commands from `waymark --help`, with their subcommands (`map build`, ...).
std::vector<std::string> every_command() {
  const CommandResult top = run_cli("--help");
  EXPECT_EQ(top.exit_code, 0);
  std::vector<std::string> commands;
  const std::regex line(R"(^  ([a-z-]+)\t)");
  for (const std::string& l : split(top.out, '\n')) {
    std::smatch m;
    if (!std::regex_search(l, m, line)) continue;
    const std::string name = m[1];
    const CommandResult help = run_cli(name + " --help");
    std::smatch sub;
    const std::regex subcommands("^usage: waymark " + name + R"( ([a-z-]+(\|[a-z-]+)+))");
    const std::string first = split(help.out, '\n').empty() ? "" : split(help.out, '\n')[0];
    if (std::regex_search(first, sub, subcommands)) {
      for (const std::string& s : split(sub[1], '|')) commands.push_back(name + " " + s);
    } else {
      commands.push_back(name);
    }
  }
  return commands;
}

std::vector<OptionHelp> options_of(const std::string& command) {
  const CommandResult help = run_cli(command + " --help");
  EXPECT_EQ(help.exit_code, 0) << command << ": " << help.err;
  std::vector<OptionHelp> options;
  const std::vector<std::string> lines = split(help.out, '\n');
  const std::regex option_line(R"(^  --([a-z0-9-]+)( VALUE)?$)");
  const std::regex range(R"((a number|an integer) from (\S+) to (\S+?)( \(|$))");
  for (std::size_t i = 0; i < lines.size(); ++i) {
    std::smatch m;
    if (!std::regex_match(lines[i], m, option_line)) continue;
    OptionHelp o;
    o.name = m[1];
    o.kind = m[2].matched ? "text" : "flag";
    const std::string text = i + 1 < lines.size() ? lines[i + 1] : "";
    std::smatch r;
    if (std::regex_search(text, r, range)) {
      o.kind = r[1] == "a number" ? "number" : "integer";
      o.min = std::stod(r[2]);
      o.max = std::stod(r[3]);
    } else if (text.find("; one of ") != std::string::npos) {
      o.kind = "choice";
    }
    options.push_back(o);
  }
  return options;
}

// Bad usage: exit 2, nothing on stdout, one line on stderr naming the flag.
void expect_usage_error(const std::string& args, const std::string& flag) {
  const CommandResult r = run_cli(args);
  EXPECT_EQ(r.exit_code, 2) << args << "\n" << r.err;
  EXPECT_TRUE(r.out.empty()) << args << "\n" << r.out;
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << args << ": not one line: " << r.err;
  EXPECT_NE(r.err.find("--" + flag), std::string::npos) << args << ": " << r.err;
}

std::string shown(double v) {
  std::ostringstream out;
  out << v;
  return out.str();
}

// Bad values of one option, each an argument string for run_cli.
std::vector<std::string> bad_values(const std::string& prefix, const OptionHelp& o) {
  if (o.kind == "choice") return {prefix + "no-such-value"};
  const double below = o.min - std::max(1.0, std::abs(o.min));
  const double above = o.max * 10.0 + 1.0;
  std::vector<std::string> cases = {prefix + "'" + shown(below) + "'",
                                    prefix + "'" + shown(above) + "'", prefix + "nan"};
  if (o.kind == "integer") cases.push_back(prefix + shown(o.min + 0.5));
  return cases;
}

TEST(CliHostile, EveryNumericOptionRefusesValuesOutsideItsRange) {
  std::vector<std::pair<std::string, std::string>> cases;  // arguments, flag
  std::size_t options = 0;
  for (const std::string& command : every_command()) {
    for (const OptionHelp& o : options_of(command)) {
      if (o.kind == "flag") continue;
      if (o.kind == "text") {
        EXPECT_TRUE(kFreeText.count(o.name)) << command << " --" << o.name
                                             << " takes free text: declare its range or "
                                                "choices, or list it in kFreeText";
        continue;
      }
      if (o.kind != "choice") {
        ASSERT_LT(o.min, o.max) << command << " --" << o.name;
      }
      for (const std::string& args : bad_values(command + " --" + o.name + " ", o)) {
        cases.emplace_back(args, o.name);
      }
      ++options;
    }
  }
  // The commands have dozens of numeric and choice options; far fewer means
  // the help format changed and this test silently stopped looking.
  EXPECT_GT(options, 50u);
  // Each case is a process start: four at a time keep the test short.
  std::vector<CommandResult> results(cases.size());
  std::vector<std::thread> workers;
  std::atomic<std::size_t> next{0};
  for (int w = 0; w < 4; ++w) {
    workers.emplace_back([&] {
      for (std::size_t i = next++; i < cases.size(); i = next++)
        results[i] = run_cli(cases[i].first);
    });
  }
  for (std::thread& t : workers) t.join();
  for (std::size_t i = 0; i < cases.size(); ++i) {
    const CommandResult& r = results[i];
    const std::string& args = cases[i].first;
    EXPECT_EQ(r.exit_code, 2) << args << "\n" << r.err;
    EXPECT_TRUE(r.out.empty()) << args << "\n" << r.out;
    EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << args << ": not one line: " << r.err;
    EXPECT_NE(r.err.find("--" + cases[i].second), std::string::npos) << args << ": " << r.err;
  }
}

TEST(CliHostile, ExplodingParametersAreRefusedAtOnce) {
  // Each ran for minutes or without end in wave 1.
  expect_usage_error("register a.pcd b.pcd --voxel 1e-9", "voxel");
  expect_usage_error("tile-encode a.pcd --precision 1", "precision");
  expect_usage_error("simulate --length-m -5 --dry-run", "length-m");
  expect_usage_error("simulate --frames 0 --dry-run", "frames");
  expect_usage_error("tile-encode a.pcd --edge 0", "edge");
  expect_usage_error("map build --store s.db --map m --precision 0 seq", "precision");
}

TEST(CliHostile, StreamsDevicesAndFoldersAreNotReadAsFiles) {
  TempDir dir;
  const std::string fifo = dir.file("pipe.bin");
  ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
  // Opening a FIFO blocks until a writer comes: a hang without the check.
  for (const auto& [path, problem] : std::vector<std::pair<std::string, std::string>>{
           {fifo, "FIFO"}, {"/dev/zero", "device"}, {dir.path().string(), "directory"}}) {
    const CommandResult r = run_cli("info '" + path + "'");
    EXPECT_EQ(r.exit_code, 1) << path << ": " << r.err;
    EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << r.err;
    EXPECT_NE(r.err.find(path), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(problem), std::string::npos) << r.err;
  }
  const CommandResult gt = run_cli("eval --gt /dev/zero --est /dev/zero");
  EXPECT_EQ(gt.exit_code, 1) << gt.err;
  EXPECT_NE(gt.err.find("/dev/zero"), std::string::npos) << gt.err;
}

TEST(CliHostile, ACloudPromisingTooManyPointsIsRefusedBeforeAllocating) {
  TempDir dir;
  // A valid binary_compressed header that inflates to 2^27 points (about 3
  // GB as a cloud): refused by the point cap, naming the file, at once.
  const std::string path = dir.file("huge.pcd");
  {
    std::ofstream out(path, std::ios::binary);
    out << "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
           "WIDTH 134217728\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 134217728\n"
           "DATA binary_compressed\n";
    // The size prefix: LZF bytes, then the 2^27 x 12 bytes they unpack to.
    const std::uint32_t sizes[2] = {64, 134217728u * 12u};
    out.write(reinterpret_cast<const char*>(sizes), sizeof sizes);
    out << std::string(64, '\0');
  }
  const CommandResult r = run_cli("info '" + path + "'");
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find(path), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("over the limit"), std::string::npos) << r.err;
  // The cap is the user's to lift, and a lower one holds for small files.
  const std::string small = dir.file("small.bin");
  std::ofstream(small, std::ios::binary) << std::string(16 * 100, '\0');
  const CommandResult capped = run_cli("info '" + small + "'", "WAYMARK_MAX_POINTS=50");
  EXPECT_EQ(capped.exit_code, 1) << capped.err;
  EXPECT_NE(capped.err.find("WAYMARK_MAX_POINTS"), std::string::npos) << capped.err;
  EXPECT_EQ(run_cli("info '" + small + "'", "WAYMARK_MAX_POINTS=100").exit_code, 0);
}

TEST(CliHostile, BinaryBytesInAMessageAreEscapedOntoOneLine) {
  TempDir dir;
  const std::string path = dir.file("junk.ply");
  std::ofstream(path, std::ios::binary)
      << "ply\nformat \x01\x02\x1b[31m\xff\xfe binary\nend_header\n";
  const CommandResult r = run_cli("info '" + path + "'");
  EXPECT_EQ(r.exit_code, 1) << r.err;
  ASSERT_FALSE(r.err.empty());
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << r.err;
  for (std::size_t i = 0; i + 1 < r.err.size(); ++i) {
    const auto c = static_cast<unsigned char>(r.err[i]);
    EXPECT_TRUE(c >= 0x20 && c < 0x7F) << "raw byte " << int(c) << " in: " << r.err;
  }
}

TEST(CliHostile, ResultsDoNotClaimWhatTheyAreNot) {
  TempDir dir;
  // An RPE over zero pairs would be a perfect 0.
  const std::string poses = dir.file("poses.txt");
  {
    std::ofstream out(poses);
    for (int i = 0; i < 5; ++i) out << "1 0 0 " << i << " 0 1 0 0 0 0 1 0\n";
  }
  expect_usage_error("eval --gt '" + poses + "' --est '" + poses + "' --rpe-delta 5", "rpe-delta");
  EXPECT_EQ(run_cli("eval --gt '" + poses + "' --est '" + poses + "' --rpe-delta 4").exit_code, 0);
  // A preview frame past the end is reported before simulating, not skipped.
  const CommandResult sim = run_cli(
      "simulate --sensor vlp16 --length-m 5 --frames 3 --dry-run "
      "--preview '" +
      dir.file("p.png") + "' --preview-frame 3");
  EXPECT_EQ(sim.exit_code, 2) << sim.err;
  EXPECT_NE(sim.err.find("--preview-frame"), std::string::npos) << sim.err;
  EXPECT_FALSE(std::filesystem::exists(dir.file("p.png")));
}

TEST(CliHostile, TileEncodeKeepsItsGuaranteeOnARealScan) {
  WAYMARK_SHARED_FILE(scan, "kitti00/velodyne/000094.bin");
  // Wave 1 reported 0.024-0.032 m against a 0.010 guarantee here: its check
  // paired decoded and original points greedily, not the codec's quanta.
  const CommandResult r = run_cli("tile-encode --json '" + scan.string() + "'");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["unmatched_points"], 0);
  EXPECT_LE(j["max_error_m"].get<double>(), j["error_bound_m"].get<double>());
  EXPECT_LE(j["error_bound_m"].get<double>(), 0.01 + 1e-9);
}

}  // namespace
}  // namespace waymark::test
