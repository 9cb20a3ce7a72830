// waymark tile-encode FILE: encodes a cloud file as map tiles (grid cells,
// levels of detail, Draco with every attribute the map keeps), decodes them
// again and reports size, single-core throughput and the largest error.
#include <cstdio>
#include <filesystem>
#include <iostream>

#include "args.hpp"
#include "cloud/io.hpp"
#include "commands.hpp"
#include "common/enum_names.hpp"
#include "output.hpp"
#include "tiles/cloud_tiling.hpp"

namespace waymark::cli {

namespace {

constexpr EnumNames<tiles::TileMethod, 2> kTileMethodNames{
    {{{tiles::TileMethod::kSequential, "sequential"}, {tiles::TileMethod::kKdTree, "kd-tree"}}}};
constexpr EnumNames<tiles::TileOrder, 2> kTileOrderNames{
    {{{tiles::TileOrder::kChain, "chain"}, {tiles::TileOrder::kHilbert, "hilbert"}}}};

tiles::TileMethod parse_method(const std::string& name) {
  if (const auto method = kTileMethodNames.from_name(name)) return *method;
  throw UsageError("unknown --method '" + name + "' (" + kTileMethodNames.list(", ", " or ") + ")");
}

tiles::TileOrder parse_order(const std::string& name) {
  if (const auto order = kTileOrderNames.from_name(name)) return *order;
  throw UsageError("unknown --order '" + name + "' (" + kTileOrderNames.list(", ", " or ") + ")");
}

}  // namespace

int run_tile_encode(const Args& args) {
  ArgParser parser(
      "tile-encode",
      "FILE [--precision M] [--step S] [--edge M] [--no-lod] [--method sequential|kd-tree] "
      "[--order chain|hilbert] [--speed 0..10] [--attributes] [--json]");
  parser.flag("json", "print one JSON object on stdout")
      .number("precision", "guaranteed maximum position error per point, in the file's units",
              "0.01", 0.0001, 0.25)
      .number("step", "quantise on this grid step per axis instead (e.g. a LAS file's scale)",
              std::nullopt, 0.00001, 0.25)
      .number("edge", "tile edge, in the file's units", "32", 1, 100000)
      .flag("no-lod", "one tile per cell instead of a level-of-detail pyramid")
      .choice("method", "Draco coding: sequential (default) or kd-tree", "sequential",
              {"sequential", "kd-tree"})
      .choice("order", "sequential point order: chain (smallest) or hilbert (faster)", "chain",
              {"chain", "hilbert"})
      .integer("speed", "Draco speed, 0 (smallest) to 10 (fastest)", "5", 0, 10)
      .flag("attributes", "also measure the bytes each attribute takes")
      .option("format", "read FILE as this format instead of guessing from its extension")
      .positionals(1, 1, "FILE");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage();
    return 0;
  }
  tiles::CloudTilingOptions options;
  options.codec.precision_m = parser.get_double("precision", 0.01);
  options.codec.step = parser.get_double("step", 0.0);
  options.codec.method = parse_method(*parser.get("method"));
  options.codec.order = parse_order(*parser.get("order"));
  options.codec.speed = static_cast<int>(parser.get_int("speed", 5));
  options.measure_attributes = parser.has("attributes");
  options.tile_edge = parser.get_double("edge", 32.0);
  options.levels_of_detail = !parser.has("no-lod");
  if (!(options.codec.precision_m > 0)) throw UsageError("--precision must be positive");
  if (options.codec.step < 0) throw UsageError("--step must be positive");

  io::ReadOptions read;
  if (const auto name = parser.get("format")) {
    read.format = io::format_from_name(*name);
    if (read.format == io::Format::kUnknown) throw UsageError("unknown --format '" + *name + "'");
  }
  const std::string& path = parser.positional()[0];
  const PointCloud cloud = io::read_cloud(path, read).cloud;
  // A LAS grid is offset + k * scale: anchor ours there so --step can match it.
  if (cloud.meta.las_point_format >= 0) options.codec.grid_anchor = cloud.meta.las_offset;
  const tiles::CloudTilingReport r = tiles::encode_cloud_as_tiles(cloud, options);
  std::error_code ec;
  const auto file_bytes = std::filesystem::file_size(path, ec);

  Json j;
  j["file"] = path;
  j["points"] = r.points;
  j["tiles"] = r.tiles;
  j["bytes"] = r.bytes;
  j["bytes_per_point"] =
      r.points ? static_cast<double>(r.bytes) / static_cast<double>(r.points) : 0.0;
  j["file_bytes"] = ec ? 0 : file_bytes;
  j["max_error_m"] = r.max_error;
  j["error_bound_m"] = r.error_bound;
  j["unmatched_points"] = r.unmatched;
  j["encode_mpts_s"] = r.encode_mpts_s();
  j["decode_mpts_s"] = r.decode_mpts_s();
  j["fields"] = cloud.field_names();
  if (options.measure_attributes) {
    const auto per_point = [&](std::size_t bytes) {
      return r.points ? static_cast<double>(bytes) / static_cast<double>(r.points) : 0.0;
    };
    j["bytes_per_point_by_attribute"] = {{"position_with_header", per_point(r.breakdown.position)},
                                         {"rgb", per_point(r.breakdown.rgb)},
                                         {"intensity", per_point(r.breakdown.intensity)},
                                         {"label", per_point(r.breakdown.label)},
                                         {"session", per_point(r.breakdown.session)}};
  }
  if (parser.has("json")) {
    print_json(j);
  } else {
    std::printf("points     %llu in %llu tiles\n", static_cast<unsigned long long>(r.points),
                static_cast<unsigned long long>(r.tiles));
    std::printf("bytes      %llu (%.3f per point; the file has %llu)\n",
                static_cast<unsigned long long>(r.bytes), j["bytes_per_point"].get<double>(),
                static_cast<unsigned long long>(j["file_bytes"].get<std::uint64_t>()));
    std::printf("max error  %.6f (guaranteed %.6f)\n", r.max_error, r.error_bound);
    std::printf("encode     %.2f Mpts/s, decode %.2f Mpts/s (one core)\n", r.encode_mpts_s(),
                r.decode_mpts_s());
  }
  // A decoded point without an original, or one farther from it than the
  // guaranteed error, means the codec broke its promise: say so, exit 1.
  const bool kept_promise = r.unmatched == 0 && r.max_error <= r.error_bound;
  if (!kept_promise) {
    std::cerr << "error: " << path << ": the decoded tiles break the codec's guarantee ("
              << r.unmatched << " points without an original, max error " << r.max_error
              << " against the guaranteed " << r.error_bound << ")\n";
  }
  return kept_promise ? 0 : 1;
}

}  // namespace waymark::cli
