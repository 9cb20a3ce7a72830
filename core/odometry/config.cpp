#include "odometry/config.hpp"

#include <utility>
#include <vector>

#include "odometry/odometry.hpp"

namespace waymark::odometry {

OdometryConfig OdometryConfig::spinning() {
  OdometryConfig c;
  c.min_source_points = 4500;
  return c;
}

OdometryConfig OdometryConfig::solid_state() {
  OdometryConfig c;
  c.profile = Profile::kSolidState;
  c.min_range_m = 0.1;
  c.max_range_m = 3.5;
  c.wide_max_range_m = 10.0;  // past an L515's 9 m
  // The scan is thinned on a 3 cm grid; the map hashes 10 cm cells (of up
  // to 12 points, 3 cm apart) so partner searches reach past a few
  // centimetres of hand-held motion.
  c.voxel_size_m = 0.1;
  c.map_sample_factor = 0.3;
  c.source_sample_factor = 0.5;
  // An L515 scans its frame with a MEMS mirror, row by row over most of the
  // frame time: a hand turning at 70 deg/s rotates the last row 2 deg from
  // the first. Deskew from per-point time when the scan has it (kAuto leaves
  // a global-shutter camera's frames, which carry none, as they are).
  c.deskew.mode = DeskewMode::kAuto;
  c.deskew.register_at = 0.5;      // solved mid-frame, reported at the first row (reference 0)
  c.normals = NormalMethod::kKnn;  // no spinning geometry to build a range image from
  c.knn_normals.radius = 0.1f;
  c.knn_normals.neighbours = 12;
  c.max_points_per_voxel = 12;
  // The thesis' 3-frame sub-maps. A session map (0) was tried: it lets the
  // walk close against rooms seen before, but its voxels keep the first
  // points they got (often seen from afar, from poses a little off), and
  // along a corridor, where only door jambs fix the axis, those old jambs
  // pull the weak direction: with the motion prior, simulated 60 s walk seed
  // 1, ATE 4.0 m with the session map, 1.14 m with a 90-frame one, 0.17 m
  // with 3 frames (docs/odometry-sim.md). The price is CPU: every frame's
  // points need normals.
  c.map_max_age_frames = 3;
  // The sub-map takes a frame only once the camera has moved 10 cm or
  // turned 3 deg since the last one it took: at walking pace every third
  // frame or so. The frames between register against an unchanged map, and
  // only the frames it takes need normals. Simulated 60 s walks, seeds 1-3:
  // ATE 0.12 / 0.20 / 0.08 m at 20-21 ms CPU a frame, against 0.07 / 0.14 /
  // 0.17 m at 35-38 ms taking every frame (20 cm / 5 deg: 0.32 / 0.19 /
  // 0.12 m); the spread between seeds is larger than between settings.
  c.map_update_distance_m = 0.1;
  c.map_update_angle_deg = 3.0;
  c.max_voxels = 200000;  // 10 cm voxels of 12 points: ~70 MB at most
  c.initial_threshold_m = 0.1;
  c.min_motion_m = 0.005;
  c.min_threshold_m = 0.01;
  c.min_points = 100;
  // With tens of thousands of points even a direction only 0.2% of whose
  // point motion the planes see is measured better than a constant velocity
  // predicts a hand-held camera. On the simulated 60 s indoor walk (smooth
  // trajectory, deskewed): ATE 3.04 m at 0.002, 3.23 m at 0.005, 3.77 m at
  // 0.01, all from walking along a corridor whose axis nothing fixes
  // (docs/odometry-sim.md).
  c.icp.degeneracy_threshold = 0.002;
  // The constant-velocity prediction as a prior in every ICP step: a hand
  // carried at walking pace accelerates by about 0.5 m/s^2 RMS in the
  // horizontal (the simulated walk: 0.3-0.65 along and across, 2.3 m/s^2 in
  // the step bob, which floor and ceiling measure anyway) and about 1 rad/s^2
  // in rotation, which over a 1/30 s frame leaves the prediction good to
  // ~0.6 mm and ~0.06 deg. Along a corridor the door jambs fix the axis too
  // weakly to beat that, yet the eigenvalue sits above the threshold, so
  // without the prior the odometry slid up to 9 cm a frame there.
  c.prediction_acceleration_sigma = 0.5;
  c.prediction_angular_acceleration_sigma = 1.0;
  // Hand-held frames overlap almost fully: a registration leaving 40% of
  // the scan without partners is suspect (the prior may have failed), so
  // FPFH + RANSAC gets a try and the better result is kept.
  c.min_inlier_ratio = 0.3;
  c.global_init_on_failure = true;
  c.global_init_below_inlier_ratio = 0.6;
  c.global_init_voxel_m = 0.05;
  c.keyframe_distance_m = 0.3;
  c.keyframe_angle_deg = 15.0;
  c.keyframe_max_frames = 3;  // a keyframe at least every 3 frames (0.1 s)
  // No self-assessment (yet) for this profile: against 3-frame sub-maps and
  // through a 70 degree field of view the share of a frame on the map
  // swings with every turn far more than a slide moves it (the simulated
  // corridor walk of test_odometry_corridor: 39 of 200 frames judged slid,
  // none of them wrong), so the relative check would need its own
  // reference here. The profile keeps its FPFH restart on a low inlier ratio.
  c.self_check = false;
  return c;
}

std::optional<OdometryConfig> config_for_profile(const std::string& name) {
  if (name == "spinning") return OdometryConfig::spinning();
  if (name == "solid-state") return OdometryConfig::solid_state();
  return std::nullopt;
}

std::vector<std::string> flag_names(std::uint32_t flags) {
  static const std::pair<FrameFlag, const char*> kNames[] = {
      {kFirstFrame, "first_frame"},
      {kUsedPrior, "used_prior"},
      {kDegenerate, "degenerate"},
      {kRegistrationFailed, "registration_failed"},
      {kRejected, "rejected"},
      {kNotConverged, "not_converged"},
      {kDeskewed, "deskewed"},
      {kGlobalInit, "global_init"},
      {kSensorChanged, "sensor_changed"},
      {kInvalidPoints, "invalid_points"},
      {kBadTimestamp, "bad_timestamp"},
      {kWideRange, "wide_range"},
      {kMapRestarted, "map_restarted"},
      {kSlid, "slid"},
      {kRecovered, "recovered"},
  };
  std::vector<std::string> names;
  for (const auto& [flag, name] : kNames) {
    if (flags & flag) names.emplace_back(name);
  }
  return names;
}

}  // namespace waymark::odometry
