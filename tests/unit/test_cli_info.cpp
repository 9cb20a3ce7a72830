// `waymark info` end to end: the JSON contract, and bad input giving exit 1
// with one line on stderr that names the file.
#include <gtest/gtest.h>

#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>

#include "test_support.hpp"

namespace waymark::test {
namespace {

using nlohmann::json;

void write_bytes(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary) << bytes;
}

std::string kitti_points(const std::vector<std::array<float, 4>>& points) {
  return std::string(reinterpret_cast<const char*>(points.data()), points.size() * 16);
}

// The error contract: exit 1, exactly one line on stderr, naming the file.
void expect_one_line_error(const CommandResult& r, const std::string& file,
                           const std::string& problem) {
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_TRUE(r.out.empty()) << r.out;
  ASSERT_FALSE(r.err.empty());
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << "more than one line: " << r.err;
  EXPECT_NE(r.err.find(file), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(problem), std::string::npos) << r.err;
}

TEST(CliInfo, KittiScanJsonMatchesTheDataReadme) {
  WAYMARK_SHARED_FILE(scan, "kitti00/velodyne/000094.bin");
  const CommandResult r = run_cli("info --json '" + scan.string() + "'");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["points"], 121618);  // shared/data/README.md
  EXPECT_EQ(j["fields"], json({"x", "y", "z", "intensity"}));
  ASSERT_EQ(j["bbox_min"].size(), 3u);
  ASSERT_EQ(j["bbox_max"].size(), 3u);
  for (int i = 0; i < 3; ++i) EXPECT_LT(j["bbox_min"][i], j["bbox_max"][i]);
  // An HDL-64E mounted on a car: the scan spans tens of metres around the origin.
  EXPECT_LT(j["bbox_min"][0].get<double>(), -30.0);
  EXPECT_GT(j["bbox_max"][0].get<double>(), 30.0);
}

TEST(CliInfo, LasJsonHasTheContractKeys) {
  WAYMARK_SHARED_FILE(las, "airborne/autzen_trim.las");
  const CommandResult r = run_cli("info '" + las.string() + "' --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["points"], 110000);
  for (const char* key : {"points", "fields", "bbox_min", "bbox_max"}) EXPECT_TRUE(j.contains(key));
}

TEST(CliInfo, HumanOutputIsATable) {
  TempDir dir;
  const std::string path = dir.file("two.bin");
  write_bytes(path, kitti_points({{1, 2, 3, 0.5f}, {-1, -2, -3, 0.25f}}));
  const CommandResult r = run_cli("info '" + path + "'");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("points   2"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("bbox min -1.000 -2.000 -3.000"), std::string::npos) << r.out;
}

TEST(CliInfo, TruncatedKittiFile) {
  TempDir dir;
  const std::string path = dir.file("cut.bin");
  write_bytes(path, kitti_points({{1, 2, 3, 0}}).substr(0, 10));
  expect_one_line_error(run_cli("info '" + path + "'"), path, "truncated");
}

TEST(CliInfo, EmptyFile) {
  TempDir dir;
  const std::string path = dir.file("empty.bin");
  write_bytes(path, "");
  expect_one_line_error(run_cli("info '" + path + "'"), path, "empty");
}

TEST(CliInfo, NanCoordinatesAreRefusedUnlessDropped) {
  TempDir dir;
  const std::string path = dir.file("nan.bin");
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  write_bytes(path, kitti_points({{1, 2, 3, 0}, {nan, 0, 0, 0}, {0, inf, 0, 0}}));
  expect_one_line_error(run_cli("info '" + path + "'"), path, "point 1");
  const CommandResult dropped = run_cli("info --json --drop-invalid '" + path + "'");
  ASSERT_EQ(dropped.exit_code, 0) << dropped.err;
  const json j = json::parse(dropped.out);
  EXPECT_EQ(j["points"], 1);
  EXPECT_EQ(j["dropped_invalid"], 2);
}

TEST(CliInfo, UnknownExtension) {
  TempDir dir;
  const std::string path = dir.file("cloud.xyz");
  write_bytes(path, "1 2 3\n");
  expect_one_line_error(run_cli("info '" + path + "'"), path, "unknown extension '.xyz'");
}

TEST(CliInfo, LazIsRefusedClearly) {
  TempDir dir;
  const std::string path = dir.file("cloud.laz");
  write_bytes(path, "LASF");
  expect_one_line_error(run_cli("info '" + path + "'"), path, "LAZ");
}

TEST(CliInfo, MissingFile) {
  expect_one_line_error(run_cli("info /nonexistent/scan.bin"), "/nonexistent/scan.bin",
                        "no such file");
}

TEST(CliInfo, BadUsageExitsTwo) {
  EXPECT_EQ(run_cli("info").exit_code, 2);
  EXPECT_EQ(run_cli("info a.bin b.bin").exit_code, 2);
  EXPECT_EQ(run_cli("info --no-such-flag a.bin").exit_code, 2);
  EXPECT_EQ(run_cli("info --format xyz a.bin").exit_code, 2);
  EXPECT_EQ(run_cli("no-such-command").exit_code, 2);
  EXPECT_EQ(run_cli("info --help").exit_code, 0);
}

TEST(CliInfo, NcltNeedsItsFormatFlag) {
  WAYMARK_SHARED_FILE(scan, "nclt/1326652795280148.bin");
  const CommandResult r = run_cli("info --json --format nclt '" + scan.string() + "'");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  EXPECT_EQ(j["points"], 23546);  // shared/data/README.md
  EXPECT_EQ(j["fields"], json({"x", "y", "z", "intensity", "ring"}));
  // uint16 * 0.005 - 100 m: every coordinate lies in [-100, 227.675].
  for (int i = 0; i < 3; ++i) {
    EXPECT_GE(j["bbox_min"][i].get<double>(), -100.0);
    EXPECT_LE(j["bbox_max"][i].get<double>(), 227.675);
  }
}

}  // namespace
}  // namespace waymark::test
