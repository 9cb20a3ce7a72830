// waymark eval --gt GT --est EST: KITTI relative error, ATE and RPE of an
// estimated trajectory against ground truth.
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <stdexcept>

#include "args.hpp"
#include "commands.hpp"
#include "common/error.hpp"
#include "common/input_file.hpp"
#include "eval/metrics.hpp"
#include "eval/trajectory.hpp"
#include "output.hpp"

namespace waymark::cli {

namespace {

std::string read_text_file(const std::string& path) {
  return read_input_file(path);
}

std::vector<double> parse_lengths(const std::string& text) {
  std::vector<double> lengths;
  std::stringstream in(text);
  for (std::string item; std::getline(in, item, ',');) {
    char* end = nullptr;
    const double v = std::strtod(item.c_str(), &end);
    if (item.empty() || *end != '\0' || !(v > 0.0)) {
      throw UsageError("--segments expects positive lengths in metres like 100,200, got '" + text +
                       "'");
    }
    lengths.push_back(v);
  }
  if (lengths.empty()) throw UsageError("--segments is empty");
  return lengths;
}

eval::PoseFormat format_option(const ArgParser& parser, const std::string& name) {
  const std::string value = parser.get(name).value_or("kitti");
  try {
    return eval::pose_format_from_name(value);
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
}

// Pairs the two trajectories: by index for KITTI files, by timestamp for TUM.
void match(const eval::Trajectory& gt, const eval::Trajectory& est, bool by_time, double max_dt,
           std::vector<eval::Pose>& gt_out, std::vector<eval::Pose>& est_out) {
  if (by_time) {
    for (const auto& [g, e] : eval::associate_by_time(gt, est, max_dt)) {
      gt_out.push_back(gt.poses[g]);
      est_out.push_back(est.poses[e]);
    }
    return;
  }
  const std::size_t n = std::min(gt.size(), est.size());
  gt_out.assign(gt.poses.begin(), gt.poses.begin() + static_cast<long>(n));
  est_out.assign(est.poses.begin(), est.poses.begin() + static_cast<long>(n));
}

Json optional_number(const std::optional<double>& v) {
  return v ? Json(*v) : Json(nullptr);
}

}  // namespace

int run_eval(const Args& args) {
  ArgParser parser("eval",
                   "--gt GT --est EST [--format kitti|tum] [--gt-format kitti|tum] [--calib CALIB] "
                   "[--segments 100,200,...] [--json]");
  parser.option("gt", "ground-truth pose file")
      .option("est", "estimated pose file")
      .choice("format", "pose format of EST (and of GT unless --gt-format): kitti or tum", "kitti",
              {"kitti", "tum"})
      .choice("gt-format", "pose format of GT", std::nullopt, {"kitti", "tum"})
      .option("calib", "KITTI calib.txt: GT is camera-0 poses, turn them into LiDAR poses with Tr")
      .option("segments", "segment lengths in metres for t_rel/r_rel (default 100,...,800)")
      .integer("step", "start a segment every N frames", "10", 1, 1000000)
      .integer("rpe-delta", "frame distance of the RPE pairs", "1", 1, 10000000)
      .number("max-dt", "TUM: largest timestamp difference when pairing poses (s)", "0.02", 0, 10)
      .flag("json", "print one JSON object on stdout")
      .positionals(0, 0, "");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage();
    return 0;
  }
  const std::string gt_path = parser.require("gt");
  const std::string est_path = parser.require("est");
  const eval::PoseFormat est_format = format_option(parser, "format");
  const eval::PoseFormat gt_format =
      parser.has("gt-format") ? format_option(parser, "gt-format") : est_format;
  const std::vector<double> lengths = parser.has("segments")
                                          ? parse_lengths(*parser.get("segments"))
                                          : eval::kitti_segment_lengths();
  const long step = parser.get_int("step", 10);
  const long delta = parser.get_int("rpe-delta", 1);
  if (step < 1 || delta < 1) throw UsageError("--step and --rpe-delta must be at least 1");

  eval::Trajectory gt = eval::read_trajectory(gt_path, gt_format);
  const eval::Trajectory est = eval::read_trajectory(est_path, est_format);
  if (const auto calib = parser.get("calib")) {
    gt = eval::camera_to_lidar(gt, eval::parse_kitti_calib_tr(read_text_file(*calib), *calib));
  }
  std::vector<eval::Pose> gt_poses;
  std::vector<eval::Pose> est_poses;
  const bool by_time = gt_format == eval::PoseFormat::kTum && est_format == eval::PoseFormat::kTum;
  match(gt, est, by_time, parser.get_double("max-dt", 0.02), gt_poses, est_poses);
  if (gt_poses.size() < 2) {
    throw InputError(est_path, "only " + std::to_string(gt_poses.size()) +
                                   " poses pair with the ground truth; need at least 2");
  }
  // An RPE over zero pairs would print a perfect 0: refuse it instead.
  if (static_cast<std::size_t>(delta) >= gt_poses.size()) {
    throw UsageError("--rpe-delta " + std::to_string(delta) + " is not shorter than the " +
                     std::to_string(gt_poses.size()) + " paired poses");
  }

  const eval::KittiError kitti =
      eval::kitti_relative_error(gt_poses, est_poses, lengths, static_cast<std::size_t>(step));
  const eval::AbsoluteError ate = eval::absolute_trajectory_error(gt_poses, est_poses);
  const eval::RelativePoseError rpe =
      eval::relative_pose_error(gt_poses, est_poses, static_cast<std::size_t>(delta));

  Json j;
  j["t_rel_pct"] = optional_number(kitti.t_rel_pct);
  j["r_rel_deg_per_100m"] = optional_number(kitti.r_rel_deg_per_100m);
  j["ate_rmse_m"] = ate.rmse_m;
  j["ate_max_m"] = ate.max_m;
  j["rpe_trans_m"] = rpe.trans_rmse_m;
  j["rpe_rot_deg"] = rpe.rot_rmse_deg;
  j["rpe_delta_frames"] = delta;
  j["rpe_pairs"] = rpe.pairs;
  j["segments_m"] = lengths;
  j["segments_evaluated"] = kitti.segments;
  j["frames"] = gt_poses.size();
  j["gt_frames"] = gt.size();
  j["est_frames"] = est.size();
  if (parser.has("json")) {
    print_json(j);
    return 0;
  }
  if (kitti.t_rel_pct) {
    std::printf("t_rel    %.4f %%\nr_rel    %.4f deg/100 m   (%zu segments)\n", *kitti.t_rel_pct,
                *kitti.r_rel_deg_per_100m, kitti.segments);
  } else {
    std::printf("t_rel    n/a (trajectory shorter than every segment; see --segments)\n");
  }
  std::printf(
      "ATE      %.4f m RMSE (max %.4f m)\nRPE      %.4f m, %.4f deg RMSE over %ld frame(s)\n",
      ate.rmse_m, ate.max_m, rpe.trans_rmse_m, rpe.rot_rmse_deg, delta);
  std::printf("frames   %zu paired (gt %zu, est %zu)\n", gt_poses.size(), gt.size(), est.size());
  return 0;
}

}  // namespace waymark::cli
