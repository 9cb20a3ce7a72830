// waymark compare REFERENCE CLOUD: cloud-to-cloud absolute distance of every
// CLOUD point to REFERENCE (after a rigid alignment with --align).
#include <cmath>
#include <cstdio>
#include <iostream>
#include <limits>

#include "args.hpp"
#include "cloud/io.hpp"
#include "commands.hpp"
#include "common/error.hpp"
#include "eval/cloud_distance.hpp"
#include "output.hpp"

namespace waymark::cli {

int run_compare(const Args& args) {
  ArgParser parser("compare",
                   "REFERENCE CLOUD [--align] [--max-distance M] [--bins N] [--plot PNG] [--json]");
  parser.flag("json", "print one JSON object on stdout")
      .flag("align", "align CLOUD onto REFERENCE first (ICP from the identity, then global)")
      .number("max-distance", "leave points farther than M metres out (counted as outside)",
              std::nullopt, 0.001, 100000)
      .integer("bins", "histogram bins (default 20)", std::string("20"), 1, 1000)
      .option("plot", "write the histogram and a box plot to this PNG")
      .flag("drop-invalid", "skip points with NaN/Inf coordinates instead of refusing a file")
      .positionals(2, 2, "REFERENCE CLOUD");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage()
              << "\nDistance of every CLOUD point to its nearest REFERENCE point: mean, std, "
                 "median, p95, max and a histogram.\n";
    return 0;
  }
  eval::CloudDistanceOptions options;
  options.align = parser.has("align");
  if (parser.has("max-distance")) {
    options.max_distance_m = parser.get_double("max-distance", 0.0);
    if (!(options.max_distance_m > 0.0) || !std::isfinite(options.max_distance_m))
      throw UsageError("--max-distance must be a positive number of metres");
  }
  const long bins = parser.get_int("bins", 20);
  if (bins < 1 || bins > 10000) throw UsageError("--bins must be between 1 and 10000");
  options.histogram_bins = static_cast<int>(bins);
  io::ReadOptions read;
  read.drop_invalid = parser.has("drop-invalid");
  const std::string& reference_path = parser.positional()[0];
  const std::string& cloud_path = parser.positional()[1];
  const PointCloud reference = io::read_cloud(reference_path, read).cloud;
  if (reference.empty()) throw InputError(reference_path, "no points to compare against");
  const PointCloud cloud = io::read_cloud(cloud_path, read).cloud;
  if (cloud.empty()) throw InputError(cloud_path, "no points to compare");
  const eval::CloudDistanceResult r = eval::cloud_distance(reference, cloud, options);
  if (const auto plot = parser.get("plot")) eval::write_distance_plot(r, *plot);

  Json j;
  j["reference"] = reference_path;
  j["cloud"] = cloud_path;
  j["points"] = r.points;
  j["outside"] = r.outside;
  j["mean_m"] = r.mean_m;
  j["std_m"] = r.std_m;
  j["median_m"] = r.median_m;
  j["p95_m"] = r.p95_m;
  j["max_m"] = r.max_m;
  j["histogram"] = {{"edges_m", r.histogram_edges}, {"counts", r.histogram_counts}};
  if (std::isfinite(options.max_distance_m)) j["max_distance_m"] = options.max_distance_m;
  if (r.aligned) {
    Json transform = Json::array();
    for (int k = 0; k < 16; ++k) transform.push_back(r.transform(k / 4, k % 4));
    j["transform"] = transform;
    j["align_converged"] = r.align_converged;
    j["align_method"] = r.align_method;
    j["align_fitness"] = r.align_fitness;
    if (!r.align_converged) j["align_reason"] = r.align_reason;
  }
  if (const auto plot = parser.get("plot")) j["plot"] = *plot;
  j["ms"] = r.ms;
  if (parser.has("json")) {
    print_json(j);
  } else {
    std::printf("points   %zu (%zu outside)\n", r.points, r.outside);
    std::printf("mean     %.4f m  std %.4f m\n", r.mean_m, r.std_m);
    std::printf("median   %.4f m  p95 %.4f m  max %.4f m\n", r.median_m, r.p95_m, r.max_m);
    if (r.aligned) {
      std::printf("aligned  %s (%s, fitness %.3f)\n",
                  r.align_converged ? "converged" : "NOT converged", r.align_method.c_str(),
                  r.align_fitness);
    }
  }
  if (r.aligned && !r.align_converged) {
    std::cerr << "warning: the alignment did not converge (" << r.align_reason
              << "); distances are after the best pose found\n";
  }
  return 0;
}

}  // namespace waymark::cli
