// waymark register SOURCE TARGET: T_target_source between two clouds.
#include <Eigen/LU>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "args.hpp"
#include "cloud/io.hpp"
#include "commands.hpp"
#include "common/error.hpp"
#include "output.hpp"
#include "registration/register.hpp"

namespace waymark::cli {

namespace {

// "16 numbers" (spaces and/or commas), row-major, a rigid transform.
Eigen::Matrix4d parse_transform(const std::string& text) {
  std::string spaced = text;
  for (char& c : spaced) {
    if (c == ',' || c == ';') c = ' ';
  }
  std::istringstream in(spaced);
  std::vector<double> values;
  std::string token;
  while (in >> token) {
    char* end = nullptr;
    const double v = std::strtod(token.c_str(), &end);
    if (end == token.c_str() || *end != '\0' || !std::isfinite(v)) {
      throw UsageError("--init: '" + token + "' is not a finite number");
    }
    values.push_back(v);
  }
  if (values.size() != 16) {
    throw UsageError("--init needs 16 numbers (a row-major 4x4), got " +
                     std::to_string(values.size()));
  }
  Eigen::Matrix4d m;
  for (int k = 0; k < 16; ++k) m(k / 4, k % 4) = values[static_cast<std::size_t>(k)];
  const Eigen::Matrix3d r = m.topLeftCorner<3, 3>();
  const bool rigid = (r.transpose() * r - Eigen::Matrix3d::Identity()).norm() < 1e-3 &&
                     r.determinant() > 0.0 && m.row(3).isApprox(Eigen::RowVector4d(0, 0, 0, 1));
  if (!rigid) throw UsageError("--init is not a rigid transform (rotation and 0 0 0 1 last row)");
  return m;
}

PointCloud read(const std::string& path, const ArgParser& parser) {
  io::ReadOptions options;
  options.drop_invalid = parser.has("drop-invalid");
  if (const auto name = parser.get("format")) {
    options.format = io::format_from_name(*name);
    if (options.format == io::Format::kUnknown)
      throw UsageError("unknown --format '" + *name + "'");
  }
  PointCloud cloud = io::read_cloud(path, options).cloud;
  if (cloud.empty()) throw InputError(path, "no points to register");
  return cloud;
}

}  // namespace

int run_register(const Args& args) {
  ArgParser parser("register",
                   "SOURCE TARGET [--method link3d|bev|icp|gicp|fpfh|auto] [--init \"16 numbers\"] "
                   "[--voxel M] [--min-fitness F] [--json]");
  parser.flag("json", "print one JSON object on stdout")
      .choice("method", "link3d, bev, icp, gicp, fpfh or auto", std::string("auto"),
              {"link3d", "bev", "icp", "gicp", "fpfh", "auto"})
      .option("init", "initial T_target_source, 16 numbers row-major (local methods start here)")
      .number("voxel", "working resolution in metres (default: from the clouds)", std::nullopt,
              0.005, 20)
      .number("min-fitness", "structure overlap needed to report convergence (default 0.4)",
              std::nullopt, 0, 1)
      .option("format", "read both files as this format instead of guessing from the extension")
      .flag("drop-invalid", "skip points with NaN/Inf coordinates instead of refusing a file")
      .positionals(2, 2, "SOURCE TARGET");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage()
              << "\nPrints T_target_source (maps SOURCE points into TARGET's frame). Exit 1 when "
                 "the registration did not converge (the reason is printed).\n";
    return 0;
  }
  registration::RegisterOptions options;
  const std::string method = *parser.get("method");
  const auto chosen = registration::method_from_name(method);
  if (!chosen) throw UsageError("unknown --method '" + method + "'");
  options.method = *chosen;
  if (const auto init = parser.get("init")) options.initial = parse_transform(*init);
  options.voxel_m = parser.get_double("voxel", 0.0);
  if (options.voxel_m < 0.0) throw UsageError("--voxel must be positive");
  if (parser.has("min-fitness")) {
    // An explicit threshold holds for every pose, two-way checked or not.
    options.min_fitness = parser.get_double("min-fitness", options.min_fitness);
    options.min_fitness_two_way = options.min_fitness;
    options.min_fitness_bev_sure = options.min_fitness;
  }

  const std::string& source_path = parser.positional()[0];
  const std::string& target_path = parser.positional()[1];
  const PointCloud source = read(source_path, parser);
  const PointCloud target = read(target_path, parser);
  const registration::RegisterResult r = registration::register_clouds(source, target, options);

  Json j;
  Json transform = Json::array();
  for (int k = 0; k < 16; ++k) transform.push_back(r.transform(k / 4, k % 4));
  j["source"] = source_path;
  j["target"] = target_path;
  j["transform"] = transform;
  j["fitness"] = r.fitness;
  j["rmse_m"] = r.rmse_m;
  j["inliers"] = r.inliers;
  j["ms"] = r.ms;
  j["method"] = r.method;
  j["converged"] = r.converged;
  j["reason"] = r.reason;
  j["overlap"] = r.overlap;
  j["constraint"] = r.constraint;
  j["voxel_m"] = r.voxel_m;
  j["keypoints"] = {r.source_keypoints, r.target_keypoints};
  j["matches"] = r.keypoint_matches;
  j["ransac_inliers"] = r.ransac_inliers;
  j["notes"] = r.notes;
  if (parser.has("json")) {
    print_json(j);
  } else {
    std::printf("%s (%s, %.1f ms)\n", r.converged ? "converged" : "NOT converged", r.method.c_str(),
                r.ms);
    if (!r.converged) std::printf("reason   %s\n", r.reason.c_str());
    std::printf("fitness  %.3f  rmse %.3f m  inliers %zu\n", r.fitness, r.rmse_m, r.inliers);
    std::printf("T_target_source\n");
    for (int row = 0; row < 4; ++row) {
      std::printf("  % .6f % .6f % .6f % .6f\n", r.transform(row, 0), r.transform(row, 1),
                  r.transform(row, 2), r.transform(row, 3));
    }
    if (!r.notes.empty()) std::fprintf(stderr, "notes: %s\n", r.notes.c_str());
  }
  // Exit 1 with the reason on stderr too (as align-aerial), so a script sees why without --json.
  if (!r.converged) std::fprintf(stderr, "register: not converged: %s\n", r.reason.c_str());
  return r.converged ? 0 : 1;
}

}  // namespace waymark::cli
