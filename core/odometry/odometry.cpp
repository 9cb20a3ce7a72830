#include "odometry/odometry.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <limits>
#include <numbers>

#include "odometry/global_init.hpp"
#include "odometry/targets.hpp"

namespace waymark::odometry {

namespace {

using Clock = std::chrono::steady_clock;

double elapsed_ms(Clock::time_point since) {
  return std::chrono::duration<double, std::milli>(Clock::now() - since).count();
}

double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

LocalMapConfig map_config(const OdometryConfig& c) {
  LocalMapConfig m;
  m.voxel_size = c.voxel_size_m;
  m.max_points_per_voxel = c.max_points_per_voxel;
  m.max_distance = std::max(c.max_range_m, c.wide_max_range_m);
  m.max_voxels = c.max_voxels;
  m.max_age_frames = c.map_max_age_frames;
  return m;
}

std::string percent(double ratio) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.0f%%", 100.0 * ratio);
  return buffer;
}

}  // namespace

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
  };
  std::vector<std::string> names;
  for (const auto& [flag, name] : kNames) {
    if (flags & flag) names.emplace_back(name);
  }
  return names;
}

struct Odometry::Prepared {
  std::vector<Eigen::Vector3f> shifted;  // only when the scan's origin is not zero
  const std::vector<Eigen::Vector3f>* positions = nullptr;  // sensor frame, every input point
  std::vector<std::uint32_t> valid;                         // finite and within the range crop
  std::vector<std::uint32_t> map_indices;                   // the map's sample of the valid points
  std::vector<std::uint32_t> source_indices;
  std::vector<Eigen::Vector3f> map_raw;  // as measured, sensor frame
  std::vector<Eigen::Vector3f> source_raw;
  std::vector<Eigen::Vector3f> map_points;  // deskewed (or raw), sensor frame
  std::vector<Eigen::Vector3f> source_points;
  SweepTiming map_timing;  // empty fractions: nothing to deskew by
  SweepTiming source_timing;
  Pose deskew_motion = Pose::Identity();  // the frame motion the points are deskewed for
  double sweep_ratio = 1.0;               // sweep duration over the frame interval
  std::size_t invalid = 0;
  float fov_rad = 0.0f;
  bool can_deskew() const { return !map_timing.fractions.empty(); }
  // Becomes `other` (a preparation of the same scan with another crop);
  // `positions` must follow when it pointed into other's own copy.
  void take(Prepared&& other) {
    const bool own_copy = other.positions == &other.shifted;
    *this = std::move(other);
    if (own_copy) positions = &this->shifted;
  }
};

Odometry::Odometry(const OdometryConfig& config)
    : requested_(config),
      config_(config),
      map_(map_config(config)),
      threshold_(config.initial_threshold_m, config.min_motion_m,
                 std::max(config.max_range_m, config.wide_max_range_m)) {}

void Odometry::reset() {
  *this = Odometry(requested_);
}

FrameResult Odometry::register_scan(const PointCloud& scan, const std::optional<Pose>& prior) {
  if (!prior) return register_impl(scan, nullptr);
  PosePrior initial_only;
  initial_only.pose = *prior;
  return register_impl(scan, &initial_only);
}

FrameResult Odometry::register_scan(const PointCloud& scan, const PosePrior& prior) {
  return register_impl(scan, &prior);
}

FrameResult Odometry::register_impl(const PointCloud& scan, const PosePrior* prior) {
  const auto start = Clock::now();
  const double cpu_start = thread_cpu_ms();
  FrameResult out;
  out.index = frame_count_++;
  out.timestamp = scan.timestamp;
  out.input_points = scan.size();
  out.pose = last_pose_;
  // The frame motion and sweep ratio the reported pose is moved by from the
  // solve fraction to the reference (the prediction until the scan is read).
  Pose report_motion = last_motion_;
  double report_ratio = config_.deskew.sweep_fraction;
  const auto finish = [&]() {
    out.pose = reported(out.pose, report_motion, report_ratio);
    out.map_points = map_.point_count();
    out.ms.total_ms = elapsed_ms(start);
    out.ms.cpu_ms = thread_cpu_ms() - cpu_start;
    return out;
  };

  if (!check_timestamp(scan, out)) return finish();
  const Pose predicted = predict(scan);
  const Pose initial = prior ? internal_from_reported(prior->pose) : predicted;
  if (prior) out.flags |= kUsedPrior;

  Prepared prepared;
  const double crop = wide_ ? config_.wide_max_range_m : config_.max_range_m;
  const bool usable = prepare(scan, initial, crop, prepared, out);
  out.ms.preprocess_ms = elapsed_ms(start);
  if (!usable) {
    // Dead-reckon through the unusable scan so the next one is predicted
    // for its own time.
    out.flags |= kRejected;
    out.pose = initial;
    advance(initial, scan, false);
    return finish();
  }
  check_sensor(scan, prepared, out);
  if (!prepared.can_deskew()) report_ratio = 0.0;  // no time in the scan: nothing to move by

  Pose pose = initial;
  if (map_.empty()) {
    out.flags |= kFirstFrame;
  } else {
    const auto registration_start = Clock::now();
    std::optional<PosePrior> fused;
    if (!prior) {
      fused = motion_prior(scan, predicted);
    } else if (prior->usable()) {
      fused = *prior;
      fused->pose = initial;  // in the internal convention
      fused->hold_weak_directions = true;
    }
    const PosePrior* fused_prior = fused ? &*fused : nullptr;
    register_frame(prepared, initial, fused_prior, out);
    if (out.has(kDegenerate) && !wide_ && config_.wide_max_range_m > config_.max_range_m) {
      // The scene needs more than the crop: from now on the session uses the
      // wide one, so the map fills with the far points the next frames need.
      wide_ = true;
      map_needs_update_ = true;  // the map holds only the crop: the next frames need the far points
      register_wide(scan, initial, fused_prior, prepared, out);
    }
    if (wide_) out.flags |= kWideRange;
    pose = out.pose;
    out.ms.registration_ms = elapsed_ms(registration_start);
  }
  out.pose = pose;

  if (!out.failed()) {
    const auto map_start = Clock::now();
    // A prior-free jump found by global initialisation is not a prediction
    // error the threshold should learn from.
    if (!out.has(kFirstFrame) && !out.has(kGlobalInit)) threshold_.update(initial.inverse() * pose);
    if (map_wants_update(pose)) update_map(prepared, pose);
    if (out.has(kFirstFrame)) widen_first_frame_if_degenerate(scan, pose, prepared, out);
    out.ms.map_update_ms = elapsed_ms(map_start);
    if (prepared.can_deskew()) {
      report_motion = prepared.deskew_motion;
      report_ratio = prepared.sweep_ratio;
      if (!report_origin_set_ && !out.has(kFirstFrame)) {
        set_report_origin(report_motion, report_ratio);
      }
    }
    out.keyframe = is_keyframe(pose);
    failures_in_a_row_ = 0;
  } else if (config_.restart_map_after_failures > 0 &&
             ++failures_in_a_row_ >= config_.restart_map_after_failures) {
    restart_map(prepared, pose, out);
  }
  advance(pose, scan, !out.failed());
  return finish();
}

bool Odometry::check_timestamp(const PointCloud& scan, FrameResult& out) {
  const double t = scan.timestamp;
  if (!std::isfinite(t)) {
    out.flags |= kBadTimestamp;  // registered without time
    return true;
  }
  if (t != 0.0 && have_timestamp_ && t <= last_timestamp_) {
    out.flags |= kBadTimestamp | kRejected;
    char buffer[160];
    std::snprintf(buffer, sizeof buffer,
                  "timestamp %.6f does not advance past the previous scan's %.6f; scan skipped", t,
                  last_timestamp_);
    out.error = buffer;
    return false;
  }
  return true;
}

Pose Odometry::predict(const PointCloud& scan) const {
  if (!have_pose_) return last_pose_;
  double ratio = 1.0;
  const double t = scan.timestamp;
  if (have_timestamp_ && std::isfinite(t) && t != 0.0 && last_interval_s_ > 0.0) {
    // Constant velocity in time, not in frames: a dropped scan or an uneven
    // rate scales the predicted motion.
    ratio = std::clamp((t - last_timestamp_) / last_interval_s_, 0.0, 10.0);
  }
  if (ratio == 1.0) return normalized(last_pose_ * last_motion_);
  return normalized(last_pose_ * scale_motion(last_motion_, ratio));
}

std::optional<PosePrior> Odometry::motion_prior(const PointCloud& scan,
                                                const Pose& predicted) const {
  const double a = config_.prediction_acceleration_sigma;
  const double alpha = config_.prediction_angular_acceleration_sigma;
  const double t = scan.timestamp;
  if (!(a > 0.0 && alpha > 0.0) || !have_timestamp_ || !std::isfinite(t) || t == 0.0 ||
      !(last_interval_s_ > 0.0)) {
    return std::nullopt;  // no measured velocity, or no time to scale the noise by
  }
  const double dt = t - last_timestamp_;
  if (!(dt > 0.0)) return std::nullopt;
  // The velocity was measured over the previous step, centred half of it
  // back: by the middle of this step it has drifted by a * (dt + dt_prev) / 2.
  const double lever_s = dt * 0.5 * (dt + last_interval_s_);
  PosePrior p;
  p.pose = predicted;
  p.translation_sigma_m = a * lever_s;
  p.rotation_sigma_rad = alpha * lever_s;
  return p;
}

double Odometry::sweep_ratio(const PointCloud& scan, const Prepared& prepared) const {
  const double t = scan.timestamp;
  const double interval =
      have_timestamp_ && std::isfinite(t) && t != 0.0 ? t - last_timestamp_ : last_interval_s_;
  if (prepared.map_timing.duration_s > 0.0 && interval > 0.0) {
    return std::clamp(prepared.map_timing.duration_s / interval, 0.0, 2.0);
  }
  return config_.deskew.sweep_fraction;
}

void Odometry::deskew(Prepared& prepared, const Pose& frame_motion) const {
  prepared.map_points = prepared.map_raw;
  prepared.source_points = prepared.source_raw;
  prepared.deskew_motion = frame_motion;
  if (!prepared.can_deskew() || frame_motion.isApprox(Pose::Identity())) return;
  const Pose sweep_motion = scale_motion(frame_motion, prepared.sweep_ratio);
  deskew_points(prepared.map_points, prepared.map_timing.fractions, sweep_motion, solve_fraction());
  deskew_points(prepared.source_points, prepared.source_timing.fractions, sweep_motion,
                solve_fraction());
}

void Odometry::register_wide(const PointCloud& scan, const Pose& initial,
                             const PosePrior* motion_prior, Prepared& prepared, FrameResult& out) {
  Prepared wide;
  FrameResult wide_out = out;
  wide_out.flags &= ~(kDegenerate | kNotConverged | kGlobalInit);
  if (!prepare(scan, initial, config_.wide_max_range_m, wide, wide_out)) return;
  register_frame(wide, initial, motion_prior, wide_out);
  // The map holds only the crop so far and the wide frame may find too few
  // partners: then the crop's pose stands, but the map takes the wide points
  // either way so the next frames find theirs.
  const bool better = !wide_out.failed() &&
                      (!wide_out.has(kDegenerate) || wide_out.information[0] > out.information[0]);
  if (better) out = wide_out;
  prepared.take(std::move(wide));
}

bool Odometry::prepare(const PointCloud& scan, const Pose& initial, double max_range_m,
                       Prepared& prepared, FrameResult& out) {
  if (scan.empty()) {
    out.error = "scan is empty";
    return false;
  }
  if (scan.origin.isZero()) {
    prepared.positions = &scan.xyz;
  } else {
    prepared.shifted.reserve(scan.size());
    const Eigen::Vector3f origin = scan.origin.cast<float>();
    for (const Eigen::Vector3f& p : scan.xyz) prepared.shifted.push_back(p + origin);
    prepared.positions = &prepared.shifted;
  }
  const std::vector<Eigen::Vector3f>& positions = *prepared.positions;
  const auto min_sq = static_cast<float>(config_.min_range_m * config_.min_range_m);
  const auto max_sq = static_cast<float>(max_range_m * max_range_m);
  prepared.valid.reserve(positions.size());
  for (std::size_t i = 0; i < positions.size(); ++i) {
    const Eigen::Vector3f& p = positions[i];
    if (!p.allFinite()) {
      ++prepared.invalid;
      continue;
    }
    const float r2 = p.squaredNorm();
    if (r2 >= min_sq && r2 <= max_sq) prepared.valid.push_back(static_cast<std::uint32_t>(i));
  }
  out.valid_points = prepared.valid.size();
  if (prepared.invalid) out.flags |= kInvalidPoints;
  if (prepared.invalid == positions.size()) {
    out.error = "scan has no finite points (" + std::to_string(prepared.invalid) + " NaN/Inf)";
    return false;
  }
  if (prepared.valid.size() < config_.min_points) {
    out.error = "scan has " + std::to_string(prepared.valid.size()) +
                " valid points within the range crop, need at least " +
                std::to_string(config_.min_points);
    return false;
  }

  sample(prepared);
  if (!grid_fixed_) {
    fit_grid_to_scan(prepared);
    grid_fixed_ = true;
  }
  auto gather = [&](const std::vector<std::uint32_t>& indices) {
    std::vector<Eigen::Vector3f> points;
    points.reserve(indices.size());
    for (const std::uint32_t i : indices) points.push_back(positions[i]);
    return points;
  };
  prepared.map_raw = gather(prepared.map_indices);
  prepared.source_raw = gather(prepared.source_indices);
  out.source_points = prepared.source_raw.size();

  // Deskew by the predicted motion for now; registration redoes it with the
  // motion it finds when the two differ.
  prepared.map_timing = sweep_timing(scan, prepared.map_indices, config_.deskew);
  if (prepared.can_deskew()) {
    prepared.source_timing = sweep_timing(scan, prepared.source_indices, config_.deskew);
    prepared.sweep_ratio = sweep_ratio(scan, prepared);
  }
  deskew(prepared, have_pose_ ? Pose(last_pose_.inverse() * initial) : Pose::Identity());

  // The sensor's vertical field of view, from every finite point (a sample):
  // the range crop would make it follow the scene (a depth camera seeing
  // only the floor within 3.5 m) and flag a sensor change that is not one.
  float min_elevation = std::numeric_limits<float>::max();
  float max_elevation = std::numeric_limits<float>::lowest();
  const std::size_t stride = std::max<std::size_t>(1, positions.size() / 8192);
  for (std::size_t i = 0; i < positions.size(); i += stride) {
    const Eigen::Vector3f& p = positions[i];
    if (!p.allFinite() || p.isZero()) continue;
    const float e = fast_atan2(p.z(), std::sqrt(p.x() * p.x() + p.y() * p.y()));
    min_elevation = std::min(min_elevation, e);
    max_elevation = std::max(max_elevation, e);
  }
  prepared.fov_rad = max_elevation - min_elevation;
  return true;
}

void Odometry::sample(Prepared& prepared) {
  const std::vector<Eigen::Vector3f>& positions = *prepared.positions;
  const double voxel = config_.voxel_size_m;
  prepared.map_indices =
      voxel_downsample(positions, prepared.valid,
                       static_cast<float>(voxel * config_.map_sample_factor), scratch_table_);
  prepared.source_indices =
      voxel_downsample(positions, prepared.map_indices,
                       static_cast<float>(voxel * config_.source_sample_factor), scratch_table_);
}

void Odometry::fit_grid_to_scan(Prepared& prepared) {
  // Never more than 1 in 8 of the scan's points: a near-empty first scan
  // must not put the whole session on the finest grid.
  const std::size_t wanted = std::min(config_.min_source_points, prepared.valid.size() / 8);
  if (wanted == 0 || prepared.source_indices.size() >= wanted) return;
  // Steps of 0.9: the grid lands within ~10% of the coarsest one that
  // keeps enough points; a few downsamplings of one scan, once a session.
  constexpr double kStep = 0.9;
  const double finest_voxel = 0.25 * config_.voxel_size_m;
  while (prepared.source_indices.size() < wanted) {
    if (config_.source_sample_factor > config_.map_sample_factor) {
      config_.source_sample_factor =
          std::max(config_.map_sample_factor, kStep * config_.source_sample_factor);
    } else if (config_.voxel_size_m > finest_voxel) {
      config_.voxel_size_m = std::max(finest_voxel, kStep * config_.voxel_size_m);
    } else {
      break;  // a small scene: the finest grid is as far as this goes
    }
    sample(prepared);
  }
  map_ = LocalMap(map_config(config_));  // still empty: the first scan has not gone in
}

void Odometry::check_sensor(const PointCloud& scan, const Prepared& prepared, FrameResult& out) {
  if (!have_session_sensor_) {
    session_fields_ = scan.fields;
    session_fov_rad_ = prepared.fov_rad;
    have_session_sensor_ = true;
    return;
  }
  const float fov_change = std::abs(prepared.fov_rad - session_fov_rad_);
  if (scan.fields != session_fields_ || fov_change > 0.3f * std::max(session_fov_rad_, 1e-3f)) {
    out.flags |= kSensorChanged;
  }
}

void Odometry::register_frame(Prepared& prepared, const Pose& initial,
                              const PosePrior* motion_prior, FrameResult& out) {
  const double sigma = std::max(threshold_.sigma(), config_.min_threshold_m);
  const double max_distance = 3.0 * sigma;
  const double kernel_scale = sigma / 3.0;
  out.threshold_m = max_distance;

  MapTarget map_target(map_);
  ProjectiveTarget projective;
  const PlaneTarget* target = &map_target;
  if (config_.association == Association::kProjective) {
    RangeImageConfig view = config_.range_image;
    view.min_elevation_rad = view.max_elevation_rad = 0.0f;  // the map's own extent
    projective.build(map_, initial, view, static_cast<float>(config_.max_range_m));
    target = &projective;
  }
  const auto accepted = [&](const IcpResult& r) {
    return r.valid && r.inlier_ratio >= config_.min_inlier_ratio;
  };
  IcpResult icp = align_point_to_plane(prepared.source_points, *target, initial, max_distance,
                                       kernel_scale, config_.icp, motion_prior);
  const bool suspect = !icp.valid || icp.inlier_ratio < config_.global_init_below_inlier_ratio;
  // A caller's fused prior is an outside measurement: no descriptor jump away from it.
  const bool outside_prior = motion_prior && motion_prior->hold_weak_directions;
  if ((suspect || !accepted(icp)) && config_.global_init_on_failure && !outside_prior) {
    GlobalInitConfig global;
    global.voxel_m = config_.global_init_voxel_m > 0.0 ? config_.global_init_voxel_m
                                                       : 3.0 * config_.voxel_size_m;
    const std::optional<Pose> coarse =
        global_initial_pose(prepared.map_points, map_, initial, global);
    if (coarse) {
      // A descriptor match is good to a voxel or two, and a small rotation
      // error moves far points more: refine with a wider gate than tracking.
      const double gate = std::max(max_distance, 4.0 * global.voxel_m);
      IcpResult refined = align_point_to_plane(prepared.source_points, map_target, *coarse, gate,
                                               gate / 3.0, config_.icp);
      if (accepted(refined) && (!accepted(icp) || refined.inlier_ratio > icp.inlier_ratio)) {
        icp = refined;
        out.flags |= kGlobalInit;
      }
    }
  }
  // The points were deskewed for the predicted motion; when the motion found
  // differs (the sensor sped up or turned), deskew again and refine.
  // Not on degenerate frames: the motion along the weak directions was not
  // measured, and deskewing by it would feed the prediction back into itself.
  const bool icp_from_prior = !out.has(kGlobalInit);
  if (accepted(icp) && !icp.degenerate && prepared.can_deskew() && have_pose_) {
    const Pose found = last_pose_.inverse() * icp.pose;
    const Pose change = prepared.deskew_motion.inverse() * found;
    const double sweep = std::max(prepared.sweep_ratio, 1e-3);
    const double lever = std::min(config_.max_range_m, 30.0);
    if (sweep * (translation_norm(change) + lever * rotation_angle(change)) >
        config_.redeskew_threshold_m) {
      // On the second scan the map is still the raw first scan: deskew it
      // with the same motion so both sides agree.
      if (pending_first_) {
        redeskew_first_frame(found);
        if (config_.association == Association::kProjective) {
          RangeImageConfig view = config_.range_image;
          view.min_elevation_rad = view.max_elevation_rad = 0.0f;
          projective.build(map_, icp.pose, view, static_cast<float>(config_.max_range_m));
        }
      }
      deskew(prepared, found);
      IcpResult again =
          align_point_to_plane(prepared.source_points, *target, icp.pose, max_distance,
                               kernel_scale, config_.icp, icp_from_prior ? motion_prior : nullptr);
      if (accepted(again)) {
        again.iterations += icp.iterations;
        icp = again;
      }
    }
  }
  if (prepared.can_deskew() && !prepared.deskew_motion.isApprox(Pose::Identity())) {
    out.flags |= kDeskewed;
  }
  out.iterations = icp.iterations;
  out.correspondences = icp.correspondences;
  out.inlier_ratio = icp.inlier_ratio;
  out.rmse_m = icp.rmse_m;
  out.information = icp.information;
  if (!accepted(icp)) {
    out.flags |= kRegistrationFailed;
    out.pose = initial;
    out.error = icp.valid ? "registration failed: " + percent(icp.inlier_ratio) +
                                " of the scan found partners in the map, need " +
                                percent(config_.min_inlier_ratio)
                          : "registration failed: " + std::to_string(icp.correspondences) +
                                " correspondences within " + std::to_string(max_distance) + " m";
    return;
  }
  out.pose = icp.pose;
  if (icp.degenerate) out.flags |= kDegenerate;
  if (!icp.converged) out.flags |= kNotConverged;
}

void Odometry::widen_first_frame_if_degenerate(const PointCloud& scan, const Pose& pose,
                                               Prepared& prepared, FrameResult& out) {
  if (wide_ || !(config_.wide_max_range_m > config_.max_range_m)) return;
  std::vector<Eigen::Vector3f> points, normals;
  points.reserve(map_.point_count());
  normals.reserve(map_.point_count());
  map_.for_each_point([&](const Eigen::Vector3f& p, const Eigen::Vector3f& n) {
    points.push_back(p);
    normals.push_back(n);
  });
  const Vector6d observability = plane_observability(points, normals, pose.translation());
  if (observability[0] >= config_.icp.degeneracy_threshold) return;
  // The crop leaves a direction the next scan could not be registered in
  // (a corridor's axis, a single wall). Widening only once the second scan
  // is found degenerate would leave that scan without partners beyond the
  // crop, and its motion (the first velocity) unmeasured: start the map
  // from the wide scan instead.
  Prepared wide;
  FrameResult wide_out = out;
  if (!prepare(scan, pose, config_.wide_max_range_m, wide, wide_out)) return;
  wide_ = true;
  map_.clear();
  pending_first_.reset();
  update_map(wide, pose);
  out.valid_points = wide_out.valid_points;
  out.source_points = wide_out.source_points;
  out.flags |= kWideRange;
  prepared.take(std::move(wide));
}

void Odometry::restart_map(Prepared& prepared, const Pose& pose, FrameResult& out) {
  map_.clear();
  pending_first_.reset();
  update_map(prepared, pose);
  failures_in_a_row_ = 0;
  // The velocity and the gate were not measured for the failed frames: the
  // next frame starts from the prediction without fusing it, the gate from
  // its initial width.
  last_interval_s_ = 0.0;
  threshold_.reset();
  out.flags |= kMapRestarted;
  out.error += "; the map starts again from this scan after " +
               std::to_string(config_.restart_map_after_failures) +
               " failed registrations in a row";
}

bool Odometry::map_wants_update(const Pose& pose) const {
  if (map_.empty() || pending_first_ || map_needs_update_) return true;
  const double distance = config_.map_update_distance_m;
  const double angle = config_.map_update_angle_deg * std::numbers::pi / 180.0;
  if (!(distance > 0.0) && !(angle > 0.0)) return true;
  const Pose motion = last_map_update_pose_.inverse() * pose;
  return (distance > 0.0 && translation_norm(motion) >= distance) ||
         (angle > 0.0 && rotation_angle(motion) >= angle);
}

void Odometry::update_map(Prepared& prepared, const Pose& pose) {
  last_map_update_pose_ = pose;
  map_needs_update_ = false;
  // Normals cost far more than a voxel lookup, so only the points the map
  // will take get one.
  const Eigen::Matrix3f rotation = pose.linear().cast<float>();
  const Eigen::Vector3f translation = pose.translation().cast<float>();
  std::vector<std::uint32_t> takers;
  std::vector<std::size_t> taker_slot;
  for (std::size_t k = 0; k < prepared.map_points.size(); ++k) {
    if (map_.has_room(rotation * prepared.map_points[k] + translation)) {
      takers.push_back(prepared.map_indices[k]);
      taker_slot.push_back(k);
    }
  }
  std::vector<Eigen::Vector3f> normals;
  if (config_.normals == NormalMethod::kRangeImage) {
    image_.build(*prepared.positions, prepared.valid, config_.range_image);
    range_image_normals(image_, *prepared.positions, takers, config_.range_normals, normals);
  } else {
    knn_normals(*prepared.positions, prepared.valid, takers, config_.knn_normals, normals);
  }

  const bool first = map_.empty();
  if (pending_first_ && have_pose_) redeskew_first_frame(last_pose_.inverse() * pose);
  ++map_stamp_;
  for (std::size_t j = 0; j < takers.size(); ++j) {
    if (normals[j].isZero()) continue;
    map_.add(rotation * prepared.map_points[taker_slot[j]] + translation, rotation * normals[j],
             map_stamp_);
  }
  map_.prune(pose.translation(), map_stamp_);

  if (first && prepared.can_deskew()) {
    PendingFirstFrame pending;
    pending.pose = pose;
    pending.sweep_ratio = prepared.sweep_ratio;
    for (std::size_t j = 0; j < takers.size(); ++j) {
      if (normals[j].isZero()) continue;
      pending.points.push_back(prepared.map_raw[taker_slot[j]]);
      pending.normals.push_back(normals[j]);
      pending.fractions.push_back(prepared.map_timing.fractions[taker_slot[j]]);
    }
    pending_first_ = std::move(pending);
  }
}

void Odometry::redeskew_first_frame(const Pose& frame_motion) {
  PendingFirstFrame pending = std::move(*pending_first_);
  pending_first_.reset();
  if (frame_motion.isApprox(Pose::Identity())) return;
  // The map holds only the first scan: rebuild it from that scan deskewed
  // with the motion the second one revealed (constant velocity).
  deskew_points(pending.points, pending.fractions, scale_motion(frame_motion, pending.sweep_ratio),
                solve_fraction());
  map_.clear();
  const Eigen::Matrix3f rotation = pending.pose.linear().cast<float>();
  const Eigen::Vector3f translation = pending.pose.translation().cast<float>();
  for (std::size_t j = 0; j < pending.points.size(); ++j) {
    map_.add(rotation * pending.points[j] + translation, rotation * pending.normals[j], map_stamp_);
  }
}

bool Odometry::is_keyframe(const Pose& pose) {
  ++frames_since_keyframe_;
  bool take = !have_keyframe_;
  if (!take) {
    const Pose motion = last_keyframe_pose_.inverse() * pose;
    take =
        translation_norm(motion) >= config_.keyframe_distance_m ||
        rotation_angle(motion) >= config_.keyframe_angle_deg * std::numbers::pi / 180.0 ||
        (config_.keyframe_max_frames > 0 && frames_since_keyframe_ >= config_.keyframe_max_frames);
  }
  if (take) {
    last_keyframe_pose_ = pose;
    frames_since_keyframe_ = 0;
    have_keyframe_ = true;
  }
  return take;
}

void Odometry::advance(const Pose& pose, const PointCloud& scan, bool measured) {
  const double t = scan.timestamp;
  const bool timed = std::isfinite(t) && t != 0.0;
  if (measured && have_pose_) {
    last_motion_ = normalized(last_pose_.inverse() * pose);
    last_interval_s_ = timed && have_timestamp_ ? t - last_timestamp_ : 0.0;
  }
  last_pose_ = pose;
  have_pose_ = true;
  if (timed) {
    last_timestamp_ = t;
    have_timestamp_ = true;
  }
}

double Odometry::solve_fraction() const {
  return config_.deskew.register_at >= 0.0 ? config_.deskew.register_at : config_.deskew.reference;
}

Pose Odometry::reported(const Pose& solved, const Pose& frame_motion, double sweep_ratio) const {
  const double shift = config_.deskew.reference - solve_fraction();
  if (shift == 0.0) return solved;
  const Pose to_reference = scale_motion(scale_motion(frame_motion, sweep_ratio), shift);
  return normalized(report_origin_inverse_ * solved * to_reference);
}

Pose Odometry::internal_from_reported(const Pose& at_reference) const {
  const double shift = solve_fraction() - config_.deskew.reference;
  if (shift == 0.0) return at_reference;
  // The scan's own motion is not known yet: the last one stands in for it.
  const Pose to_solve =
      scale_motion(scale_motion(last_motion_, config_.deskew.sweep_fraction), shift);
  return normalized(report_origin_ * at_reference * to_solve);
}

void Odometry::set_report_origin(const Pose& frame_motion, double sweep_ratio) {
  report_origin_set_ = true;
  const double shift = config_.deskew.reference - solve_fraction();
  if (shift == 0.0) return;
  // The first scan's own motion was not measured: constant velocity gives
  // it the motion of the first one that was.
  report_origin_ = scale_motion(scale_motion(frame_motion, sweep_ratio), shift);
  report_origin_inverse_ = report_origin_.inverse();
}

}  // namespace waymark::odometry
