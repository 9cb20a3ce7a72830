// waymark align-aerial UAV LIDAR: the similarity (scale, rotation,
// translation) mapping a UAV photogrammetry cloud onto a LiDAR map, found
// with no initial guess. Both clouds must have z up (gravity known to a few
// degrees); units may differ (the scale absorbs them).
#include <cstdio>
#include <iostream>

#include "aerial/align_aerial.hpp"
#include "aerial_output.hpp"
#include "args.hpp"
#include "cloud/io.hpp"
#include "commands.hpp"
#include "output.hpp"

namespace waymark::cli {

namespace {

aerial::AerialMethod method_from(const std::string& name) {
  if (const auto method = aerial::aerial_method_from_name(name)) return *method;
  throw UsageError("unknown --method '" + name + "' (expected heightmap, fpfh or open-ground)");
}

void print_human(const aerial::AerialResult& r) {
  std::printf("%s (%s, %.0f ms)\n", r.converged ? "converged" : "NOT converged", r.method.c_str(),
              r.ms);
  if (!r.converged) std::printf("reason      %s\n", r.reason.c_str());
  std::printf("scale       %.6f\n", r.scale);
  std::printf("matches     %zu (of %zu candidates; keypoints %zu / %zu)\n", r.matches,
              r.candidate_matches, r.source_keypoints, r.target_keypoints);
  std::printf("correlation %.3f, surface rms %.3f, observability %.4f\n", r.correlation, r.rms,
              r.observability);
  std::printf("T_target_source\n");
  for (int row = 0; row < 4; ++row)
    std::printf("  % .9f % .9f % .9f % .6f\n", r.transform(row, 0), r.transform(row, 1),
                r.transform(row, 2), r.transform(row, 3));
}

}  // namespace

int run_align_aerial(const Args& args) {
  // With --server the cloud is aligned by waymarkd against a stored map.
  for (const std::string& arg : args) {
    if (arg != "--server" && arg.rfind("--server=", 0) != 0) continue;
#ifdef WAYMARK_WITH_CLIENT
    return run_align_aerial_remote(args);
#else
    throw UsageError("--server: this waymark was built without the server client");
#endif
  }
  ArgParser parser("align-aerial",
                   "UAV LIDAR [--json] [--method heightmap|fpfh|open-ground] [--no-refine] "
                   "[--max-tilt-deg D]");
  parser.flag("json", "print one JSON object on stdout")
      .choice("method",
              "heightmap (2D height-map keypoints; falls back to open-ground when it declines), "
              "fpfh (3D FPFH features) or open-ground (the street network's shape, for a "
              "street-level LiDAR map)",
              "heightmap", {"heightmap", "fpfh", "open-ground"})
      .flag("no-refine", "stop after the coarse estimate (no point-to-plane refinement)")
      .number("max-tilt-deg", "largest tilt between the clouds' up axes to accept", "10", 0.1, 90)
      .integer("seed", "random seed of the RANSAC", "1", 0, 2147483647)
      .positionals(2, 2, "UAV LIDAR");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage()
              << "\nWith --server ADDR --map NAME FILE the server aligns FILE against the map's"
                 " own tiles (waymark align-aerial --server ADDR --help).\n";
    return 0;
  }

  aerial::AerialOptions options;
  options.method = method_from(*parser.get("method"));
  options.refine = !parser.has("no-refine");
  options.max_tilt_deg = parser.get_double("max-tilt-deg", 10.0);
  if (!(options.max_tilt_deg > 0.0 && options.max_tilt_deg <= 180.0))
    throw UsageError("--max-tilt-deg must be in (0, 180]");
  const long seed = parser.get_int("seed", 1);
  if (seed < 0) throw UsageError("--seed must not be negative");
  options.seed = static_cast<std::uint64_t>(seed);

  const std::string& uav_path = parser.positional()[0];
  const std::string& lidar_path = parser.positional()[1];
  const PointCloud uav = io::read_cloud(uav_path).cloud;
  const PointCloud lidar = io::read_cloud(lidar_path).cloud;
  const aerial::AerialResult r = aerial::align_aerial(uav, lidar, options);

  if (parser.has("json")) {
    print_json(aerial_result_json(r, uav.size(), lidar.size()));
  } else {
    print_human(r);
  }
  // Exit 1 with the reason on stderr too, so a script sees why without --json.
  if (!r.converged) std::fprintf(stderr, "align-aerial: not converged: %s\n", r.reason.c_str());
  return r.converged ? 0 : 1;
}

}  // namespace waymark::cli
