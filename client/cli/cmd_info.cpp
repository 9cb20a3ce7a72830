// waymark info FILE: size, fields and bounds of a point cloud.
#include <cstdio>
#include <iostream>

#include "args.hpp"
#include "cloud/io.hpp"
#include "commands.hpp"
#include "output.hpp"

namespace waymark::cli {

int run_info(const Args& args) {
  ArgParser parser("info", "FILE [--json] [--format kitti|nclt|pcd|ply|las] [--drop-invalid]");
  parser.flag("json", "print one JSON object on stdout")
      .option("format", "read FILE as this format instead of guessing from its extension")
      .flag("drop-invalid", "skip points with NaN/Inf coordinates instead of refusing the file")
      .positionals(1, 1, "FILE");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage();
    return 0;
  }

  io::ReadOptions options;
  options.drop_invalid = parser.has("drop-invalid");
  if (const auto name = parser.get("format")) {
    options.format = io::format_from_name(*name);
    if (options.format == io::Format::kUnknown)
      throw UsageError("unknown --format '" + *name + "'");
  }
  const std::string& path = parser.positional()[0];
  const io::ReadResult result = io::read_cloud(path, options);
  const PointCloud& cloud = result.cloud;
  const Bounds bounds = cloud.bounds();

  Json j;
  j["file"] = path;
  j["format"] = cloud.meta.source_format;
  j["points"] = cloud.size();
  j["fields"] = cloud.field_names();
  j["bbox_min"] = bounds.empty ? Json::array() : vec_json(bounds.min);
  j["bbox_max"] = bounds.empty ? Json::array() : vec_json(bounds.max);
  j["dropped_invalid"] = result.dropped_invalid;
  if (cloud.meta.las_point_format >= 0) {
    j["las_point_format"] = cloud.meta.las_point_format;
    j["las_scale"] = vec_json(cloud.meta.las_scale);
    j["las_offset"] = vec_json(cloud.meta.las_offset);
  }
  j["crs_wkt"] = cloud.meta.crs_wkt;
  j["crs_geokeys"] = cloud.meta.crs_geokeys;

  if (parser.has("json")) {
    print_json(j);
    return 0;
  }
  std::printf("file     %s (%s)\n", path.c_str(), cloud.meta.source_format.c_str());
  std::printf("points   %zu", cloud.size());
  if (result.dropped_invalid) std::printf(" (%zu invalid dropped)", result.dropped_invalid);
  std::printf("\nfields  ");
  for (const auto& f : cloud.field_names()) std::printf(" %s", f.c_str());
  std::printf("\n");
  if (!bounds.empty) {
    std::printf("bbox min %.3f %.3f %.3f\n", bounds.min.x(), bounds.min.y(), bounds.min.z());
    std::printf("bbox max %.3f %.3f %.3f\n", bounds.max.x(), bounds.max.y(), bounds.max.z());
  }
  if (!cloud.meta.crs_wkt.empty())
    std::printf("crs      WKT (%zu chars)\n", cloud.meta.crs_wkt.size());
  if (!cloud.meta.crs_geokeys.empty()) std::printf("crs      %s\n", cloud.meta.crs_geokeys.c_str());
  return 0;
}

}  // namespace waymark::cli
