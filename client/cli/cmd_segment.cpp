// waymark segment SCAN: point labels of one scan (ground or water, wall,
// overhead obstacle, vegetation, noise, object), their counts and the time;
// optionally the scan with LAS classification codes and a top-view picture.
#include <cmath>
#include <cstdio>
#include <iostream>
#include <string>

#include "args.hpp"
#include "cloud/io.hpp"
#include "commands.hpp"
#include "common/error.hpp"
#include "common/png.hpp"
#include "output.hpp"
#include "segment/segment.hpp"
#include "segment/segment_view.hpp"

namespace waymark::cli {

namespace {

segment::SegmentProfile chosen_profile(const ArgParser& parser) {
  const std::string name = parser.get("profile").value_or("road");
  auto profile = segment::profile_by_name(name);
  if (!profile) {
    throw UsageError("unknown --profile '" + name + "' (expected " + segment::profile_list() + ")");
  }
  if (const auto c = parser.get("clearance-m")) {
    const double clearance = parser.get_double("clearance-m", profile->clearance_m);
    if (!(clearance > 0.0 && std::isfinite(clearance))) {
      throw UsageError("--clearance-m '" + *c + "' must be a positive number of metres");
    }
    profile->clearance_m = clearance;
  }
  if (const auto s = parser.get("sensor-height-m")) {
    const double height = parser.get_double("sensor-height-m", profile->sensor_height_m);
    if (!(height > 0.0 && std::isfinite(height))) {
      throw UsageError("--sensor-height-m '" + *s + "' must be a positive number of metres");
    }
    profile->sensor_height_m = height;
  }
  return *profile;
}

void check_output_format(const std::string& path) {
  const io::Format f = io::format_from_path(path);
  if (f != io::Format::kLas && f != io::Format::kPly && f != io::Format::kPcd) {
    throw UsageError("--out '" + path + "': write .las, .ply or .pcd");
  }
}

}  // namespace

int run_segment(const Args& args) {
  ArgParser parser("segment",
                   "SCAN [--profile road|boat|handheld] [--out FILE.las|.ply|.pcd] "
                   "[--preview PNG] [--clearance-m M] [--sensor-height-m M] [--json]");
  parser.flag("json", "print one JSON object on stdout")
      .choice("profile", "platform and sensor defaults: " + segment::profile_list(), "road",
              {"road", "boat", "handheld"})
      .option("out", "write the scan with labels as LAS classification codes (.las, .ply, .pcd)")
      .option("preview", "write a top view coloured by label (PNG)")
      .number("preview-half-m", "half the width of the preview in metres", "40", 1, 10000)
      .number("clearance-m", "overhead obstacles start this high above the surface", std::nullopt,
              0.1, 100)
      .number("sensor-height-m", "the sensor's height above the surface it moves on (prior)",
              std::nullopt, 0.05, 100)
      .option("format", "read SCAN as this format instead of guessing from its extension")
      .flag("drop-invalid", "skip points with NaN/Inf coordinates instead of refusing the file")
      .positionals(1, 1, "SCAN");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage();
    return 0;
  }
  const segment::SegmentProfile profile = chosen_profile(parser);
  const auto out_path = parser.get("out");
  if (out_path) check_output_format(*out_path);
  const double half_m = parser.get_double("preview-half-m", 40.0);
  if (!(half_m > 0.0 && std::isfinite(half_m))) {
    throw UsageError("--preview-half-m must be a positive number of metres");
  }
  io::ReadOptions read;
  read.drop_invalid = parser.has("drop-invalid");
  if (const auto name = parser.get("format")) {
    read.format = io::format_from_name(*name);
    if (read.format == io::Format::kUnknown) throw UsageError("unknown --format '" + *name + "'");
  }
  const std::string& path = parser.positional()[0];
  PointCloud cloud = io::read_cloud(path, read).cloud;
  if (cloud.empty()) throw InputError(path, "the cloud has no points");

  segment::Segmenter segmenter(profile);
  const segment::SegmentResult& result = segmenter.segment(cloud);
  if (!result.problem.empty()) {
    throw InputError(path, "cannot segment: " + result.problem);
  }
  if (const auto png = parser.get("preview")) {
    write_png(*png, segment::render_labels_top_view(cloud, result, half_m, 1000));
  }
  if (out_path) {
    PointCloud labelled = cloud;
    segment::apply_las_labels(result, labelled);
    io::write_cloud(*out_path, labelled);
  }

  std::size_t surface = result.counts[static_cast<std::size_t>(segment::Label::kGround)] +
                        result.counts[static_cast<std::size_t>(segment::Label::kWater)];
  const double surface_share =
      cloud.empty() ? 0.0 : static_cast<double>(surface) / static_cast<double>(cloud.size());
  Json labels = Json::object();
  for (int l = 0; l < segment::kLabelCount; ++l) {
    labels[std::string(segment::label_name(static_cast<segment::Label>(l)))] = result.counts[l];
  }
  Json j;
  j["file"] = path;
  j["points"] = cloud.size();
  j["profile"] = profile.name;
  j["labels"] = labels;
  j["surface_share"] = surface_share;
  j["ms"] = result.ms;
  j["rows"] = result.rows;
  j["columns"] = result.columns;
  j["scan_lines"] = result.scan_lines;
  if (out_path) j["out"] = *out_path;
  if (parser.has("json")) {
    print_json(j);
    return 0;
  }
  std::printf("file     %s (%zu points, %d scan lines from %s, %d columns)\n", path.c_str(),
              cloud.size(), result.rows, result.scan_lines.c_str(), result.columns);
  std::printf("profile  %s (clearance %.2f m)\n", profile.name.c_str(), profile.clearance_m);
  for (int l = 0; l < segment::kLabelCount; ++l) {
    const auto label = static_cast<segment::Label>(l);
    const std::string las = label == segment::Label::kVegetation
                                ? "3-5"
                                : std::to_string(segment::las_classification(label, 0.0f));
    std::printf("  %-11s %8zu  (LAS %s)\n", std::string(segment::label_name(label)).c_str(),
                result.counts[l], las.c_str());
  }
  std::printf("surface  %.1f %% of the points\ntime     %.2f ms\n", 100.0 * surface_share,
              result.ms);
  return 0;
}

}  // namespace waymark::cli
